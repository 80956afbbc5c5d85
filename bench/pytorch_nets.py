#!/usr/bin/env python3
"""Time the reference networks of `common::nets::unet` in PyTorch on the CPU.

Same layer structure, widths, sizes, batches, losses and optimizer as
`completion-server bench-nets`: batch 1 is an inference forward (eval, no_grad), larger
batches a training step (forward, loss, backward, AdamW). Prints the same markdown table;
`--json FILE` writes JSON lines that `completion-server bench-nets --pytorch FILE` merges
into its own table. Not run in CI (needs `pip install torch`).
"""
import argparse
import json
import statistics
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

WIDTHS = {"default": [16, 32, 64, 64], "paper": [32, 64, 128, 128]}
IN_CHANNELS = {"completion": 42, "q": 87}
OUT_CHANNELS = {"completion": 41, "q": 1}


class ConvBnRelu(nn.Module):
    def __init__(self, cin, cout, k, stride):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, k, stride, k // 2, bias=False)
        self.bn = nn.BatchNorm2d(cout)

    def forward(self, x):
        return F.relu(self.bn(self.conv(x)))


class ResBlock(nn.Module):
    def __init__(self, cin, cout, stride):
        super().__init__()
        self.conv1 = ConvBnRelu(cin, cout, 3, stride)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.down = None
        if stride != 1 or cin != cout:
            self.down = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, 0, bias=False), nn.BatchNorm2d(cout))

    def forward(self, x):
        y = self.bn2(self.conv2(self.conv1(x)))
        return F.relu(y + (x if self.down is None else self.down(x)))


class UpBlock(nn.Module):
    def __init__(self, cin, cskip, cout):
        super().__init__()
        self.conv = ConvBnRelu(cin + cskip, cout, 3, 1)

    def forward(self, x, skip):
        up = F.interpolate(x, scale_factor=2, mode="nearest")
        return self.conv(torch.cat([up, skip], 1))


class ResUNet(nn.Module):
    def __init__(self, cin, cout, widths):
        super().__init__()
        w0, w1, w2, w3 = widths
        self.stem = ConvBnRelu(cin, w0, 7, 2)
        self.down = nn.ModuleList([ResBlock(w0, w0, 1), ResBlock(w0, w1, 2), ResBlock(w1, w2, 2), ResBlock(w2, w3, 2)])
        self.up = nn.ModuleList(
            [UpBlock(w3, w2, w2), UpBlock(w2, w1, w1), UpBlock(w1, w0, w0), UpBlock(w0, w0, w0), UpBlock(w0, cin, w0)]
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

    samples = []
    for it in range(warmup + iters):
        t = time.perf_counter()
        step()
        if it >= warmup:
            samples.append((time.perf_counter() - t) * 1e3)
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


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    csv = lambda f: (lambda s: [f(v) for v in s.split(",")])
    ap.add_argument("--nets", type=csv(str), default=["completion", "q"])
    ap.add_argument("--sizes", type=csv(int), default=[64, 128])
    ap.add_argument("--batches", type=csv(int), default=[1, 8, 32])
    ap.add_argument("--thread-counts", type=csv(int), default=[1, 2])
    ap.add_argument("--preset", choices=sorted(WIDTHS), default="default")
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--iters", type=int, default=5)
    ap.add_argument("--json", help="write JSON lines here")
    a = ap.parse_args()
    torch.set_num_interop_threads(1)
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
    print(f"torch {torch.__version__}, preset {a.preset}, warm-up {a.warmup}, median of {a.iters} iterations\n")
    print("| net | size | batch | step | threads | pytorch ms |\n|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['net']} | {r['size']}² | {r['batch']} | {r['step']} | {r['threads']} | {r['median_ms']:.1f} |")


if __name__ == "__main__":
    main()
