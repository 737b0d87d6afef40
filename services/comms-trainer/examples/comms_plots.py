#!/usr/bin/env python3
"""Plots of communication-trainer runs (docs/comms-results.md; thesis figs. 4.3 and 4.4).

    python3 services/comms-trainer/examples/comms_plots.py PREFIX NAME=GLOB [NAME=GLOB ...]

Each NAME=GLOB is one condition: GLOB matches the --output directories of its runs (one per
seed), each with curve.csv and protocol.csv as `dyad comms train --output DIR` writes them.
Writes PREFIX-curves.svg (mean_return, reward_per_step and sparsity against steps, the mean
over the condition's seeds with a band of one standard error) and PREFIX-protocol.svg (per
condition, the share of each symbol among the messages received in each board cell, summed
over seeds, on the 9 x 9 board).
"""
import csv
import glob
import math
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

METRICS = ["mean_return", "reward_per_step", "sparsity"]
SIZE = 9
SYMBOLS = ["null", "m1", "m2", "m3", "m4"]


def read_curve(d):
    with open(f"{d}/curve.csv") as f:
        rows = list(csv.DictReader(f))
    return {k: [float(r[k]) for r in rows] for k in ["steps"] + METRICS}


def read_protocol(d):
    grid = [[[0] * 5 for _ in range(SIZE)] for _ in range(SIZE)]
    with open(f"{d}/protocol.csv") as f:
        for r in csv.DictReader(f):
            for k, s in enumerate(SYMBOLS):
                grid[int(r["row"])][int(r["col"])][k] += int(r[s])
    return grid


def mean_se(values):
    n = len(values)
    m = sum(values) / n
    if n < 2:
        return m, 0.0
    var = sum((v - m) ** 2 for v in values) / (n - 1)
    return m, math.sqrt(var / n)


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    prefix = sys.argv[1]
    groups = []
    for arg in sys.argv[2:]:
        name, pattern = arg.split("=", 1)
        dirs = sorted(d for d in glob.glob(pattern) if os.path.isdir(d))
        if not dirs:
            sys.exit(f"{name}: no directory matches {pattern}")
        groups.append((name, dirs))

    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    for name, dirs in groups:
        curves = [read_curve(d) for d in dirs]
        n = min(len(c["steps"]) for c in curves)
        steps = curves[0]["steps"][:n]
        for ax, metric in zip(axes, METRICS):
            ms = [mean_se([c[metric][i] for c in curves]) for i in range(n)]
            m = [x[0] for x in ms]
            se = [x[1] for x in ms]
            ax.plot(steps, m, label=f"{name} (n={len(dirs)})")
            ax.fill_between(steps, [a - b for a, b in zip(m, se)],
                            [a + b for a, b in zip(m, se)], alpha=0.25)
    for ax, metric in zip(axes, METRICS):
        ax.set_xlabel("environment steps")
        ax.set_title(metric)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(f"{prefix}-curves.svg")

    fig, axes = plt.subplots(len(groups), 5, figsize=(12, 2.6 * len(groups)), squeeze=False)
    for gi, (name, dirs) in enumerate(groups):
        total = [[[0] * 5 for _ in range(SIZE)] for _ in range(SIZE)]
        for d in dirs:
            g = read_protocol(d)
            for r in range(SIZE):
                for c in range(SIZE):
                    for k in range(5):
                        total[r][c][k] += g[r][c][k]
        for k in range(5):
            img = [[(total[r][c][k] / sum(total[r][c])) if sum(total[r][c]) else float("nan")
                    for c in range(SIZE)] for r in range(SIZE)]
            ax = axes[gi][k]
            ax.imshow(img, vmin=0, vmax=1, cmap="viridis")
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"{name}: {SYMBOLS[k]}", fontsize=8)
    fig.suptitle("share of each symbol among the messages received per cell (blank: none)")
    fig.tight_layout()
    fig.savefig(f"{prefix}-protocol.svg")
    print(f"wrote {prefix}-curves.svg and {prefix}-protocol.svg")


if __name__ == "__main__":
    main()
