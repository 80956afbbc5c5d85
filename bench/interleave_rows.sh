#!/usr/bin/env bash
# Fast path vs PyTorch, row by row: for every (net, size, batch, threads) one bench-nets
# process and then one PyTorch process, so both see the same load on a shared machine.
# Usage: bench/interleave_rows.sh OUT_DIR "SIZES" "BATCHES" "THREADS" [ITERS] [BACKENDS]
set -euo pipefail
out=${1:?OUT_DIR}; sizes=${2:-"64 128"}; batches=${3:-"1 8 32"}; threads=${4:-"1 2"}
iters=${5:-3}; backends=${6:-fast}
bin=${BIN:-target/release/completion-server}  # BIN=... to time another build
mkdir -p "$out"
for size in $sizes; do for net in completion q; do for batch in $batches; do for t in $threads; do
  tag="$net-$size-$batch-$t"
  "$bin" bench-nets --nets "$net" --sizes "$size" --batches "$batch" --thread-counts "$t" \
    --backends "$backends" --iters "$iters" --warmup 1 --json "$out/rust-$tag.jsonl" > /dev/null 2>&1
  python3 bench/pytorch_nets.py --nets "$net" --sizes "$size" --batches "$batch" --thread-counts "$t" \
    --iters "$iters" --warmup 1 --json "$out/torch-$tag.jsonl" > /dev/null
done; done; done; done
args=(); for f in "$out"/*.jsonl; do args+=(--pytorch "$f"); done
"$bin" bench-nets --table-only "${args[@]}" | tail -n +3
