#!/usr/bin/env python3
"""Success, SPL, return and collisions per block of training episodes of a run directory.

    python3 docs/learn-run/episode_curve.py RUN_DIR [EPISODES_PER_ROW] [ACTOR]

reads RUN_DIR/actor-ACTOR/episodes.jsonl (written by `actor run`; ACTOR defaults to 0,
rows of 100 episodes by default) and prints one line per block, as in training-episodes.txt.
"""
import json
import sys


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    run, width = sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 100
    actor = sys.argv[3] if len(sys.argv) > 3 else "0"
    path = f"{run}/actor-{actor}/episodes.jsonl"
    with open(path) as f:
        eps = [json.loads(line) for line in f if line.strip()]
    for i in range(0, len(eps), width):
        c = eps[i:i + width]
        mean = lambda k: sum(float(e[k]) for e in c) / len(c)
        print(f"episodes {i:4d}-{i + len(c) - 1:4d}  steps {c[-1]['env_steps']:6d}  "
              f"eps {c[-1]['epsilon']:.2f}  updates {c[-1]['weights_updates']:5d}  "
              f"SR {mean('success'):.3f}  SPL {mean('spl'):.3f}  "
              f"return {mean('episode_return'):6.2f}  collisions {mean('collisions'):5.1f}")


if __name__ == "__main__":
    main()
