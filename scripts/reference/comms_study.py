#!/usr/bin/env python3
"""The issue-9 studies: conditions x seeds of `dyad comms train`, run a few at a time, then
learning curves (mean and standard error over seeds) as SVG and a table of final metrics.

Standard library only (no matplotlib on this machine).

    python3 scripts/reference/comms_study.py run    --bin target/release/examples/comms \
        --out runs/tmaze-partial --seeds 10 --jobs 2 [--condition situated ...] [-- extra train flags]
    python3 scripts/reference/comms_study.py report --out runs/tmaze-partial

`run` skips runs that finished (metrics.json present) and resumes runs that have a
checkpoint but no metrics, so an interrupted study continues where it stopped. `--bin` is
the example binary (`cargo build --release -p dyad-comms-trainer --example comms`) or any
program that takes `train ...` / `resume ...` as `dyad comms` does (e.g. `dyad comms`).
"""

import argparse
import csv
import json
import math
import os
import shlex
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

# Conditions of thesis fig. 4.3 (T-maze) and 4.6; the env and visibility come from the flags.
CONDITIONS = {
    "cheap-talk": ["--regime", "cheap-talk"],
    "fixed-penalty-0.05": ["--regime", "fixed-penalty", "--penalty", "0.05"],
    "curriculum": ["--regime", "curriculum"],
    "situated": ["--regime", "situated"],
}
METRICS = ["mean_return", "reward_per_step", "sparsity", "messages_per_episode"]


def run_one(binary, out, cond, seed, env, visibility, extra):
    d = os.path.join(out, cond, f"seed{seed}")
    if os.path.exists(os.path.join(d, "metrics.json")):
        return d, "done before"
    if os.path.exists(os.path.join(d, "checkpoint.json")):
        cmd = binary + ["resume", "--output", d]
    else:
        cmd = binary + ["train", "--env", env, "--visibility", visibility, "--seed", str(seed),
                        "--output", d] + CONDITIONS[cond] + extra
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, "command.txt"), "a") as f:
        f.write(shlex.join(cmd) + "\n")
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        return d, "failed: " + r.stderr.strip()[-300:]
    return d, r.stdout.strip()


def cmd_run(a, extra):
    binary = shlex.split(a.bin)
    conds = a.condition or list(CONDITIONS)
    jobs = [(c, s) for c in conds for s in range(1, a.seeds + 1)]
    with ThreadPoolExecutor(max_workers=a.jobs) as pool:
        futs = [pool.submit(run_one, binary, a.out, c, s, a.env, a.visibility, extra) for c, s in jobs]
        for f in futs:
            d, msg = f.result()
            print(d, msg, flush=True)


def read_curve(path):
    with open(path) as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def mean_se(xs):
    n = len(xs)
    m = sum(xs) / n
    if n < 2:
        return m, 0.0
    var = sum((x - m) ** 2 for x in xs) / (n - 1)
    return m, math.sqrt(var / n)


def svg_panels(curves_by_cond, path):
    """Three panels (mean return, reward per step, sparsity): mean line, +-SE band."""
    colours = ["#777777", "#1f77b4", "#2ca02c", "#ff7f0e", "#9467bd"]
    W, H, pad = 320, 220, 40
    keys = ["mean_return", "reward_per_step", "sparsity"]
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{3 * W}" height="{H + 40}" '
             'font-family="sans-serif" font-size="11">']
    for p, key in enumerate(keys):
        x0 = p * W
        series = {}
        for cond, runs in curves_by_cond.items():
            steps = sorted({r["steps"] for run in runs for r in run})
            pts = []
            for s in steps:
                vals = [r[key] for run in runs for r in run if r["steps"] == s]
                if len(vals) == len(runs):
                    pts.append((s, *mean_se(vals)))
            series[cond] = pts
        allx = [s for pts in series.values() for s, _, _ in pts] or [0, 1]
        ally = [m + d * e for pts in series.values() for _, m, e in pts for d in (-1, 1)] or [0, 1]
        lo, hi = (min(ally), max(ally)) if key == "sparsity" else (0.0, max(1.0, max(ally)))
        if hi - lo < 1e-9:
            hi = lo + 1
        sx = lambda s: x0 + pad + (s - min(allx)) / max(1, max(allx) - min(allx)) * (W - 1.5 * pad)
        sy = lambda v: H - pad + 10 - (v - lo) / (hi - lo) * (H - 1.5 * pad)
        parts.append(f'<rect x="{x0 + pad}" y="{sy(hi)}" width="{W - 1.5 * pad}" '
                     f'height="{sy(lo) - sy(hi)}" fill="none" stroke="#000"/>')
        parts.append(f'<text x="{x0 + W / 2}" y="14" text-anchor="middle">{key}</text>')
        parts.append(f'<text x="{x0 + pad - 4}" y="{sy(hi) + 4}" text-anchor="end">{hi:.2f}</text>')
        parts.append(f'<text x="{x0 + pad - 4}" y="{sy(lo)}" text-anchor="end">{lo:.2f}</text>')
        parts.append(f'<text x="{x0 + W / 2}" y="{H + 5}" text-anchor="middle">steps (max {max(allx):.0f})</text>')
        for i, (cond, pts) in enumerate(series.items()):
            c = colours[i % len(colours)]
            if not pts:
                continue
            band = [(sx(s), sy(m + e)) for s, m, e in pts] + [(sx(s), sy(m - e)) for s, m, e in reversed(pts)]
            parts.append('<polygon fill="%s" fill-opacity="0.2" points="%s"/>'
                         % (c, " ".join(f"{x:.1f},{y:.1f}" for x, y in band)))
            parts.append('<polyline fill="none" stroke="%s" stroke-width="1.5" points="%s"/>'
                         % (c, " ".join(f"{sx(s):.1f},{sy(m):.1f}" for s, m, _ in pts)))
            if p == 0:
                parts.append(f'<text x="{x0 + pad + 5}" y="{H + 22 + 0 * i}" dx="{i * 75}" fill="{c}">{cond}</text>')
    parts.append("</svg>")
    with open(path, "w") as f:
        f.write("\n".join(parts))


def cmd_report(a):
    curves, finals = {}, {}
    for cond in sorted(os.listdir(a.out)):
        cdir = os.path.join(a.out, cond)
        if not os.path.isdir(cdir):
            continue
        for seed in sorted(os.listdir(cdir)):
            d = os.path.join(cdir, seed)
            mpath = os.path.join(d, "metrics.json")
            if not os.path.exists(mpath):
                continue
            with open(mpath) as f:
                finals.setdefault(cond, []).append(json.load(f)["metrics"])
            curves.setdefault(cond, []).append(read_curve(os.path.join(d, "curve.csv")))
    print("| condition | runs | " + " | ".join(METRICS) + " | runs with mean_return >= 0.95 |")
    print("|---|---|" + "---|" * len(METRICS) + "---|")
    for cond, ms in finals.items():
        cells = []
        for k in METRICS:
            m, e = mean_se([x[k] for x in ms])
            cells.append(f"{m:.3f} +- {e:.3f}")
        conv = sum(1 for x in ms if x["mean_return"] >= 0.95)
        print(f"| {cond} | {len(ms)} | " + " | ".join(cells) + f" | {conv} |")
    if curves:
        path = os.path.join(a.out, "curves.svg")
        svg_panels(curves, path)
        print(f"\nlearning curves: {path}")


def main():
    argv = sys.argv[1:]
    extra = []
    if "--" in argv:
        i = argv.index("--")
        argv, extra = argv[:i], argv[i + 1:]
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--bin", required=True)
    r.add_argument("--out", required=True)
    r.add_argument("--seeds", type=int, default=10)
    r.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    r.add_argument("--env", default="tmaze")
    r.add_argument("--visibility", default="partial")
    r.add_argument("--condition", action="append", choices=list(CONDITIONS))
    rep = sub.add_parser("report")
    rep.add_argument("--out", required=True)
    a = p.parse_args(argv)
    if a.cmd == "run":
        cmd_run(a, extra)
    else:
        cmd_report(a)


if __name__ == "__main__":
    main()
