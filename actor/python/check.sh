#!/usr/bin/env bash
# The Python package check of CI: `sscnav` built with maturin (the dev profile, into the
# workspace's target directory, so it reuses the dependencies `cargo build --workspace`
# compiled) into a throwaway virtual environment, then its tests
# (actor/python/tests/test_sscnav.py: check_env, determinism, the evaluator against
# `actor eval`, bad arguments) and the docs/python.md example. Skips, saying so, when PyPI is
# unreachable. Uses the `actor` binary in BIN (default target/debug).
#   bash actor/python/check.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
BIN=${BIN:-target/debug}
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
start=$(date +%s)
python3 -m venv "$TMP/venv"
if ! "$TMP/venv/bin/pip" install --quiet "maturin>=1.5,<2" "gymnasium>=1.1" "numpy>=1.21"; then
  echo "SKIPPED: could not install maturin, gymnasium and numpy from PyPI (no network?); the Python package was not checked" >&2
  exit 0
fi
installed=$(date +%s)
VIRTUAL_ENV="$TMP/venv" PATH="$TMP/venv/bin:$PATH" \
  maturin develop --manifest-path actor/python/Cargo.toml --quiet
built=$(date +%s)
SSCNAV_BIN="$BIN" "$TMP/venv/bin/python" actor/python/tests/test_sscnav.py --bin "$BIN"
tested=$(date +%s)
"$TMP/venv/bin/python" docs/python_example.py --limit 3
done_=$(date +%s)
echo "python package check passed: venv + PyPI $((installed - start)) s, maturin build $((built - installed)) s, tests $((tested - built)) s, example $((done_ - tested)) s"
