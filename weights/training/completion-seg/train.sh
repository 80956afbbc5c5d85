#!/bin/bash
# The paper's *_seg completion and confidence: the G+ weights fine-tuned on maps
# whose inputs come from the segmentation network's labels (targets from true labels), then the
# logit adjustment and the top-4 confidence chosen on training houses as for G+ (docs/completion.md).
# Records beside this script (commit eac6ea7). Run from the repo root; resumable (each step's command again).
set -euo pipefail
B=./target/release
O=${1:-runs/seg-train}
W=weights/segmentation-default.safetensors   # the p025 network, fingerprint a6d9ee2c97d3c862
T=${THREADS:-2}
mkdir -p $O
[ -f $O/data/val-est/manifest.json ] || $B/actor --threads 1 datagen --out $O/data/val-est --samples 2000 \
   --split val --seed 1 --segmentation estimated --segmentation-weights $W > $O/datagen-val-est.log
[ -f $O/data/train-est/manifest.json ] || $B/actor --threads 1 datagen --out $O/data/train-est --samples 20000 \
   --split train --seed 0 --segmentation estimated --segmentation-weights $W > $O/datagen-train-est.log
$B/completion-server --threads $T train-completion --data $O/data/train-est --val $O/data/val-est \
   --out $O/completion-seg --init weights/completion-default.safetensors --class-weights \
   --steps 2000 --batch 32 --lr 5e-4 --seed 5 > $O/completion-seg.log 2>&1
$B/completion-server --threads $T tune-prior --weights $O/completion-seg/weights.safetensors \
   --data $O/data/train-est --samples 2000 --taus=-0.2,-0.1,-0.05,0,0.05 --per-class-rounds 1 \
   --cell-stride 2 --out $O/tune-prior-seg --write > $O/tune-prior-seg.log 2>&1
$B/completion-server --threads $T train-confidence --data $O/data/train-est --val $O/data/val-est \
   --out $O/confidence-seg --init $O/tune-prior-seg/adjusted.safetensors --steps 500 --batch 32 \
   --lr 1e-3 --seed 2 --eval-every 50 --checkpoint-every 50 --val-samples 128 \
   --confidence-input top4 > $O/confidence-seg.log 2>&1
cp $O/confidence-seg/weights.safetensors weights/completion-seg.safetensors
# test houses: inputs from estimated and from true labels (docs/segmentation/estimated-p025/measure.sh makes the data)
for d in test-est test; do
  $B/completion-server --threads $T eval --weights weights/completion-seg.safetensors \
     --data runs/seg-p025/data/$d --out $O/eval-seg-$d > $O/eval-seg-$d.log 2>&1
done
echo done
