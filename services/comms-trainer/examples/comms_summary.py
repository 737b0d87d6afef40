#!/usr/bin/env python3
"""Tables of a study written by examples/comms_study.sh (docs/comms-results.md).

    python3 services/comms-trainer/examples/comms_summary.py OUT [CONDITION ...]

For each condition (default: every CONDITION-SEED.json in OUT), one row per seed (final
metrics over the last 1000 episodes, the greedy evaluation, the first learning-curve point
with mean_return >= 0.95, wall and CPU seconds from CONDITION-SEED.time), then one summary
row: seeds, how many reached mean_return >= 0.95, mean +- standard deviation over the seeds
(the standard error of the mean in brackets) of the metrics.

For situated conditions the "asks / episode" column counts every delivered answer, the null
symbol included, over the last 1000 episodes (the run's protocol.csv summed over the board,
divided by the episodes of the metric window): a listener's solicitations, where
"messages / episode" counts only the non-null answers (m_i of the thesis).
"""
import csv
import glob
import json
import math
import os
import re
import sys


def mean_se(xs):
    n = len(xs)
    if n == 0:
        return "-"
    m = sum(xs) / n
    if n == 1:
        return f"{m:.3f}"
    sd = math.sqrt(sum((x - m) ** 2 for x in xs) / (n - 1))
    return f"{m:.3f} +- {sd:.3f} ({sd / math.sqrt(n):.3f})"


def asks(d, metrics):
    """Delivered answers per episode (null included) over the metric window, or None."""
    try:
        with open(f"{d}/protocol.csv") as f:
            total = sum(sum(int(r[k]) for k in ("null", "m1", "m2", "m3", "m4"))
                        for r in csv.DictReader(f))
    except (OSError, KeyError, ValueError):
        return None
    episodes = metrics.get("episodes") or 1000
    return total / episodes


def first_converged(d):
    try:
        with open(f"{d}/curve.csv") as f:
            for r in csv.DictReader(f):
                if float(r["mean_return"]) >= 0.95:
                    return f"{int(r['steps']) // 1000}k"
    except OSError:
        pass
    return "never"


def episodes_of(d):
    """The run's metrics.json "metrics" (for the window's episode count), or {}."""
    try:
        with open(f"{d}/metrics.json") as f:
            return json.load(f).get("metrics", {})
    except (OSError, ValueError):
        return {}


def main():
    out = sys.argv[1]
    runs = {}
    for p in sorted(glob.glob(f"{out}/*.json")):
        m = re.match(r"(.+)-(\d+)\.json$", os.path.basename(p))
        if m:
            runs.setdefault(m.group(1), []).append((int(m.group(2)), p))
    conds = sys.argv[2:] or sorted(runs)
    summary = []
    print("| condition | seed | mean_return | reward_per_step | messages / episode "
          "| asks / episode | sparsity "
          "| greedy success (mean steps) | first curve point >= 0.95 | wall s | CPU s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for c in conds:
        rows = []
        for seed, p in sorted(runs.get(c, [])):
            with open(p) as f:
                d = json.load(f)
            wall, cpu = "-", "-"
            try:
                with open(p[: -len(".json")] + ".time") as f:
                    wall, cpu = f.read().split()[-2:]
            except (OSError, ValueError):
                pass
            g = d.get("greedy", {})
            a = None
            if c.startswith("situated"):
                a = asks(p[: -len(".json")], episodes_of(p[: -len(".json")]))
            d["asks"] = a
            print(f"| {c} | {seed} | {d['mean_return']:.3f} | {d['reward_per_step']:.3f} "
                  f"| {d['messages_per_episode']:.2f} "
                  f"| {'-' if a is None else f'{a:.2f}'} | {d['sparsity']:.2f} "
                  f"| {g.get('success', 0):.2f} ({g.get('mean_steps', 0):.1f}) "
                  f"| {first_converged(p[: -len('.json')])} | {wall} | {cpu} |")
            rows.append(d)
        conv = [d for d in rows if d["mean_return"] >= 0.95]
        summary.append(
            f"| {c} | {len(rows)} | {len(conv)} "
            f"| {mean_se([d['mean_return'] for d in rows])} "
            f"| {mean_se([d['reward_per_step'] for d in rows])} "
            f"| {mean_se([d['messages_per_episode'] for d in rows])} "
            f"({mean_se([d['messages_per_episode'] for d in conv])} over the converged) "
            f"| {mean_se([d['asks'] for d in rows if d['asks'] is not None])} "
            f"| {mean_se([d['sparsity'] for d in rows])} |")
    print()
    print("| condition | seeds | mean_return >= 0.95 | mean_return | reward_per_step "
          "| messages / episode | asks / episode | sparsity |")
    print("|---|---|---|---|---|---|---|---|")
    for s in summary:
        print(s)


if __name__ == "__main__":
    main()
