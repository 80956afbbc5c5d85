#!/usr/bin/env python3
"""A foreign client of a running sscnav-rs run, written from docs/ipc.md and
docs/ipc-learner.md with iceoryx2's official Python bindings (pip install iceoryx2==0.10.0).

It opens (never creates) the run's services, reads heartbeats, episode results and
transitions for a while, asks the completion server for one all-unknown map, and prints (or
writes with --json) what it decoded. It exits non-zero when a stream it was asked to check
(--expect) delivered nothing or a message broke a documented invariant.

    python3 docs/clients/python_client.py --run-dir runs/smoke --seconds 10 \\
        --expect heartbeats,transitions,completion --json out.json

The run's prefix and name come from <run-dir>/launch.jsonl (the last "launch" event) and
<run-dir>/config.toml, or from --prefix / --run.
"""

import argparse
import ctypes
import json
import math
import sys
import time

import iceoryx2 as iox2

# ---- layouts (docs/ipc.md, docs/ipc-learner.md) --------------------------------------


class Heartbeat(ctypes.Structure):
    """sscnav-heartbeat-v1, 112 bytes, alignment 8."""

    _fields_ = [
        ("layout_version", ctypes.c_uint32),
        ("kind", ctypes.c_uint8),
        ("state", ctypes.c_uint8),
        ("reserved", ctypes.c_uint8 * 2),
        ("id", ctypes.c_uint32),
        ("pid", ctypes.c_uint32),
        ("seq", ctypes.c_uint64),
        ("unix_ms", ctypes.c_uint64),
        ("env_steps", ctypes.c_uint64),
        ("episodes", ctypes.c_uint64),
        ("successes", ctypes.c_uint64),
        ("transitions", ctypes.c_uint64),
        ("updates", ctypes.c_uint64),
        ("requests", ctypes.c_uint64),
        ("lost", ctypes.c_uint64),
        ("replay_size", ctypes.c_uint64),
        ("loss", ctypes.c_float),
        ("mean_q", ctypes.c_float),
        ("epsilon", ctypes.c_float),
        ("rate", ctypes.c_float),
    ]

    @staticmethod
    def type_name():
        return "sscnav-heartbeat-v1"


class TransitionHeader(ctypes.Structure):
    """sscnav-transition-v1, 72 bytes, alignment 8 (user header; payload: [u8] state)."""

    _fields_ = [
        ("layout_version", ctypes.c_uint32),
        ("actor_id", ctypes.c_uint32),
        ("seq", ctypes.c_uint64),
        ("episode", ctypes.c_uint64),
        ("house_seed", ctypes.c_uint64),
        ("weights_updates", ctypes.c_uint64),
        ("step", ctypes.c_uint32),
        ("action", ctypes.c_uint32),
        ("reward", ctypes.c_float),
        ("epsilon", ctypes.c_float),
        ("cells", ctypes.c_uint16),
        ("goal", ctypes.c_uint8),
        ("top_k", ctypes.c_uint8),
        ("flags", ctypes.c_uint8),
        ("variant", ctypes.c_uint8),
        ("reserved", ctypes.c_uint8 * 2),
        ("payload_len", ctypes.c_uint32),
        ("env_steps", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name():
        return "sscnav-transition-v1"


class EpisodeResult(ctypes.Structure):
    """sscnav-episode-result-v1, 80 bytes, alignment 8."""

    _fields_ = [
        ("layout_version", ctypes.c_uint32),
        ("actor_id", ctypes.c_uint32),
        ("episode", ctypes.c_uint64),
        ("house_seed", ctypes.c_uint64),
        ("env_steps", ctypes.c_uint64),
        ("weights_updates", ctypes.c_uint64),
        ("steps", ctypes.c_uint32),
        ("collisions", ctypes.c_uint32),
        ("spl", ctypes.c_float),
        ("path_length", ctypes.c_float),
        ("geodesic_distance", ctypes.c_float),
        ("final_distance", ctypes.c_float),
        ("episode_return", ctypes.c_float),
        ("epsilon", ctypes.c_float),
        ("category", ctypes.c_uint8),
        ("success", ctypes.c_uint8),
        ("stop_reason", ctypes.c_uint8),
        ("variant", ctypes.c_uint8),
        ("reserved", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name():
        return "sscnav-episode-result-v1"


class RequestHeader(ctypes.Structure):
    """sscnav-completion-request-v1, 40 bytes, alignment 8."""

    _fields_ = [
        ("version", ctypes.c_uint32),
        ("cells", ctypes.c_uint32),
        ("seq", ctypes.c_uint64),
        ("listener_id", ctypes.c_uint64 * 2),
        ("client", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name():
        return "sscnav-completion-request-v1"


class ResponseHeader(ctypes.Structure):
    """sscnav-completion-response-v1, 128 bytes, alignment 8."""

    _fields_ = [
        ("version", ctypes.c_uint32),
        ("status", ctypes.c_uint32),
        ("cells", ctypes.c_uint32),
        ("client", ctypes.c_uint32),
        ("seq", ctypes.c_uint64),
        ("error_len", ctypes.c_uint32),
        ("error", ctypes.c_uint8 * 100),
    ]

    @staticmethod
    def type_name():
        return "sscnav-completion-response-v1"


KINDS = {1: "actor", 2: "learner", 3: "completion-server", 4: "launch", 5: "tool"}
FLAG_DONE, FLAG_TERMINAL = 1, 2
UNKNOWN = 40
NUM_CHANNELS = 41


def run_of(run_dir):
    """(prefix, run name) of a run directory: launch.jsonl's last launch event."""
    prefix = run = None
    with open(f"{run_dir}/launch.jsonl") as f:
        for line in f:
            e = json.loads(line)
            if e.get("event") == "launch":
                prefix, run = e["prefix"], e["run"]
    if prefix is None:
        sys.exit(f"{run_dir}/launch.jsonl: no launch event (the run never started)")
    return prefix, run


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run-dir")
    ap.add_argument("--prefix")
    ap.add_argument("--run")
    ap.add_argument("--cells", type=int, default=64)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--expect", default="heartbeats,transitions,completion",
                    help="streams that must deliver: heartbeats, transitions, episodes, completion")
    ap.add_argument("--json", help="write the decoded summary here")
    a = ap.parse_args()
    prefix, run = a.prefix, a.run
    if a.run_dir:
        prefix, run = run_of(a.run_dir)
    if not prefix or not run:
        sys.exit("give --run-dir, or --prefix and --run")

    iox2.set_log_level_from_env_or(iox2.LogLevel.Warn)
    config = iox2.config.global_config()
    config.global_cfg.prefix = iox2.FileName.new(f"sscnav_{prefix}_")
    node = iox2.NodeBuilder.new().name(iox2.NodeName.new("python-client")).config(config).create(
        iox2.ServiceType.Ipc)

    def name(channel):
        return iox2.ServiceName.new(f"sscnav/{run}/{channel}")

    # Open only: a client never creates a service (it would fix the limits for the run).
    hb_sub = node.service_builder(name("heartbeats")).publish_subscribe(Heartbeat).open() \
        .subscriber_builder().create()
    ep_sub = node.service_builder(name("episode-results")).publish_subscribe(EpisodeResult).open() \
        .subscriber_builder().create()
    tr_sub = (node.service_builder(name("transitions"))
              .publish_subscribe(iox2.Slice[ctypes.c_uint8]).user_header(TransitionHeader).open()
              .subscriber_builder().create())

    problems = []
    heartbeats = {}
    transitions = {}  # actor -> [count, last seq, last episode, last step, done]
    episodes = []
    deadline = time.monotonic() + a.seconds
    while time.monotonic() < deadline:
        while (s := hb_sub.receive()) is not None:
            h = s.payload().contents
            key = f"{KINDS.get(h.kind, h.kind)}-{h.id}"
            heartbeats[key] = {"pid": h.pid, "state": h.state, "seq": h.seq, "env_steps": h.env_steps,
                               "transitions": h.transitions, "updates": h.updates,
                               "requests": h.requests, "lost": h.lost}
        while (s := ep_sub.receive()) is not None:
            e = s.payload().contents
            episodes.append({"actor": e.actor_id, "episode": e.episode, "steps": e.steps,
                             "success": e.success, "spl": e.spl})
        while (s := tr_sub.receive()) is not None:
            h = s.user_header().contents
            n = s.payload().len()
            expected = (2 * h.top_k + 1) * h.cells * h.cells
            if n != h.payload_len or n != expected:
                problems.append(f"transition of actor {h.actor_id} seq {h.seq}: {n} bytes, "
                                f"header says {h.payload_len}, layout {expected}")
            t = transitions.setdefault(h.actor_id, [0, None, None, None, False])
            if t[1] is not None and h.seq == t[1] + 1:
                same = h.episode == t[2]
                if same and (t[4] or h.step != t[3] + 1):
                    problems.append(f"actor {h.actor_id} seq {h.seq}: step {h.step} after {t[3]}")
                if not same and h.step != 0:
                    problems.append(f"actor {h.actor_id} seq {h.seq}: a new episode at step {h.step}")
            done = bool(h.flags & FLAG_DONE)
            if done and not h.flags & FLAG_TERMINAL:
                problems.append(f"actor {h.actor_id} seq {h.seq}: done but not terminal")
            t[:] = [t[0] + 1, h.seq, h.episode, h.step, done]
        node.wait(iox2.Duration.from_millis(50))

    completion = None
    if "completion" in a.expect:
        completion = ask_completion(node, name, a.cells, problems)

    summary = {
        "prefix": prefix, "run": run,
        "heartbeats": heartbeats,
        "transitions": {str(k): {"received": v[0], "last_seq": v[1]} for k, v in transitions.items()},
        "episodes": len(episodes), "first_episodes": episodes[:3],
        "completion": completion, "problems": problems,
    }
    text = json.dumps(summary, indent=2)
    print(text)
    if a.json:
        with open(a.json, "w") as f:
            f.write(text + "\n")
    want = set(x for x in a.expect.split(",") if x)
    missing = [w for w, got in [("heartbeats", heartbeats), ("transitions", transitions),
                                ("episodes", episodes), ("completion", completion)]
               if w in want and not got]
    if missing or problems:
        sys.exit(f"nothing on {missing}; problems: {problems[:5]}")


def ask_completion(node, name, cells, problems):
    """One all-unknown map to the completion server; the decoded answer's summary."""
    service = (node.service_builder(name("completion"))
               .request_response(iox2.Slice[ctypes.c_uint8], iox2.Slice[ctypes.c_float])
               .request_header(RequestHeader).response_header(ResponseHeader).open())
    client = service.client_builder().initial_max_slice_len(cells * cells).create()
    wake = node.service_builder(name("completion/server-wake")).event().open().notifier_builder().create()
    req = client.loan_slice_uninit(cells * cells)
    hdr = req.user_header().contents
    hdr.version, hdr.cells, hdr.seq, hdr.client = 1, cells, 1, 99
    hdr.listener_id[0] = hdr.listener_id[1] = 0  # (0, 0): wake every listener
    payload = req.payload()
    for i in range(cells * cells):
        payload[i] = UNKNOWN
    pending = req.assume_init().send()
    wake.notify()
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        r = pending.receive()
        if r is not None:
            h = r.user_header().contents
            values = r.payload()
            n = values.len()
            if h.status != 0:
                problems.append(f"completion refused: status {h.status}: "
                                f"{bytes(h.error[:h.error_len]).decode(errors='replace')}")
                return None
            expected = (NUM_CHANNELS + 1) * cells * cells
            if n == 4 * expected:
                # The 0.10.0 Python bindings report an f32 response slice's length in bytes
                # (a request's u8 slice: bytes = elements); the values index by element.
                n = expected
            if n != expected or h.seq != 1 or h.client != 99:
                problems.append(f"completion answer: {n} values, seq {h.seq}, client {h.client}")
                return None
            n2 = cells * cells
            cell = n2 // 2 + cells // 2
            probs = [values[c * n2 + cell] for c in range(NUM_CHANNELS)]
            conf = [values[NUM_CHANNELS * n2 + i] for i in range(0, n2, 97)]
            if abs(sum(probs) - 1.0) > 1e-3 or not all(0.0 <= c <= 1.0 and math.isfinite(c) for c in conf):
                problems.append(f"completion answer: softmax sums to {sum(probs)}, confidence {conf[:4]}")
            return {"values": n, "centre_argmax": max(range(NUM_CHANNELS), key=lambda c: probs[c]),
                    "centre_softmax_sum": sum(probs), "confidence_min": min(conf), "confidence_max": max(conf)}
        node.wait(iox2.Duration.from_millis(20))
    problems.append("no completion answer within 30 s")
    return None


if __name__ == "__main__":
    main()
