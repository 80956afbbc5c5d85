#!/bin/bash
# The shipped SSCNav policy: of the G+ SSCNav runs recorded under
# docs/table1/sscnav-s*/ (each by `launch train configs/table1/sscnav-sN.toml --run-dir
# runs/table1/sscnav-sN`, then `launch export-run runs/table1/sscnav-sN --out
# docs/table1/sscnav-sN`), the one whose chosen snapshot has the highest validation SPL
# (first 100 validation episodes: validation houses only, test episodes untouched). Copies
# that snapshot to weights/sscnav-default.safetensors and its run file, paths made relative
# to weights/, to weights/sscnav-default.toml. Run from anywhere:
#   bash weights/training/sscnav-default/ship.sh
set -euo pipefail
cd "$(dirname "$0")/../../.."
best=""
best_spl=-1
for d in docs/table1/sscnav-s*/; do
  d=${d%/}
  spl=$(grep '"spl"' "$d/validation/best.json" | sed 's/[^0-9.]//g')
  echo "$d: validation SPL $spl"
  if awk -v a="$spl" -v b="$best_spl" 'BEGIN { exit !(a > b) }'; then
    best=$d
    best_spl=$spl
  fi
done
snap=$(grep '"snapshot"' "$best/validation/best.json" | sed 's/.*: *"\(.*\)".*/\1/')
echo "shipping $best/$snap (validation SPL $best_spl)"
cp "$best/$snap" weights/sscnav-default.safetensors.tmp
mv weights/sscnav-default.safetensors.tmp weights/sscnav-default.safetensors
{
  echo "# The shipped SSCNav agent's run file: $best/config.toml (the record of the run that"
  echo "# trained weights/sscnav-default.safetensors, its snapshot $snap), paths relative to"
  echo "# weights/. Made by weights/training/sscnav-default/ship.sh."
  grep -v '^# The record of run' "$best/config.toml" | sed 's#"\.\./\.\./\.\./#"../#g'
} > weights/sscnav-default.toml.tmp
mv weights/sscnav-default.toml.tmp weights/sscnav-default.toml
