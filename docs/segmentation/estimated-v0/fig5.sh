#!/bin/bash
# Fig. 5 columns: the G+ completion on test-house inputs mapped from true vs estimated labels.
set -euo pipefail
B=./target/release
O=runs/seg-wiring
W=weights/segmentation-default.safetensors  # then the first network (commit 231346d), fingerprint 554e5309b4935bd1 (git show a90e34c:weights/segmentation-default.safetensors)
$B/actor --threads 1 datagen --out $O/data/test --samples 2000 --split test --seed 2 > $O/datagen-test-gt.log
$B/actor --threads 1 datagen --out $O/data/test-est --samples 2000 --split test --seed 2 \
   --segmentation estimated --segmentation-weights $W > $O/datagen-test-est.log
for d in test test-est; do
  $B/completion-server --threads 1 eval --weights weights/completion-default.safetensors \
     --data $O/data/$d --out $O/completion-$d > $O/completion-$d.log
done
echo done
