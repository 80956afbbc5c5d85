"""Tests of the `sscnav` package, run as a plain script (no pytest needed; pytest collects
the same `test_*` functions):

    python actor/python/tests/test_sscnav.py [--bin target/debug]

`--bin` is where the `actor` binary is (for the evaluator-equality test); the repository
root is found from this file's place.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np
from gymnasium.utils.env_checker import check_env

import sscnav

ROOT = Path(__file__).resolve().parents[3]
TEST = ROOT / "data" / "episodes" / "test.json"
BIN = Path(os.environ.get("SSCNAV_BIN", ROOT / "target" / "debug"))
SMALL = dict(episodes=TEST, camera=(64, 48), max_steps=40)


def raises(kind, needle, f, *args, **kwargs):
    """Assert `f(*args, **kwargs)` raises `kind` with `needle` in its message; return it."""
    try:
        f(*args, **kwargs)
    except kind as e:
        assert needle in str(e), f"{kind.__name__} without {needle!r}: {e}"
        return e
    raise AssertionError(f"expected {kind.__name__} ({needle!r})")


def test_check_env_passes():
    env = sscnav.ObjectNavEnv(**SMALL)
    check_env(env, skip_render_check=False)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert obs["rgb"].shape == (48, 64, 3) and obs["rgb"].dtype == np.uint8
    assert obs["depth"].shape == (48, 64, 1) and obs["egomap"].shape == (64, 64)
    assert obs["rgb"].any() and (obs["depth"] > 0).any() and (obs["semantic"] < 40).any()
    assert np.array_equal(env.render(), obs["rgb"])
    for key in ("episode_id", "geodesic_distance", "success", "spl", "stop_reason"):
        assert key in info, key
    assert info["geodesic_distance"] > 0 and info["spl"] is None
    print(f"check_env passed; first episode {info['episode_id']} ({info['category']}, "
          f"{info['geodesic_distance']:.2f} m)")


def test_spatial_action_map():
    env = sscnav.ObjectNavEnv(actions="spatial", **SMALL)
    assert env.action_space.n == 64 * 64 + 1 and env.stop_action == 64 * 64
    check_env(env, skip_render_check=True)
    env = sscnav.ObjectNavEnv(actions="spatial", **SMALL)
    obs, info = env.reset(seed=2, options={"episode_index": 0})
    obs, r, term, trunc, info = env.step(10 * 64 + 32)  # 2 m straight ahead
    if info["collisions"] == 0:
        assert abs(obs["gps"][0] - 0.25) < 0.01 and abs(obs["gps"][1]) < 0.02, obs["gps"]
    raises(ValueError, "4096: stop", env.step, 4097)
    obs, r, term, trunc, info = env.step(env.stop_action)
    assert term and info["stop_reason"] == "agent"
    with tempfile.TemporaryDirectory() as d:
        r = sscnav.evaluate(lambda obs: 64 * 64, episodes=TEST, out=d, limit=2, actions="spatial",
                            name="stop-at-once")
        rows = [json.loads(l) for l in (Path(d) / "results.jsonl").read_text().splitlines()]
        assert all(row["steps"] == 1 for row in rows), rows
    print("spatial actions: check_env passes, a pixel ahead moves forward, 4096 stops")


def _rollout(env, seed, steps=25):
    obs, info = env.reset(seed=seed)
    frames, infos = [obs], [info]
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(int(rng.integers(0, 8)))
        frames.append(obs)
        infos.append((r, term, trunc, info))
        if term or trunc:
            break
    return frames, infos


def _same(a, b):
    return all(a[k].tobytes() == b[k].tobytes() and a[k].dtype == b[k].dtype for k in a) and a.keys() == b.keys()


def test_same_seed_same_bytes():
    f1, i1 = _rollout(sscnav.ObjectNavEnv(**SMALL), 5)
    f2, i2 = _rollout(sscnav.ObjectNavEnv(**SMALL), 5)
    assert len(f1) == len(f2) and all(_same(a, b) for a, b in zip(f1, f2))
    assert i1 == i2
    ids = {sscnav.ObjectNavEnv(**SMALL).reset(seed=s)[1]["episode_id"] for s in range(6)}
    assert len(ids) > 1, ids
    # VectorEnv's environment i runs what ObjectNavEnv.reset(seed=s + i) runs, byte for byte.
    venv = sscnav.VectorEnv(2, **SMALL)
    vobs, vinfo = venv.reset(seed=5)
    for i in range(2):
        sobs, sinfo = sscnav.ObjectNavEnv(**SMALL).reset(seed=5 + i)
        assert _same({k: v[i] for k, v in vobs.items()}, sobs)
        assert vinfo["episode_id"][i] == sinfo["episode_id"]
    venv.close()
    print(f"determinism: {len(f1)} observations byte-identical for seed 5; "
          f"{len(ids)} episodes from 6 seeds; VectorEnv(2) == ObjectNavEnv(seed 5, 6)")


def test_vector_env_autoreset():
    venv = sscnav.VectorEnv(2, **SMALL)
    assert venv.observation_space["rgb"].shape == (2, 48, 64, 3)
    obs, info = venv.reset(seed=1)
    first = info["episode_id"].copy()
    obs, rew, term, trunc, info = venv.step(np.array([sscnav.STOP, 0]))
    assert term[0] and not trunc[0] and info["stop_reason"][0] in ("agent", "stop_checker")
    assert not term[1] and info["_spl"][0] and not info["_spl"][1]
    obs, rew, term, trunc, info = venv.step(np.array([0, 0]))
    assert info["autoreset"][0] and not info["autoreset"][1]
    assert rew[0] == 0.0 and not term[0] and info["steps"][0] == 0
    assert info["steps"][1] == 2 and info["episode_id"][1] == first[1]
    assert venv.observation_space.contains(obs)
    venv.close()
    print("VectorEnv: stop terminates, the next step autoresets (next-step mode)")


def _run(cmd):
    p = subprocess.run(cmd, capture_output=True, text=True)
    assert p.returncode == 0, f"{cmd} failed:\n{p.stderr}"


class ForwardThenStop:
    """A deterministic Python policy: forward three times, then stop."""

    name = "forward-stop"

    def reset(self, start):
        assert {"episode_id", "goal", "objectgoal", "seed"} <= start.keys()
        self.t = 0

    def act(self, obs):
        assert obs["rgb"].shape == (120, 160, 3) and obs["rgb"].any()
        self.t += 1
        return sscnav.STOP if self.t > 3 else 0


def test_evaluator_equals_actor_eval():
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        t0 = time.time()
        _run([str(BIN / "actor"), "eval", "--agent", "frontier", "--episodes", str(TEST),
              "--limit", "3", "--out", str(d / "rust"), "--quiet"])
        t1 = time.time()
        r = sscnav.evaluate(sscnav.agents.Frontier(), episodes=TEST, out=d / "py", limit=3)
        t2 = time.time()
        for name in ("table.md", "table.csv", "results.jsonl", "eval.json"):
            a, b = (d / "rust" / name).read_bytes(), (d / "py" / name).read_bytes()
            assert a == b, f"{name} differs:\n{a.decode()}\n---\n{b.decode()}"
        assert r.table_md == (d / "rust" / "table.md").read_text() and r.episodes == 3
        print(f"evaluator: sscnav.evaluate(Frontier) == actor eval --agent frontier on 3 "
              f"episodes (table.md, table.csv, results.jsonl, eval.json byte-equal; "
              f"{t1 - t0:.1f} s vs {t2 - t1:.1f} s)")
        print(r.table_md)
        # A Python policy through the same evaluator: deterministic, its own row.
        p1 = sscnav.evaluate(ForwardThenStop(), episodes=TEST, out=d / "p1", limit=3)
        p2 = sscnav.evaluate(ForwardThenStop(), episodes=TEST, out=d / "p2", limit=3)
        assert (d / "p1" / "results.jsonl").read_bytes() == (d / "p2" / "results.jsonl").read_bytes()
        rows = [json.loads(l) for l in (d / "p1" / "results.jsonl").read_text().splitlines()]
        assert [r["agent"] for r in rows] == ["forward-stop"] * 3
        for row in rows:
            assert row["steps"] <= 4 and (row["steps"] == 4) == (row["stop_reason"] == "agent"), row
        assert "forward-stop" in p1.table_md and p1.episodes == 3
        # Resuming the same directory runs nothing again.
        again = sscnav.evaluate(ForwardThenStop(), episodes=TEST, out=d / "p1", limit=3)
        assert again.resumed == 3 and again.table_md == p1.table_md
        print("evaluator: a Python policy evaluated twice gives the same results.jsonl; resumes")


class Pattern:
    """A deterministic policy that walks a fixed pattern of sparse moves and never stops."""

    name = "pattern"
    moves = [0, 0, 0, 1, 0, 0, 7, 0, 2, 0, 0, 6]

    def reset(self, start=None):
        self.t = 0

    def act(self, obs):
        self.t += 1
        return self.moves[(self.t - 1) % len(self.moves)]


def test_env_with_stop_checker_matches_the_evaluator():
    """`ObjectNavEnv(stop_checker=True)` plays an episode as `evaluate` does: the same steps,
    success, SPL, path length and stop reason, episode by episode."""
    with tempfile.TemporaryDirectory() as d:
        sscnav.evaluate(Pattern(), episodes=TEST, out=d, limit=4, max_steps=60)
        rows = [json.loads(l) for l in (Path(d) / "results.jsonl").read_text().splitlines()]
    env = sscnav.ObjectNavEnv(episodes=TEST, max_steps=60, stop_checker=True)
    reasons = set()
    for row in rows:
        # The evaluator ran the file's first 4 episodes house by house: find this one's index.
        index = next(i for i in range(4)
                     if env.reset(options={"episode_index": i})[1]["episode_id"] == row["episode_id"])
        obs, info = env.reset(options={"episode_index": index})
        policy, done = Pattern(), False
        policy.reset()
        while not done:
            obs, _, term, trunc, info = env.step(policy.act(obs))
            done = term or trunc
        reasons.add(info["stop_reason"])
        for key in ("steps", "success", "collisions", "stop_reason"):
            assert info[key] == row[key], (key, info[key], row)
        for key in ("spl", "path_length", "geodesic_distance"):
            assert abs(info[key] - row[key]) < 1e-5, (key, info[key], row)
    print(f"stop checker: ObjectNavEnv(stop_checker=True) == evaluate on {len(rows)} episodes "
          f"(stop reasons {sorted(reasons)})")


def test_bad_arguments_raise_clear_exceptions():
    raises(ValueError, "'unicorn'", sscnav.ObjectNavEnv, categories=["bed", "unicorn"], **SMALL)
    raises(FileNotFoundError, "no-such.json", sscnav.ObjectNavEnv, episodes="no-such.json")
    raises(FileNotFoundError, "no-such.json", sscnav.evaluate, sscnav.agents.Frontier(),
           episodes="no-such.json", out=tempfile.mkdtemp())
    raises(ValueError, "not both", sscnav.ObjectNavEnv, episodes=TEST, split="train")
    raises(ValueError, "unknown split 'nope'", sscnav.ObjectNavEnv, split="nope")
    raises(ValueError, "unknown semantics", sscnav.ObjectNavEnv, semantics="magic", **SMALL)
    raises(ValueError, "needs segmentation_weights", sscnav.ObjectNavEnv, semantics="estimated", **SMALL)
    raises(ValueError, "camera 0x48", sscnav.ObjectNavEnv, episodes=TEST, camera=(0, 48))
    env = sscnav.ObjectNavEnv(**SMALL)
    raises(RuntimeError, "before reset", env.step, 0)
    env.reset(seed=0)
    raises(ValueError, "shape (2,)", env.step, np.array([1, 2]))
    raises(TypeError, "expected an int", env.step, 1.5)
    raises(ValueError, "action 9 out of range", env.step, 9)
    raises(ValueError, "unknown reset options", env.reset, options={"episode": 1})
    raises(ValueError, "out of range", env.reset, options={"episode_index": 10**6})
    env.close()
    raises(RuntimeError, "closed", env.step, 0)
    raises(RuntimeError, "closed", env.reset)
    venv = sscnav.VectorEnv(2, **SMALL)
    venv.reset(seed=0)
    raises(ValueError, "expected (2,)", venv.step, np.zeros(3, dtype=np.int64))
    raises(ValueError, "expected (2,)", venv.step, np.zeros((2, 1), dtype=np.int64))
    venv.close()
    raises(RuntimeError, "closed", venv.step, np.zeros(2, dtype=np.int64))
    raises(ValueError, "at least 1", sscnav.VectorEnv, 0, **SMALL)
    # A policy that raises, or answers nonsense: a Python exception naming the cause.
    out = tempfile.mkdtemp()
    e = raises(RuntimeError, "policy raised", sscnav.evaluate, lambda obs: 1 / 0,
               episodes=TEST, out=out, limit=1, name="boom")
    assert isinstance(e.__cause__, ZeroDivisionError), repr(e.__cause__)
    e = raises(RuntimeError, "policy raised", sscnav.evaluate, lambda obs: "left",
               episodes=TEST, out=tempfile.mkdtemp(), limit=1, name="words")
    assert isinstance(e.__cause__, TypeError) and "'left'" in str(e.__cause__)
    raises(TypeError, "neither callable", sscnav.evaluate, 42, episodes=TEST, out=tempfile.mkdtemp())
    raises(ValueError, "jobs=1", sscnav.evaluate, lambda o: 0, episodes=TEST,
           out=tempfile.mkdtemp(), jobs=2)
    print("bad arguments: every one raised a Python exception naming what is wrong")


def main():
    global BIN
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default=str(BIN))
    BIN = Path(ap.parse_args().bin)
    failed = 0
    for name, f in list(globals().items()):
        if name.startswith("test_") and callable(f):
            t0 = time.time()
            try:
                f()
                print(f"PASS {name} ({time.time() - t0:.1f} s)")
            except Exception:
                failed += 1
                traceback.print_exc()
                print(f"FAIL {name}")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
