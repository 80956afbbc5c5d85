#!/usr/bin/env bash
# Soak: `launch train configs/soak.toml` (completion server, learner, 8 actors) for SECONDS,
# then SIGINT. Samples every process's RSS each minute (rss.tsv), and checks at the end: the
# run stopped as interrupted, every transition published is received or counted lost
# (launch.jsonl `stopped.transitions.unaccounted` = 0), env steps and updates grew in every
# minute after warm-up (no stall), and no file of the run's iceoryx2 prefix is left.
# Writes OUT/soak.md (the table) and exits non-zero when a check fails.
#   bash bench/soak.sh 1800 runs/soak
set -euo pipefail
SECONDS_TOTAL=${1:?usage: soak.sh SECONDS OUT_DIR}
OUT=${2:?usage: soak.sh SECONDS OUT_DIR}
BIN=${BIN:-target/release}
PREFIX="soak-$$"
mkdir -p "$OUT"
rm -rf "$OUT/run"
RAYON_NUM_THREADS=1 "$BIN/launch" train configs/soak.toml --run-dir "$OUT/run" \
  --prefix "$PREFIX" --quiet --bin-dir "$BIN" > "$OUT/launch.log" 2>&1 &
LAUNCH=$!
printf 't_min\tprocess\tpid\trss_mb\n' > "$OUT/rss.tsv"
start=$(date +%s)
minute=0
while kill -0 "$LAUNCH" 2>/dev/null; do
  now=$(date +%s)
  if (( now - start >= SECONDS_TOTAL )); then
    kill -INT "$LAUNCH"
    break
  fi
  if (( now - start >= minute * 60 )); then
    for pid in $(pgrep -P "$LAUNCH" || true); do
      name=$(tr '\0' ' ' < "/proc/$pid/cmdline" 2>/dev/null | awk '{
        n=$1; sub(".*/","",n); for(i=1;i<=NF;i++) if($i=="--actor-id") n=n"-"$(i+1); print n }')
      rss=$(awk '/VmRSS/ {printf "%.1f", $2/1024}' "/proc/$pid/status" 2>/dev/null || true)
      [[ -n "$rss" ]] && printf '%d\t%s\t%d\t%s\n' "$minute" "$name" "$pid" "$rss" >> "$OUT/rss.tsv"
    done
    minute=$((minute + 1))
  fi
  sleep 1
done
wait "$LAUNCH" || true
python3 bench/soak_report.py "$OUT" "$PREFIX"
