#!/usr/bin/env python3
"""Checks the t-tests of the chapter-5 study (docs/tasks-results/results.json, written by
`cargo run --release -p dyad-task-library --example tasks_study -- docs/tasks-results`)
against scipy, recomputed from the per-person and per-start values in the same JSON.

    python3 scripts/reference/tasks_stats.py [docs/tasks-results/results.json]

Paired t-tests over the 24 simulated people (scipy.stats.ttest_rel) for the cart-pole,
Welch's t-tests (scipy.stats.ttest_ind, equal_var=False) over the 10 starts for cleaning,
with the planner's negative-density penalty and without it (and, for the cart-pole, the runs
without it when the JSON has them).
Exits non-zero when a statistic, degrees of freedom or p differs by more than 1e-9 relative.
"""
import json
import sys

import numpy as np
from scipy import stats

path = sys.argv[1] if len(sys.argv) > 1 else "docs/tasks-results/results.json"
r = json.load(open(path))
cp = r["cartpole"]
people = cp["participants"]


def best_demo(p, key):
    up = p["demo_time_inverted_s"]
    i = int(np.argmax(up)) if key == "demo_ergodic_metric_vs_truth" else None
    return max(up) if i is None else p[key][i]


series = {
    "posneg_t": [p["posneg"]["time_inverted_s"] for p in people],
    "posonly_t": [p["posonly"]["time_inverted_s"] for p in people],
    "best_t": [best_demo(p, "demo_time_inverted_s") for p in people],
    "posneg_m": [p["posneg"]["ergodic_metric_vs_truth"] for p in people],
    "posonly_m": [p["posonly"]["ergodic_metric_vs_truth"] for p in people],
    "best_m": [best_demo(p, "demo_ergodic_metric_vs_truth") for p in people],
}
checks = {
    "time_inverted_posneg_vs_posonly": ("posneg_t", "posonly_t"),
    "time_inverted_posneg_vs_best_demo": ("posneg_t", "best_t"),
    "time_inverted_posonly_vs_best_demo": ("posonly_t", "best_t"),
    "ergodic_metric_posneg_vs_posonly": ("posneg_m", "posonly_m"),
    "ergodic_metric_posneg_vs_best_demo": ("posneg_m", "best_m"),
    "ergodic_metric_posonly_vs_best_demo": ("posonly_m", "best_m"),
}
bad = 0


def compare(name, ours, res, df):
    global bad
    for key, ref in (("t", res.statistic), ("df", df), ("p_two_sided", res.pvalue)):
        got = ours[key]
        ok = got is not None and abs(got - ref) <= 1e-9 * max(1.0, abs(ref))
        bad += not ok
        print(f"{'ok ' if ok else 'BAD'} {name:40s} {key:12s} study {got!s:>24} scipy {ref:.15g}")


for name, (a, b) in checks.items():
    x, y = np.array(series[a]), np.array(series[b])
    compare(name, cp["t_tests"][name], stats.ttest_rel(x, y), len(x) - 1)

# The cart-pole runs with the planner's default (the negative-density term off), when the JSON
# has them beside the runs with the scale-free rule.
if "without_negative_density_penalty" in cp:
    off = {w: [p[w + "_without_penalty"]["time_inverted_s"] for p in people] for w in ("posneg", "negonly")}
    on_negonly = [p["negonly"]["time_inverted_s"] for p in people]
    for name, (x, y) in {
        "time_inverted_posneg_vs_posonly": (off["posneg"], series["posonly_t"]),
        "time_inverted_posneg_vs_best_demo": (off["posneg"], series["best_t"]),
        "time_inverted_posneg_with_vs_without_penalty": (series["posneg_t"], off["posneg"]),
        "time_inverted_negonly_with_vs_without_penalty": (on_negonly, off["negonly"]),
    }.items():
        x, y = np.array(x), np.array(y)
        compare("cart-pole (no penalty) " + name, cp["without_negative_density_penalty"]["t_tests"][name],
                stats.ttest_rel(x, y), len(x) - 1)

# The cleaning runs with the planner's negative-density penalty, and (when the JSON has them)
# the same runs with it off.
blocks = [("cleaning ", r["cleaning"])]
if "without_negative_density_penalty" in r["cleaning"]:
    blocks.append(("cleaning (no penalty) ", r["cleaning"]["without_negative_density_penalty"]))
for label, cl in blocks:
    for name, (a, b) in {
        "posneg_vs_negonly": ("posneg", "negonly"),
        "posneg_vs_posonly": ("posneg", "posonly"),
    }.items():
        x, y = np.array(cl[a]["success"]), np.array(cl[b]["success"])
        res = stats.ttest_ind(x, y, equal_var=False)
        va, vb = x.var(ddof=1) / len(x), y.var(ddof=1) / len(y)
        df = (va + vb) ** 2 / (va**2 / (len(x) - 1) + vb**2 / (len(y) - 1))
        compare(label + name, cl["t_tests"][name], res, df)
sys.exit(1 if bad else 0)
