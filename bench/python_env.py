"""Env steps/s from Python (`sscnav.ObjectNavEnv`, `sscnav.VectorEnv(n)`) beside the same loop
in Rust (`actor bench env`), one run, one markdown table.

    python bench/python_env.py --bin target/release [--sizes 128x128,160x120] [--ns 1,2,4]

Every row steps random sparse actions (0..8, never stop) in the first `--episodes` episodes
of `data/episodes/test.json` with `max_steps` beyond the timed window, so no reset or house
construction falls inside it; observations carry rgb, depth, semantic, goal, compass and gps
(`egomap=False`: `actor bench env` builds no map either). The Rust row is `actor bench env`'s
rgb row (its spatial actions through `Env::step` on one thread). Python rows count steps of
all `n` environments; their ratio is to the Rust row of the same size.
"""

import argparse
import re
import subprocess
import time
from pathlib import Path

import numpy as np

import sscnav

ROOT = Path(__file__).resolve().parents[1]
TEST = ROOT / "data" / "episodes" / "test.json"


def rust_steps_per_s(bin_dir, w, h, episodes, steps):
    out = subprocess.run(
        [str(Path(bin_dir) / "actor"), "bench", "env", "--episodes", str(TEST), "--count", str(episodes),
         "--steps", str(steps), "--width", str(w), "--height", str(h)],
        capture_output=True, text=True, check=True,
    ).stdout
    rows = [l for l in out.splitlines() if l.startswith("|") and re.search(r"\d", l)]
    # The second data row is the one with colour (rgb + depth + ids), as the Python rows.
    return float(rows[-1].split("|")[2].replace(",", "").strip())


def python_single(w, h, episodes, steps):
    env = sscnav.ObjectNavEnv(episodes=TEST, camera=(w, h), max_steps=10**6, egomap=False)
    rng = np.random.default_rng(0)
    total, spent = 0, 0.0
    for i in range(episodes):
        env.reset(seed=i, options={"episode_index": i})
        acts = rng.integers(0, 8, steps)
        t = time.perf_counter()
        for a in acts:
            env.step(int(a))
        spent += time.perf_counter() - t
        total += steps
    env.close()
    return total / spent


def python_vector(n, w, h, episodes, steps):
    venv = sscnav.VectorEnv(n, episodes=TEST, camera=(w, h), max_steps=10**6, egomap=False)
    rng = np.random.default_rng(0)
    total, spent = 0, 0.0
    for i in range(max(1, episodes // n)):
        venv.reset(seed=1000 * i)
        acts = rng.integers(0, 8, (steps, n))
        t = time.perf_counter()
        for a in acts:
            venv.step(a)
        spent += time.perf_counter() - t
        total += steps * n
    venv.close()
    return total / spent


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default=str(ROOT / "target" / "release"))
    ap.add_argument("--sizes", default="128x128,160x120")
    ap.add_argument("--ns", default="1,2,4")
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--steps", type=int, default=200)
    a = ap.parse_args()
    print(f"# Env steps/s, {a.episodes} episodes x {a.steps} random actions per row\n")
    print("| size (w×h) | loop | env steps/s | vs Rust loop |")
    print("|---|---|---:|---:|")
    for size in a.sizes.split(","):
        w, h = (int(v) for v in size.split("x"))
        rust = rust_steps_per_s(a.bin, w, h, a.episodes, a.steps)
        print(f"| {w}×{h} | Rust `actor bench env` (1 thread) | {rust:,.0f} | 1.00 |")
        single = python_single(w, h, a.episodes, a.steps)
        print(f"| {w}×{h} | Python `ObjectNavEnv` | {single:,.0f} | {single / rust:.2f} |")
        for n in (int(v) for v in a.ns.split(",")):
            v = python_vector(n, w, h, max(a.episodes, n), a.steps)
            print(f"| {w}×{h} | Python `VectorEnv({n})` | {v:,.0f} | {v / rust:.2f} |")


if __name__ == "__main__":
    main()
