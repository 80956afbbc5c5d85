#!/usr/bin/env python3
"""The table and the checks of a soak (bench/soak.sh writes the inputs).

usage: soak_report.py OUT_DIR PREFIX

Reads OUT/rss.tsv (RSS of every process each minute), OUT/run/progress.jsonl (launch's
samples), OUT/run/launch.jsonl (its events) and lists /dev/shm for files of PREFIX. Writes
OUT/soak.md and exits 1 when a check fails: the run stopped as interrupted; published =
received + lost; env steps, updates and completion requests grew in every minute after the
first two (no stall); RSS of every process after warm-up (minute 3 on) grew by at most 10 %
+ 20 MB; no file of the prefix left; no restart.
"""

import glob
import json
import os
import sys
from collections import defaultdict

WARMUP_MIN = 3


def jsonl(path):
    out = []
    with open(path) as f:
        for line in f:
            line = line.strip()
            if line:
                try:
                    out.append(json.loads(line))
                except json.JSONDecodeError:
                    pass
    return out


def main():
    out, prefix = sys.argv[1], sys.argv[2]
    checks = []

    rss = defaultdict(dict)  # process -> minute -> MB
    with open(os.path.join(out, "rss.tsv")) as f:
        next(f)
        for line in f:
            t, name, _pid, mb = line.rstrip("\n").split("\t")
            rss[name][int(t)] = max(rss[name].get(int(t), 0.0), float(mb))
    minutes = sorted({t for m in rss.values() for t in m})
    last = minutes[-1] if minutes else 0

    samples = jsonl(os.path.join(out, "run", "progress.jsonl"))
    events = jsonl(os.path.join(out, "run", "launch.jsonl"))
    stopped = [e for e in events if e.get("event") == "stopped"]
    restarts = [e for e in events if e.get("event") == "restart"]

    # Per-minute growth of the counters (from launch's samples).
    by_min = {}
    for s in samples:
        by_min[int(s["t_s"] // 60)] = s
    stalls = []
    mins = sorted(by_min)
    for a, b in zip(mins, mins[1:]):
        if b < 2:
            continue
        for key in ("env_steps", "updates", "completion_requests"):
            if by_min[b][key] <= by_min[a][key]:
                stalls.append(f"{key} did not grow in minute {b}")
    checks.append(("no stall (env steps, updates, completion requests grow every minute)", not stalls, "; ".join(stalls)))

    acc = stopped[-1].get("transitions", {}) if stopped else {}
    checks.append(("stopped as interrupted", bool(stopped) and stopped[-1].get("reason") == "interrupted", str(stopped[-1:] )))
    checks.append(("published = received + lost", acc.get("unaccounted") == 0 and acc.get("published", 0) > 0, json.dumps(acc)))
    checks.append(("no restart", not restarts, f"{len(restarts)} restarts"))
    left = glob.glob(f"/dev/shm/sscnav_{prefix}_*") + glob.glob(f"/tmp/iceoryx2/**/sscnav_{prefix}_*", recursive=True)
    checks.append(("no file of the prefix left", not left, " ".join(left[:5])))

    growth = []
    for name, m in sorted(rss.items()):
        after = [m[t] for t in sorted(m) if t >= WARMUP_MIN]
        if len(after) >= 2 and after[-1] > after[0] * 1.10 + 20:
            growth.append(f"{name}: {after[0]:.0f} → {after[-1]:.0f} MB")
    checks.append(("RSS flat after warm-up (≤ +10 % + 20 MB from minute 3)", not growth, "; ".join(growth)))

    cols = [t for t in minutes if t in (1, WARMUP_MIN) or t % 5 == 0 or t == last]
    lines = ["# Soak", "", f"{last + 1} minutes, `bash bench/soak.sh` (configs/soak.toml: completion server, learner, 8 actors on this machine).", ""]
    lines.append("RSS (MB) by minute:")
    lines.append("")
    lines.append("| process | " + " | ".join(f"{t} min" for t in cols) + " |")
    lines.append("|---|" + "---:|" * len(cols))
    for name, m in sorted(rss.items()):
        lines.append(f"| {name} | " + " | ".join(f"{m[t]:.0f}" if t in m else "" for t in cols) + " |")
    if samples:
        s = samples[-1]
        lines += ["", f"At the end: {s['env_steps']} env steps, {s['episodes']} episodes, {s['updates']} updates, "
                  f"{s['completion_requests']} completion requests answered, {s['restarts']} restarts.",
                  f"Transitions: {json.dumps(acc)}."]
    lines += ["", "| check | result | detail |", "|---|---|---|"]
    for what, ok, detail in checks:
        lines.append(f"| {what} | {'pass' if ok else 'FAIL'} | {detail if not ok else ''} |")
    text = "\n".join(lines) + "\n"
    with open(os.path.join(out, "soak.md"), "w") as f:
        f.write(text)
    print(text)
    sys.exit(0 if all(ok for _, ok, _ in checks) else 1)


if __name__ == "__main__":
    main()
