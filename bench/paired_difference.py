#!/usr/bin/env python3
"""Paired difference of two evaluations on the same episodes: mean of (A - B) per episode for
success and SPL, with a bootstrap 95 % interval over episodes (2,000 resamples, seed 0).

    python3 bench/paired_difference.py runs/eval-A/results.jsonl runs/eval-B/results.jsonl

Pairing removes the episodes' own difficulty from the comparison, so the interval of the
difference is narrower than the two rows' intervals side by side."""
import json
import random
import sys


def load(path):
    out = {}
    with open(path) as f:
        for n, line in enumerate(f, 1):
            line = line.strip()
            if not line:
                continue
            try:
                r = json.loads(line)
                out[r["episode_id"]] = r
            except (json.JSONDecodeError, KeyError) as e:
                sys.exit(f"{path}: line {n}: not an episode result ({e})")
    return out


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    a, b = load(sys.argv[1]), load(sys.argv[2])
    ids = sorted(set(a) & set(b))
    if not ids:
        sys.exit("no episode id in both files")
    if len(ids) != len(a) or len(ids) != len(b):
        print(f"note: {len(a)} and {len(b)} episodes, {len(ids)} in both (compared)")
    print(f"A = {sys.argv[1]} ({a[ids[0]]['agent']}), B = {sys.argv[2]} ({b[ids[0]]['agent']}), {len(ids)} episodes")
    for key in ["success", "spl"]:
        d = [float(a[i][key]) - float(b[i][key]) for i in ids]
        mean = sum(d) / len(d)
        rng = random.Random(0)
        boot = sorted(
            sum(d[rng.randrange(len(d))] for _ in d) / len(d) for _ in range(2000)
        )
        print(f"{key:8s} A - B = {mean:+.3f}  95 % interval [{boot[50]:+.3f}, {boot[1949]:+.3f}]")


if __name__ == "__main__":
    main()
