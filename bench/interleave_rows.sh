#!/usr/bin/env bash
# Fast path vs PyTorch, row by row: for every (net, size, batch, threads) one bench-nets
# process per build and then one PyTorch process, so all see the same load on a shared
# machine.
# Usage: bench/interleave_rows.sh OUT_DIR "SIZES" "BATCHES" "THREADS" [ITERS] [BACKENDS]
# BIN="build1 [build2 ...]" times other builds (default target/release/completion-server),
# e.g. a copy of the previous commit's binary beside the new one: one table per build, each
# against the same PyTorch timings.
set -euo pipefail
out=${1:?OUT_DIR}; sizes=${2:-"64 128"}; batches=${3:-"1 8 32"}; threads=${4:-"1 2"}
iters=${5:-3}; backends=${6:-fast}
read -r -a bins <<< "${BIN:-target/release/completion-server}"
mkdir -p "$out/torch"
for i in "${!bins[@]}"; do mkdir -p "$out/build$i"; done
for size in $sizes; do for net in completion q; do for batch in $batches; do for t in $threads; do
  tag="$net-$size-$batch-$t"
  for i in "${!bins[@]}"; do
    "${bins[$i]}" bench-nets --nets "$net" --sizes "$size" --batches "$batch" --thread-counts "$t" \
      --backends "$backends" --iters "$iters" --warmup 1 --json "$out/build$i/rust-$tag.jsonl" > /dev/null 2>&1
  done
  python3 bench/pytorch_nets.py --nets "$net" --sizes "$size" --batches "$batch" --thread-counts "$t" \
    --iters "$iters" --warmup 1 --json "$out/torch/torch-$tag.jsonl" > /dev/null
done; done; done; done
for i in "${!bins[@]}"; do
  args=(); for f in "$out/build$i"/*.jsonl "$out/torch"/*.jsonl; do args+=(--pytorch "$f"); done
  echo "### ${bins[$i]}"
  echo
  "${bins[0]}" bench-nets --table-only "${args[@]}" | tail -n +3
  echo
done
