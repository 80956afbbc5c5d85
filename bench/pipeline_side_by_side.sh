#!/usr/bin/env bash
# The actor step and the double-DQN update, side by side on this machine, 1 thread:
# `actor bench run` (the fast path beside the dense reference, same process) and the same
# functions written the ordinary dense way in PyTorch (bench/pytorch_nets.py --pipeline),
# for the default (64²) and paper (128²) presets. Usage: bench/pipeline_side_by_side.sh OUT_DIR [wall|cpu]
# (cpu: both sides time this thread's CPU time, for a machine other processes share).
# Needs: cargo build --release -p actor; pip install torch.
set -euo pipefail
out=${1:?OUT_DIR}
clock=${2:-wall}
mkdir -p "$out"
export RAYON_NUM_THREADS=1
bin=target/release/actor
"$bin" bench run --preset default --batch 32 --clock "$clock" > "$out/rust-default.md"
python3 bench/pytorch_nets.py --pipeline --preset default --thread-counts 1 --warmup 2 --iters 5 --clock "$clock" \
    --json "$out/torch-default.jsonl" > "$out/torch-default.md"
"$bin" bench run --preset paper --count 2 --steps 12 --batch 32 --updates 3 --clock "$clock" > "$out/rust-paper.md"
python3 bench/pytorch_nets.py --pipeline --preset paper --thread-counts 1 --warmup 1 --iters 3 --clock "$clock" \
    --json "$out/torch-paper.jsonl" > "$out/torch-paper.md"
for p in default paper; do
    echo "## $p"
    tail -n +3 "$out/rust-$p.md"
    cat "$out/torch-$p.md"
done
