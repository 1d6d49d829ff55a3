#!/usr/bin/env python3
"""PyTorch reference for `phasebench train-bench`: the same network, the same arithmetic.

The paper's TCN (6 'same'-padded convolutions (32, 32, 64, 64, 128, 128), 10x10 then 3x3
kernels, ReLU, 2x2 max-pool after layers 2-5, spatial softmax, Linear(256, 32), L2
normalization), triplet loss on squared L2 distances with margin 0.2, Adam (lr 1e-3, eps 1e-8),
one step = 16 triplets = 48 images, float32, NCHW, on the CPU with a fixed thread count.

    pip install torch
    python3 lab/pytorch/tcn_train_bench.py --resolution 64 --threads 2 --steps 20

Prints one line: `pytorch <res>x<res> batch 48: <ms> ms/step, <images/s> images/s`.

With `--inference` it measures the forward pass alone under `torch.no_grad()` (what
`phasebench train-bench --inference` measures): images/s at `--batch` (64) and the latency of a
batch of one image, one line:
`pytorch inference <res>x<res>: batch 64 <ms> ms, <images/s> images/s; batch 1 <ms> ms`.
Not part of the test suite.
"""

import argparse
import statistics
import time

import torch
import torch.nn as nn
import torch.nn.functional as F


class SpatialSoftmax(nn.Module):
    def forward(self, x):
        b, c, h, w = x.shape
        p = F.softmax(x.reshape(b, c, h * w), dim=2)
        xs = torch.linspace(-1.0, 1.0, w) if w > 1 else torch.zeros(1)
        ys = torch.linspace(-1.0, 1.0, h) if h > 1 else torch.zeros(1)
        gy, gx = torch.meshgrid(ys, xs, indexing="ij")
        ex = (p * gx.reshape(1, 1, h * w)).sum(2)
        ey = (p * gy.reshape(1, 1, h * w)).sum(2)
        return torch.cat([ex, ey], 1)


class Tcn(nn.Module):
    def __init__(self):
        super().__init__()
        spec = [(32, 10, False), (32, 3, True), (64, 3, True), (64, 3, True), (128, 3, True), (128, 3, False)]
        layers, c_in = [], 3
        for c, k, pool in spec:
            layers += [nn.Conv2d(c_in, c, k, padding="same"), nn.ReLU()]
            if pool:
                layers.append(nn.MaxPool2d(2))
            c_in = c
        self.features = nn.Sequential(*layers)
        self.ssm = SpatialSoftmax()
        self.fc = nn.Linear(2 * c_in, 32)

    def forward(self, x):
        return F.normalize(self.fc(self.ssm(self.features(x))), dim=1)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--resolution", type=int, default=64)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--inference", action="store_true")
    ap.add_argument("--batch", type=int, default=64)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    model = Tcn()
    if args.inference:
        inference(model, args)
        return
    opt = torch.optim.Adam(model.parameters(), lr=1e-3, eps=1e-8)
    x = torch.rand(48, 3, args.resolution, args.resolution)
    times = []
    for step in range(args.warmup + args.steps):
        t = time.perf_counter()
        e = model(x)
        a, p, n = e[:16], e[16:32], e[32:]
        loss = F.relu(((a - p) ** 2).sum(1) - ((a - n) ** 2).sum(1) + 0.2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step >= args.warmup:
            times.append(time.perf_counter() - t)
    ms = statistics.median(times) * 1000
    print(f"pytorch {args.resolution}x{args.resolution} batch 48: {ms:.0f} ms/step, {48 / (ms / 1000):.1f} images/s")


def time_forward(model, x, warmup, reps):
    times = []
    with torch.no_grad():
        for rep in range(warmup + reps):
            t = time.perf_counter()
            e = model(x)
            e.tolist()
            if rep >= warmup:
                times.append(time.perf_counter() - t)
    return statistics.median(times) * 1000


def inference(model, args):
    model.eval()
    r = args.resolution
    ms = time_forward(model, torch.rand(args.batch, 3, r, r), args.warmup, args.steps)
    one = time_forward(model, torch.rand(1, 3, r, r), 10, args.steps * 10)
    print(
        f"pytorch inference {r}x{r}: batch {args.batch} {ms:.1f} ms, "
        f"{args.batch / (ms / 1000):.1f} images/s; batch 1 {one:.2f} ms"
    )


if __name__ == "__main__":
    main()
