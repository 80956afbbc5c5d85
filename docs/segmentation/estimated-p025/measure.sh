#!/bin/bash
# Measurements of estimated semantics with the retrained network
# weights/segmentation-p025.safetensors (commit a90e34c): the actor step's cost, Fig. 5's two columns
# (the G+ completion on test inputs mapped from true vs estimated labels) and the frontier agent
# with its stop checker's false stops on the first 100 test episodes (frontier-estimated-before-fix*:
# the frontier step with the agent of commit a90e34c, before its approach-count fix). 1 thread a step, so that
# it can share the 2 cores with a training run. Run from the repo root.
set -euo pipefail
B=./target/release
O=${1:-runs/seg-p025}
# The p025 network (fingerprint a6d9ee2c97d3c862): weights/segmentation-p025.safetensors when
# these records were made, weights/segmentation-default.safetensors since (the same file).
W=weights/segmentation-default.safetensors
mkdir -p $O
$B/actor --threads 1 bench run --segmentation gt > $O/bench-gt.md
$B/actor --threads 1 bench run --segmentation estimated --segmentation-weights $W > $O/bench-estimated.md
$B/actor --threads 1 datagen --out $O/data/test --samples 2000 --split test --seed 2 > $O/datagen-test-gt.log
$B/actor --threads 1 datagen --out $O/data/test-est --samples 2000 --split test --seed 2 \
   --segmentation estimated --segmentation-weights $W > $O/datagen-test-est.log
for d in test test-est; do
  $B/completion-server --threads 1 eval --weights weights/completion-default.safetensors \
     --data $O/data/$d --out $O/completion-$d > $O/completion-$d.log
done
for s in gt estimated; do
  $B/actor --threads 1 eval --agent frontier --episodes data/episodes/test.json --limit 100 \
     --segmentation $s --segmentation-weights $W --jobs 1 --quiet --out $O/frontier-$s > $O/frontier-$s.txt
done
echo done
