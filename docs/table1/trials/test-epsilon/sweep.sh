#!/bin/bash
# Test-time epsilon on validation episodes (first 100 of val.json): every snapshot of a run
# directory runs/table1/RUN (its learner keeps them), results in runs/eps-trial/.
# Usage: bash docs/table1/trials/test-epsilon/sweep.sh RUN EPSILON
cd "$(dirname "$0")/../../../.."
mkdir -p runs/eps-trial
run=$1; eps=$2
for w in runs/table1/$run/learner/snapshots/q-*.safetensors; do
  u=$(basename $w .safetensors | sed 's/q-0*//')
  ./target/release/actor eval --agent dqn --weights $w --run-file runs/table1/$run/config.toml \
    --episodes data/episodes/val.json --limit 100 --epsilon $eps \
    --out runs/eps-trial/$run-u$u-eps$eps --quiet > runs/eps-trial/$run-u$u-eps$eps.txt 2>&1
done
