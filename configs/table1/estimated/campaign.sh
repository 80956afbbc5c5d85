#!/bin/bash
# The estimated-semantics rows of Table I, from the repository root, in
# pieces: every step resumes where the last stopped (the training runs from their checkpoints,
# the report's evaluations from their results files), so after an interruption (SIGTERM to the
# `launch` process stops it cleanly) run this again with the same arguments.
#   1. train SSCNav and -CF with estimated semantics (configs/table1/estimated/*.toml);
#   2. record each run under docs/table1/est-<variant>-s1/ (`launch export-run`);
#   3. the report on both test files with the nine G+ runs and the two estimated ones: the G+
#      rows are reused, the estimated rows evaluated, and the baselines frontier, the
#      completion-guided frontier and oracle run a second time with the network (random's
#      500-step episodes, ~1.3 h on 2 cores with it, only with ground truth).
# Usage: configs/table1/estimated/campaign.sh [BIN_DIR]   (default ./target/release; a copy of
# the release binaries keeps a rebuild of the tree from changing a campaign under way).
# Cost on 2 cores: a few hours per training run (segmentation is ~80 % of an actor step and each
# validation point is 100 segmented episodes) and about as much per estimated row of the report.
set -euo pipefail
B=${1:-./target/release}
mkdir -p runs/table1
for v in sscnav cf; do
  run=runs/table1/est-$v-s1
  # A run already recorded (its record committed under docs/) is not trained again.
  if [ -f docs/table1/est-$v-s1/train.log ]; then
    echo "est-$v-s1: recorded in docs/table1/est-$v-s1, not trained again"
    continue
  fi
  # Once the learner is done, the validator's backlog is evaluated two snapshots at a time.
  "$B/launch" train configs/table1/estimated/$v-s1.toml --run-dir $run --validation-jobs 2 2>&1 \
    | tee -a $run.log
  # The snapshots a stopped run left unevaluated (nothing when its curve is complete).
  "$B/launch" validate configs/table1/estimated/$v-s1.toml --run-dir $run --jobs 2 2>&1 \
    | tee -a $run.log
  "$B/launch" export-run $run --out docs/table1/est-$v-s1
  sed 's/\x1b\[[0-9;]*m//g' $run.log > docs/table1/est-$v-s1/train.log
done
G=""
for r in sscnav-s1 sscnav-s2 sscnav-s3 cf-s1 cf-s2 cf-s3 f-s1 bc-s1 sa-s1; do G="$G docs/table1/$r"; done
# shellcheck disable=SC2086
"$B/launch" report $G docs/table1/est-sscnav-s1 docs/table1/est-cf-s1 --out docs/table1/report \
  --baselines frontier,frontier-confidence,random,oracle \
  --estimated-baselines frontier,frontier-confidence,oracle --jobs 2
