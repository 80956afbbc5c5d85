#!/usr/bin/env bash
# Table I on test.json with the waypoint rows beside the paper's: every record of
# docs/table1/, docs/waypoint/ and docs/frontier-waypoint/, the baselines (their results already in
# docs/table1/report/baselines/: resumed, not run again). Writes docs/table1/report/table-test.md.
#   bash configs/waypoint/report.sh [BIN_DIR]   (default ./target/release)
set -euo pipefail
cd "$(dirname "$0")/../.."
B=${1:-./target/release}
G=""
for r in sscnav-s1 sscnav-s2 sscnav-s3 cf-s1 cf-s2 cf-s3 f-s1 bc-s1 sa-s1 est-sscnav-s1 est-cf-s1; do
  G="$G docs/table1/$r"
done
for r in docs/waypoint/*/ docs/frontier-waypoint/*/; do
  [ -f "$r/validation/best.json" ] && G="$G ${r%/}"
done
# shellcheck disable=SC2086
"$B/launch" report $G --out docs/table1/report --episodes data/episodes/test.json \
  --baselines frontier,frontier-confidence,random,oracle \
  --estimated-baselines frontier,frontier-confidence,oracle --jobs 2
