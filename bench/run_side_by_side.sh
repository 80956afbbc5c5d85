#!/usr/bin/env bash
# Side-by-side timing of the reference networks: stock candle and the fast path (one
# process per thread count, steps interleaved), then PyTorch on the same rows, then one
# merged markdown table. Usage: bench/run_side_by_side.sh OUT_DIR SIZE [args both accept:
# --nets --batches --thread-counts --preset --warmup --iters]
# Needs: cargo build --release -p completion-server; pip install torch.
set -euo pipefail
out=${1:?OUT_DIR}; size=${2:?SIZE}; shift 2
bin=target/release/completion-server
mkdir -p "$out"
"$bin" bench-nets --sizes "$size" --json "$out/rust-$size.jsonl" "$@" > "$out/rust-$size.md"
python3 bench/pytorch_nets.py --sizes "$size" --json "$out/torch-$size.jsonl" "$@" > "$out/torch-$size.md"
"$bin" bench-nets --table-only --pytorch "$out/rust-$size.jsonl" --pytorch "$out/torch-$size.jsonl" "$@" | tail -n +3
