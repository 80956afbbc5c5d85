#!/bin/bash
# Measurements of estimated semantics with the first segmentation network. Run from the repo root.
set -euo pipefail
B=./target/release
O=runs/seg-wiring
W=weights/segmentation-default.safetensors  # then the first network (commit 231346d), fingerprint 554e5309b4935bd1 (git show a90e34c:weights/segmentation-default.safetensors)
$B/actor --threads 1 bench run --segmentation gt > $O/bench-gt.md
$B/actor --threads 1 bench run --segmentation estimated --segmentation-weights $W > $O/bench-estimated.md
for s in gt estimated; do
  $B/actor --threads 2 eval --agent frontier --episodes data/episodes/test.json --limit 200 \
     --segmentation $s --segmentation-weights $W --jobs 2 --quiet --out $O/frontier-$s > $O/frontier-$s.txt
done
$B/actor --threads 2 datagen --out $O/data/test --samples 2000 --split test --seed 2 > $O/datagen-test-gt.log
$B/actor --threads 2 datagen --out $O/data/test-est --samples 2000 --split test --seed 2 \
   --segmentation estimated --segmentation-weights $W > $O/datagen-test-est.log
for d in test test-est; do
  $B/completion-server --threads 2 eval --weights weights/completion-default.safetensors \
     --data $O/data/$d --out $O/completion-$d > $O/completion-$d.log
done
echo done
