#!/usr/bin/env python3
"""PyTorch CPU reference of printmesh's U-Net (optional; not part of CI), for stating speed as a
ratio on the same machine: `printmesh bench` times the same architecture in burn.

Architecture (src/model/unet.rs): per level two (conv 3^3 pad 1 -> GroupNorm -> LeakyReLU 0.01),
channels base * 2^l; down = conv 2^3 stride 2; up = transposed conv 2^3 stride 2, concatenated
with the skip; head = conv 1^3 to the classes. GroupNorm groups: the largest of 8, 4, 2, 1
dividing the channels.

Usage: python3 tests/reference/unet_torch.py [--threads N] [--sides 32,64,128] [--reps 3]
(`printmesh bench --torch PYTHON` runs this script itself, from a copy built into the binary).
Prints JSON: median seconds of the forward pass (`forward_<side>`) and of one U-Net training
step (`train_step_<side>`: forward + mean-square loss of the logits + backward + Adam) per side,
shipped heart configuration (1 input channel, 5 classes, 4 levels, 8 base channels), one
warm-up then `reps` timed runs each.
"""

import argparse
import json
import time

import torch
from torch import nn


def groups(c):
    return next(g for g in (8, 4, 2, 1) if c % g == 0)


class Block(nn.Module):
    def __init__(self, i, o):
        super().__init__()
        self.c1, self.n1 = nn.Conv3d(i, o, 3, padding=1), nn.GroupNorm(groups(o), o)
        self.c2, self.n2 = nn.Conv3d(o, o, 3, padding=1), nn.GroupNorm(groups(o), o)

    def forward(self, x):
        x = nn.functional.leaky_relu(self.n1(self.c1(x)), 0.01)
        return nn.functional.leaky_relu(self.n2(self.c2(x)), 0.01)


class UNet(nn.Module):
    def __init__(self, inp=1, classes=5, levels=4, base=8):
        super().__init__()
        ch = [base << l for l in range(levels)]
        self.enc = nn.ModuleList(Block(inp if l == 0 else ch[l], ch[l]) for l in range(levels))
        self.down = nn.ModuleList(nn.Conv3d(ch[l], ch[l + 1], 2, stride=2) for l in range(levels - 1))
        self.up = nn.ModuleList(
            nn.ConvTranspose3d(ch[l + 1], ch[l], 2, stride=2) for l in reversed(range(levels - 1))
        )
        self.dec = nn.ModuleList(Block(2 * ch[l], ch[l]) for l in reversed(range(levels - 1)))
        self.head = nn.Conv3d(ch[0], classes, 1)

    def forward(self, x):
        skips = []
        for l, block in enumerate(self.enc):
            x = block(x)
            if l < len(self.down):
                skips.append(x)
                x = self.down[l](x)
        for up, block in zip(self.up, self.dec):
            x = block(torch.cat([up(x), skips.pop()], 1))
        return self.head(x)


def median_time(f, reps=3):
    f()
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return sorted(times)[len(times) // 2]


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--sides", default="32,64,128")
    p.add_argument("--reps", type=int, default=3)
    a = p.parse_args()
    sides = [int(s) for s in a.sides.split(",")]
    if a.threads:
        torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    net = UNet()
    out = {"torch": torch.__version__, "threads": torch.get_num_threads()}
    with torch.no_grad():
        for n in sides:
            x = torch.randn(1, 1, n, n, n)
            out[f"forward_{n}"] = median_time(lambda: net(x), a.reps)
    opt = torch.optim.Adam(net.parameters(), lr=1e-4)
    for n in sides:
        x = torch.randn(1, 1, n, n, n)

        def step():
            opt.zero_grad()
            loss = net(x).pow(2).mean()
            loss.backward()
            opt.step()

        out[f"train_step_{n}"] = median_time(step, a.reps)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
