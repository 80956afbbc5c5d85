#!/usr/bin/env python3
"""Time the reference networks of `common::nets::unet` in PyTorch on the CPU.

Same layer structure, widths, sizes, batches, losses and optimizer as
`completion-server bench-nets`: batch 1 is an inference forward (eval, no_grad), larger
batches a training step (forward, loss, backward, AdamW). Prints the same markdown table;
`--json FILE` writes JSON lines that `completion-server bench-nets --pytorch FILE` merges
into its own table. Not run in CI (needs `pip install torch`).

`--pipeline` instead times, written the ordinary dense PyTorch way, the two network paths
that `actor bench run` times: (1) one greedy actor step at batch 1 (eval, no_grad): observed
map bytes -> 42-channel encoding -> completion net -> softmax -> confidence net (83 channels:
the 42 + the softmax kept as its top 4 classes, `--confidence-input top4`, the shipped weights)
-> sigmoid -> keep observed cells -> compact top-4 state quantised to u8 -> 87-channel Q input
-> Q net -> arg-max over the `cells²` action map; and (2) one double-DQN update of batch
`--batch` (expansion of the B compact states s and s' included, a* = argmax Q_online(s'),
y = r + 0.99 Q_target(s')[a*], mean Huber loss of Q_online(s)[a], backward, Adam lr 1e-4).
Both Q nets use per-sample normalisation (instance norm with a learned affine, no running
statistics) in place of every batch norm, as the Rust Q net does; the completion and
confidence nets use eval-mode batch norm. Networks carry fresh seeded weights (their cost
does not depend on the values). Rows, named as in the Rust table: "completion + confidence
(batch 1)", "state + Q forward (batch 1)", "full step (networks only)" (both, timed end to
end) and "double-DQN update, batch B". The geometry planes of the Q input are built once (a
constant buffer, as a PyTorch user would keep them); everything else is inside the timing.

    python3 bench/pytorch_nets.py --pipeline --preset default --thread-counts 1 \\
        --batch 32 --warmup 1 --iters 5 --json out/torch-pipeline-default.jsonl
    python3 bench/pytorch_nets.py --pipeline --preset paper --thread-counts 1,2
    python3 bench/pytorch_nets.py --pipeline --self-test   # checks, then exits

`--preset` picks widths and map size together in this mode (default: 64², paper: 128²);
`--json` writes one line per row with "row", "preset", "cells", "threads", "batch",
"backend": "pytorch-dense", "median_ms", "samples_ms". `--self-test` checks the Q input
expansion against a per-cell loop, keep-observed, and that per-sample norm makes a sample's
Q map the same alone as in a batch (to 1e-5).
"""
import argparse
import copy
import json
import math
import statistics
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

WIDTHS = {"default": [16, 32, 64, 64], "paper": [32, 64, 128, 128]}
IN_CHANNELS = {"completion": 42, "q": 87}
OUT_CHANNELS = {"completion": 41, "q": 1}


def per_sample_norm(c):
    """Batch norm that normalises each sample by its own per-channel spatial statistics."""
    return nn.InstanceNorm2d(c, affine=True, track_running_stats=False)


class ConvBnRelu(nn.Module):
    def __init__(self, cin, cout, k, stride, norm=nn.BatchNorm2d):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, k, stride, k // 2, bias=False)
        self.bn = norm(cout)

    def forward(self, x):
        return F.relu(self.bn(self.conv(x)))


class ResBlock(nn.Module):
    def __init__(self, cin, cout, stride, norm=nn.BatchNorm2d):
        super().__init__()
        self.conv1 = ConvBnRelu(cin, cout, 3, stride, norm)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = norm(cout)
        self.down = None
        if stride != 1 or cin != cout:
            self.down = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, 0, bias=False), norm(cout))

    def forward(self, x):
        y = self.bn2(self.conv2(self.conv1(x)))
        return F.relu(y + (x if self.down is None else self.down(x)))


class UpBlock(nn.Module):
    def __init__(self, cin, cskip, cout, norm=nn.BatchNorm2d):
        super().__init__()
        self.conv = ConvBnRelu(cin + cskip, cout, 3, 1, norm)

    def forward(self, x, skip):
        up = F.interpolate(x, scale_factor=2, mode="nearest")
        return self.conv(torch.cat([up, skip], 1))


class ResUNet(nn.Module):
    def __init__(self, cin, cout, widths, norm=nn.BatchNorm2d):
        super().__init__()
        w0, w1, w2, w3 = widths
        n = norm
        self.stem = ConvBnRelu(cin, w0, 7, 2, n)
        self.down = nn.ModuleList(
            [ResBlock(w0, w0, 1, n), ResBlock(w0, w1, 2, n), ResBlock(w1, w2, 2, n), ResBlock(w2, w3, 2, n)]
        )
        self.up = nn.ModuleList(
            [
                UpBlock(w3, w2, w2, n),
                UpBlock(w2, w1, w1, n),
                UpBlock(w1, w0, w0, n),
                UpBlock(w0, w0, w0, n),
                UpBlock(w0, cin, w0, n),
            ]
        )
        self.head = nn.Conv2d(w0, cout, 1, 1, 0, bias=True)

    def forward(self, x):
        s1 = self.stem(x)
        d1 = self.down[0](F.max_pool2d(s1, 2))
        d2 = self.down[1](d1)
        d3 = self.down[2](d2)
        d4 = self.down[3](d3)
        u = self.up[0](d4, d3)
        u = self.up[1](u, d2)
        u = self.up[2](u, d1)
        u = self.up[3](u, s1)
        u = self.up[4](u, x)
        return self.head(u)


def time_row(net, preset, size, batch, threads, warmup, iters):
    torch.set_num_threads(threads)
    torch.manual_seed(size * 1000 + batch)
    cin = IN_CHANNELS[net]
    model = ResUNet(cin, OUT_CHANNELS[net], WIDTHS[preset])
    x = torch.rand(batch, cin, size, size) * 2 - 1
    labels = torch.randint(0, 41, (batch, size, size))
    actions = torch.randint(0, size * size, (batch,))
    q_target = torch.rand(batch) * 2 - 1
    train = batch > 1
    if train:
        model.train()
        opt = torch.optim.AdamW(model.parameters(), lr=1e-3, weight_decay=0.01)
    else:
        model.eval()

    def step():
        if not train:
            with torch.no_grad():
                model(x).sum().item()
            return
        y = model(x)
        if net == "completion":
            loss = F.cross_entropy(y, labels)
        else:
            qa = y.reshape(batch, -1).gather(1, actions[:, None]).squeeze(1)
            loss = ((qa - q_target) ** 2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    samples = timed(step, warmup, iters)
    return {
        "net": net,
        "size": size,
        "batch": batch,
        "threads": threads,
        "step": "train" if train else "infer",
        "backend": "pytorch",
        "median_ms": statistics.median(samples),
        "samples_ms": samples,
    }


# --- `--pipeline`: the actor step and the double-DQN update of `actor bench run` -------------

NUM_CHANNELS = 41  # map channels 0..=40
UNKNOWN = 40  # the unknown label
TOP_K = 4
PIPELINE_CELLS = {"default": 64, "paper": 128}
GOAL = 3  # target channel of every state here


def observed_map(cells, gen):
    """`cells²` u8 labels: about a quarter observed (random labels 0..39 in a ragged blob
    around the centre, where the agent is), the rest unknown (40)."""
    rr, cc = torch.meshgrid(torch.arange(cells) + 0.5, torch.arange(cells) + 0.5, indexing="ij")
    y, x = rr - cells / 2, cc - cells / 2
    theta = torch.atan2(y, x)
    phase = torch.rand(3, generator=gen) * 2 * math.pi
    wobble = 1 + 0.12 * torch.sin(3 * theta + phase[0]) + 0.08 * torch.sin(5 * theta + phase[1])
    radius = cells * math.sqrt(0.25 / math.pi) * wobble
    inside = (x * x + y * y).sqrt() < radius
    labels = torch.randint(0, UNKNOWN, (cells, cells), generator=gen, dtype=torch.uint8)
    return torch.where(inside, labels, torch.full_like(labels, UNKNOWN))


def geometry_planes(cells):
    """Channels 83..86 of the Q input: right, forward, distance of each cell centre."""
    step = 2.0 / cells
    idx = torch.arange(cells, dtype=torch.float32) + 0.5
    forward = (1 - idx * step)[:, None].expand(cells, cells)
    right = (-1 + idx * step)[None, :].expand(cells, cells)
    return torch.stack([right, forward, (right * right + forward * forward).sqrt()])


def encode_observed(labels):
    """(B, cells, cells) u8 -> the 42-channel completion input: one-hot of the 41 channels +
    the observed mask."""
    lab = labels.long()
    onehot = F.one_hot(lab, NUM_CHANNELS).permute(0, 3, 1, 2).float()
    observed = (lab != UNKNOWN).float()[:, None]
    return torch.cat([onehot, observed], 1)


CONFIDENCE_INPUT = "top4"


def keep_top4(probs):
    """The top 4 classes of each cell's softmax, the others 0 (the shipped confidence input)."""
    v, i = probs.topk(4, dim=1)
    return torch.zeros_like(probs).scatter_(1, i, v)


def complete(completion, confidence, labels):
    """Completion softmax (B, 41, H, W) and confidence (B, H, W), observed cells kept as
    observed (one-hot, confidence 1). The confidence net reads the top-4 softmax
    (`--confidence-input top4`, the shipped weights) or the full softmax (`softmax`, the
    paper's input); either way a dense 83-channel convolution here."""
    x = encode_observed(labels)
    probs = F.softmax(completion(x), 1)
    cin = keep_top4(probs) if CONFIDENCE_INPUT == "top4" else probs
    conf = torch.sigmoid(confidence(torch.cat([x, cin], 1)))[:, 0]
    observed = (labels != UNKNOWN)
    probs = torch.where(observed[:, None], x[:, :NUM_CHANNELS], probs)
    conf = torch.where(observed, torch.ones_like(conf), conf)
    return probs, conf


def quantise(p):
    return torch.round(p * 255).to(torch.uint8)


def compact_state(probs, conf):
    """Top-4 channels (u8), their probabilities and the confidence quantised to u8 (B, ...)."""
    vals, idx = probs.topk(TOP_K, dim=1)
    return idx.to(torch.uint8), quantise(vals), quantise(conf)


def expand_state(top_labels, top_probs, conf, goal, geometry):
    """Compact states (B, 4, H, W) u8, (B, 4, H, W) u8, (B, H, W) u8 and goal channels (B,)
    -> the 87-channel Q input (B, 87, H, W)."""
    b, _, h, w = top_labels.shape
    x = torch.zeros(b, 2 * NUM_CHANNELS + 5, h, w)
    x[:, :NUM_CHANNELS].scatter_add_(1, top_labels.long(), top_probs.float() / 255)
    x[:, NUM_CHANNELS] = conf.float() / 255
    rows = torch.arange(b)
    x[rows, NUM_CHANNELS + 1 + goal] = 1.0
    x[:, 2 * NUM_CHANNELS + 1 : 2 * NUM_CHANNELS + 4] = geometry
    x[:, 2 * NUM_CHANNELS + 4] = x[rows, goal]
    return x


def pipeline_nets(preset, seed):
    widths = WIDTHS[preset]
    torch.manual_seed(seed)
    completion = ResUNet(IN_CHANNELS["completion"], NUM_CHANNELS, widths)
    confidence = ResUNet(IN_CHANNELS["completion"] + NUM_CHANNELS, 1, widths)
    q = ResUNet(IN_CHANNELS["q"], 1, widths, norm=per_sample_norm)
    for m in (completion, confidence):
        # Non-trivial running statistics, so eval-mode batch norm does real work.
        for bn in m.modules():
            if isinstance(bn, nn.BatchNorm2d):
                bn.running_mean.uniform_(-0.1, 0.1)
                bn.running_var.uniform_(0.5, 2.0)
    return completion, confidence, q


# The clock of every timing (--clock): elapsed time, or this thread's CPU time (with 1 intra-op
# thread PyTorch runs its kernels on the calling thread; other processes on the cores do not
# inflate it). Rebound by main().
now = time.perf_counter


def timed(fn, warmup, iters):
    samples = []
    for it in range(warmup + iters):
        t = now()
        fn()
        if it >= warmup:
            samples.append((now() - t) * 1e3)
    return samples


def pipeline_setup(preset):
    """Map size, the three networks in eval mode (seed 0) and the geometry planes."""
    cells = PIPELINE_CELLS[preset]
    completion, confidence, qnet = pipeline_nets(preset, 0)
    for m in (completion, confidence, qnet):
        m.eval()
    return cells, completion, confidence, qnet, geometry_planes(cells)


def pipeline_rows(preset, threads, batch, warmup, iters):
    torch.set_num_threads(threads)
    cells, completion, confidence, qnet, geometry = pipeline_setup(preset)
    gen = torch.Generator().manual_seed(1)
    maps = [observed_map(cells, gen)[None] for _ in range(warmup + iters)]
    goal = torch.tensor([GOAL])

    # 1. Actor step, batch 1: the two parts timed inside each step, the step end to end.
    parts = {"cc": [], "sq": [], "full": []}
    actions = []
    with torch.no_grad():
        for it, labels in enumerate(maps):
            t0 = now()
            probs, conf = complete(completion, confidence, labels)
            t1 = now()
            state = compact_state(probs, conf)
            x = expand_state(*state, goal, geometry)
            action = qnet(x).flatten(1).argmax(1).item()
            t2 = now()
            actions.append(action)
            if it >= warmup:
                parts["cc"].append((t1 - t0) * 1e3)
                parts["sq"].append((t2 - t1) * 1e3)
                parts["full"].append((t2 - t0) * 1e3)
    assert all(0 <= a < cells * cells for a in actions)

    # 2. Double-DQN update, batch B, from a replay pool of random compact top-4 states.
    online = qnet.train()
    target = copy.deepcopy(online).eval()
    for p in target.parameters():
        p.requires_grad_(False)
    opt = torch.optim.Adam(online.parameters(), lr=1e-4, betas=(0.9, 0.999), eps=1e-8)
    pool_size = 2 * batch + 1
    with torch.no_grad():
        p = F.softmax(torch.randn(pool_size, NUM_CHANNELS, cells, cells, generator=gen) * 3, 1)
        c = torch.rand(pool_size, cells, cells, generator=gen)
        pool = compact_state(p, c)
    del p, c
    gamma = 0.99

    def update():
        i = torch.randint(0, pool_size - 1, (batch,), generator=gen)
        a = torch.randint(0, cells * cells, (batch,), generator=gen)
        r = torch.full((batch,), -0.01)
        goals = torch.full((batch,), GOAL, dtype=torch.long)
        s = expand_state(*(t[i] for t in pool), goals, geometry)
        s2 = expand_state(*(t[i + 1] for t in pool), goals, geometry)
        with torch.no_grad():
            a_star = online(s2).flatten(1).argmax(1, keepdim=True)
            y = r + gamma * target(s2).flatten(1).gather(1, a_star).squeeze(1)
        q_sa = online(s).flatten(1).gather(1, a[:, None]).squeeze(1)
        loss = F.smooth_l1_loss(q_sa, y, beta=1.0)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return loss.item()

    upd = timed(update, warmup, iters)
    out = []
    for name, b, samples in [
        ("completion + confidence (batch 1)", 1, parts["cc"]),
        ("state + Q forward (batch 1)", 1, parts["sq"]),
        ("full step (networks only)", 1, parts["full"]),
        (f"double-DQN update, batch {batch}", batch, upd),
    ]:
        out.append(
            {
                "row": name,
                "preset": preset,
                "cells": cells,
                "threads": threads,
                "batch": b,
                "backend": "pytorch-dense",
                "median_ms": statistics.median(samples),
                "samples_ms": samples,
            }
        )
    return out


def expand_state_loop(top_labels, top_probs, conf, goal, cells):
    """The Q input of one compact state, per cell as `common::dqn::state::write_q_input`."""
    n = cells * cells
    lab, pr, cf = top_labels.reshape(TOP_K, n).tolist(), top_probs.reshape(TOP_K, n).tolist(), conf.reshape(n).tolist()
    out = [[0.0] * n for _ in range(2 * NUM_CHANNELS + 5)]
    for j in range(TOP_K):
        for i in range(n):
            out[min(lab[j][i], UNKNOWN)][i] += pr[j][i] / 255.0
    for i in range(n):
        out[NUM_CHANNELS][i] = cf[i] / 255.0
        out[NUM_CHANNELS + 1 + goal][i] = 1.0
    step = 2.0 / cells
    for row in range(cells):
        f = 1.0 - (row + 0.5) * step
        for col in range(cells):
            r = -1.0 + (col + 0.5) * step
            i = row * cells + col
            out[2 * NUM_CHANNELS + 1][i], out[2 * NUM_CHANNELS + 2][i] = r, f
            out[2 * NUM_CHANNELS + 3][i] = math.sqrt(r * r + f * f)
    out[2 * NUM_CHANNELS + 4] = list(out[goal])
    return torch.tensor(out).reshape(2 * NUM_CHANNELS + 5, cells, cells)


def pipeline_self_test(preset):
    torch.set_num_threads(1)
    cells, completion, confidence, qnet, geometry = pipeline_setup(preset)
    gen = torch.Generator().manual_seed(7)
    labels = torch.cat([observed_map(cells, gen)[None] for _ in range(3)])
    frac = (labels != UNKNOWN).float().mean().item()
    assert 0.18 < frac < 0.32, f"observed fraction {frac:.3f}"
    with torch.no_grad():
        probs, conf = complete(completion, confidence, labels)
        obs = labels != UNKNOWN
        assert torch.allclose(probs.sum(1), torch.ones(()), atol=1e-5)
        assert bool((conf[obs] == 1).all())
        assert bool((probs.argmax(1)[obs] == labels.long()[obs]).all())
        assert bool((probs.amax(1)[obs] == 1).all())
        state = compact_state(probs, conf)
        goals = torch.tensor([GOAL, 0, 39])
        x = expand_state(*state, goals, geometry)
        assert x.shape == (3, 87, cells, cells)
        for k in range(3):
            ref = expand_state_loop(state[0][k], state[1][k], state[2][k], int(goals[k]), cells)
            err = (x[k] - ref).abs().max().item()
            assert err < 1e-6, f"expansion of state {k} differs by {err}"
        # Per-sample norm: a sample's Q map alone equals its row in a batch, in eval and train
        # mode (no running statistics), where batch norm would not.
        for mode in ("eval", "train"):
            qnet.train(mode == "train")
            full = qnet(x)
            for k in range(3):
                alone = qnet(x[k : k + 1])
                err = (alone - full[k : k + 1]).abs().max().item()
                assert err < 1e-5, f"Q per-sample norm ({mode}): sample {k} alone differs by {err}"
        bn_q = ResUNet(IN_CHANNELS["q"], 1, WIDTHS[preset]).train()
        err = (bn_q(x[:1]) - bn_q(x)[:1]).abs().max().item()
        assert err > 1e-3, "control: train-mode batch norm should mix samples"
        assert not any(isinstance(m, nn.BatchNorm2d) for m in qnet.modules())
    print(
        f"self-test ok ({preset}, {cells}²): observed fraction {frac:.2f}, expansion matches the "
        f"per-cell loop, keep-observed holds, per-sample norm Q(alone) == Q(in batch) to 1e-5 "
        f"(train-mode batch norm differs by {err:.2g})"
    )


def pipeline_main(a):
    if a.self_test:
        for preset in ("default", "paper") if a.preset_given is None else (a.preset,):
            pipeline_self_test(preset)
        return
    threads = a.thread_counts or [1]
    rows = []
    for t in threads:
        rows += pipeline_rows(a.preset, t, a.batch, a.warmup, a.iters)
    if a.json:
        with open(a.json, "w") as f:
            for r in rows:
                f.write(json.dumps(r) + "\n")
    cells = PIPELINE_CELLS[a.preset]
    print(
        f"torch {torch.__version__}, pytorch-dense, preset {a.preset} ({cells}²), warm-up {a.warmup}, "
        f"median of {a.iters} iterations, {'thread CPU' if a.clock == 'cpu' else 'wall'} time"
    )
    for t in threads:
        print(f"\n{t} thread(s)\n\n| stage | pytorch ms |\n|---|---:|")
        for r in rows:
            if r["threads"] == t:
                print(f"| {r['row']} | {r['median_ms']:.1f} |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    csv = lambda f: (lambda s: [f(v) for v in s.split(",")])
    ap.add_argument("--nets", type=csv(str), default=["completion", "q"])
    ap.add_argument("--sizes", type=csv(int), default=[64, 128])
    ap.add_argument("--batches", type=csv(int), default=[1, 8, 32])
    ap.add_argument("--thread-counts", type=csv(int), help="default 1,2 (--pipeline: 1)")
    ap.add_argument("--preset", choices=sorted(WIDTHS), help="default: default")
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--iters", type=int, default=5)
    ap.add_argument("--json", help="write JSON lines here")
    ap.add_argument("--pipeline", action="store_true", help="time the actor step and the DQN update")
    ap.add_argument("--batch", type=int, default=32, help="--pipeline: update batch")
    ap.add_argument("--self-test", action="store_true", help="--pipeline: check, do not time")
    ap.add_argument("--confidence-input", choices=["top4", "softmax"], default="top4",
                    help="--pipeline: what the confidence net reads beside the 42 input channels")
    ap.add_argument("--clock", choices=["wall", "cpu"], default="wall",
                    help="elapsed time, or this thread's CPU time (1 thread; for a shared machine)")
    a = ap.parse_args()
    global CONFIDENCE_INPUT, now
    if a.clock == "cpu":
        a.thread_counts = a.thread_counts or [1]
        if any(t != 1 for t in a.thread_counts):
            ap.error("--clock cpu times one thread: use --thread-counts 1")
        now = time.thread_time
    CONFIDENCE_INPUT = a.confidence_input
    a.preset_given = a.preset
    a.preset = a.preset or "default"
    torch.set_num_interop_threads(1)
    if a.pipeline or a.self_test:
        pipeline_main(a)
        return
    a.thread_counts = a.thread_counts or [1, 2]
    rows = []
    for threads in a.thread_counts:
        for net in a.nets:
            for size in a.sizes:
                for batch in a.batches:
                    rows.append(time_row(net, a.preset, size, batch, threads, a.warmup, a.iters))
    rows.sort(key=lambda r: (r["net"] != "completion", r["size"], r["batch"], r["threads"]))
    if a.json:
        with open(a.json, "w") as f:
            for r in rows:
                f.write(json.dumps(r) + "\n")
    print(f"torch {torch.__version__}, preset {a.preset}, warm-up {a.warmup}, median of {a.iters} iterations, "
          f"{'thread CPU' if a.clock == 'cpu' else 'wall'} time\n")
    print("| net | size | batch | step | threads | pytorch ms |\n|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['net']} | {r['size']}² | {r['batch']} | {r['step']} | {r['threads']} | {r['median_ms']:.1f} |")


if __name__ == "__main__":
    main()
