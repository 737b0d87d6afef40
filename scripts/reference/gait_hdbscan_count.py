#!/usr/bin/env python3
"""Fixture for dyad-gait's `count:N` cluster selection, from the Python `hdbscan` package.

For the nested-blobs points of tests/fixtures/hdbscan_nested_eom.json, the package builds the
condensed tree and the clusters' stabilities (hdbscan._hdbscan_tree.compute_stability); this
script then enumerates every cover of that tree by clusters (every leaf under exactly one
chosen cluster, the root excluded, as excess of mass covers it), keeps for each size N the
cover with the largest total stability, and labels the points as the package labels a
selection (a point takes the chosen cluster it fell out of or that is an ancestor of it,
else noise). Exhaustive enumeration, not the Rust code's dynamic programming.

Writes services/gait/tests/fixtures/hdbscan_count.json.

    python3 scripts/reference/gait_hdbscan_count.py
"""
import json
import pathlib

import hdbscan
import numpy as np
from hdbscan._hdbscan_tree import compute_stability

FIX = pathlib.Path(__file__).resolve().parents[2] / "services/gait/tests/fixtures"


def covers(children, c, root):
    out = [] if c == root else [[c]]
    kids = children.get(c, [])
    if kids:
        parts = [[]]
        for k in kids:
            parts = [p + q for p in parts for q in covers(children, k, root)]
        out += parts
    return out


def main():
    src = json.loads((FIX / "hdbscan_nested_eom.json").read_text())
    x = np.array(src["points"])
    d = np.sqrt(((x[:, None, :] - x[None, :, :]) ** 2).sum(-1))
    mcs, ms = src["min_cluster_size"], src["min_samples"]
    cl = hdbscan.HDBSCAN(metric="precomputed", min_cluster_size=mcs, min_samples=ms).fit(d)
    tree = cl.condensed_tree_.to_numpy()
    stability = compute_stability(tree)
    root = int(tree["parent"].min())
    children, parent_of = {}, {}
    for row in tree[tree["child_size"] > 1]:
        children.setdefault(int(row["parent"]), []).append(int(row["child"]))
        parent_of[int(row["child"])] = int(row["parent"])
    # The cluster each point falls out of.
    fell = {int(r["child"]): int(r["parent"]) for r in tree[tree["child_size"] == 1]}
    all_covers = covers(children, root, root)
    out = {}
    for k in range(1, max(len(c) for c in all_covers) + 1):
        sized = [c for c in all_covers if len(c) == k]
        if not sized:
            continue
        best = max(sized, key=lambda c: sum(stability[i] for i in c))
        chosen = set(best)
        labels = []
        for p in range(len(x)):
            c, lab = fell[p], -1
            while c is not None:
                if c in chosen:
                    lab = sorted(chosen).index(c)
                    break
                c = parent_of.get(c)
            labels.append(lab)
        out[str(k)] = labels
        print(k, "clusters", sorted(chosen), "stability",
              round(sum(stability[i] for i in best), 3))
    eom = cl.labels_
    print("excess of mass:", len(set(eom) - {-1}), "clusters")
    doc = {
        "generator": "scripts/reference/gait_hdbscan_count.py",
        "points_from": "hdbscan_nested_eom.json",
        "min_cluster_size": mcs,
        "min_samples": ms,
        "labels_by_count": out,
    }
    (FIX / "hdbscan_count.json").write_text(json.dumps(doc))


if __name__ == "__main__":
    main()
