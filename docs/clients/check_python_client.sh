#!/usr/bin/env bash
# The foreign-client check of CI: iceoryx2's official Python bindings in a throwaway virtual
# environment, docs/clients/python_client.py against a smoke run (configs/smoke.toml with a
# budget it never reaches), every stream decoded and checked, the run stopped with SIGINT and
# no file of its prefix left. Uses the binaries in BIN (default target/debug).
#   bash docs/clients/check_python_client.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
BIN=${BIN:-target/debug}
ROOT=$(pwd)
TMP=$(mktemp -d)
PREFIX="pyclient-$$"
LAUNCH=""
cleanup() {
  if [[ -n "$LAUNCH" ]] && kill -0 "$LAUNCH" 2>/dev/null; then kill -KILL -- "-$LAUNCH" 2>/dev/null || true; fi
  rm -rf "$TMP"
}
trap cleanup EXIT
python3 -m venv "$TMP/venv"
if ! "$TMP/venv/bin/pip" install --quiet iceoryx2==0.10.0; then
  echo "SKIPPED: could not install iceoryx2==0.10.0 from PyPI (no network?); the Python client was not checked" >&2
  exit 0
fi
sed -e 's/^total_updates = 40$/total_updates = 100000000/' \
    -e "s#\"data/episodes/test.json\"#\"$ROOT/data/episodes/test.json\"#" \
    -e "s#\"weights/completion-default.safetensors\"#\"$ROOT/weights/completion-default.safetensors\"#" \
    configs/smoke.toml > "$TMP/run.toml"
grep -q 'total_updates = 100000000' "$TMP/run.toml"
RAYON_NUM_THREADS=1 setsid "$BIN/launch" train "$TMP/run.toml" --run-dir "$TMP/run" \
  --prefix "$PREFIX" --quiet --bin-dir "$BIN" > "$TMP/launch.log" 2>&1 &
LAUNCH=$!
# Wait (at most 5 minutes) until the learner has updated: every stream is flowing then.
for _ in $(seq 300); do
  if grep -q '"kind": "learner"' "$TMP/run/processes.json" 2>/dev/null \
     && python3 -c "import json,sys; sys.exit(0 if any(p['kind']=='learner' and p['updates']>0 for p in json.load(open('$TMP/run/processes.json'))) else 1)" 2>/dev/null; then
    break
  fi
  kill -0 "$LAUNCH" 2>/dev/null || { cat "$TMP/launch.log"; exit 1; }
  sleep 1
done
"$TMP/venv/bin/python" docs/clients/python_client.py --run-dir "$TMP/run" --seconds 8 \
  --expect heartbeats,transitions,episodes,completion --json "$TMP/decoded.json" > /dev/null
python3 - "$TMP/decoded.json" <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
kinds = {k.rsplit("-", 1)[0] for k in d["heartbeats"]}
assert {"actor", "learner", "completion-server"} <= kinds, kinds
assert sum(t["received"] for t in d["transitions"].values()) > 0, d["transitions"]
assert d["episodes"] > 0
c = d["completion"]
assert c["values"] == 42 * 64 * 64 and abs(c["centre_softmax_sum"] - 1) < 1e-3, c
print(f"python client: heartbeats of {sorted(kinds)}, "
      f"{sum(t['received'] for t in d['transitions'].values())} transitions, "
      f"{d['episodes']} episode results, a completion of {c['values']} values decoded")
PY
kill -INT "$LAUNCH"
wait "$LAUNCH"
LAUNCH=""
left=$(ls /dev/shm | grep -c "^sscnav_${PREFIX}_" || true)
if [[ "$left" != "0" ]]; then
  echo "files of prefix $PREFIX left in /dev/shm: $left" >&2
  exit 1
fi
echo "python client check passed"
