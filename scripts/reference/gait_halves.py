#!/usr/bin/env python3
"""Where the clusters of the condensed tree lie in the gait cycle (issue 11, the 6-phase fits
whose clusters split 4/2 across the two halves of the cycle).

Reads what `cargo run --release -p dyad-gait --example feature_dump -- DIR seeds=A-B SETTING`
wrote (the standardized window-operator features NCD clusters), runs the Python `hdbscan`
package on their Euclidean distances (precomputed, the same settings as the fit), and prints
for every cluster of the condensed tree its size, stability and where its windows fall in the
right leg's cycle (0 = right heel strike; the left heel strike near 0.5), then the covers by
N clusters with the largest total stability (exhaustive enumeration) and how many of their
clusters lie in each half of the cycle. The cycle positions are ground truth, for reading
the tree only.

    python3 scripts/reference/gait_halves.py DIR SEED MIN_CLUSTER_SIZE MIN_SAMPLES N [TOP]
"""
import json
import pathlib
import sys

import hdbscan
import numpy as np
from hdbscan._hdbscan_tree import compute_stability


def covers(children, c, root, limit):
    """Every cover of c's leaves by at most `limit` clusters (the root is never one)."""
    out = [] if c == root else [[c]]
    kids = children.get(c, [])
    if kids:
        parts = [[]]
        for k in kids:
            parts = [p + q for p in parts for q in covers(children, k, root, limit)
                     if len(p) + len(q) <= limit]
        out += parts
    return out


def main():
    d_in = pathlib.Path(sys.argv[1])
    seed = int(sys.argv[2])
    mcs, ms, n_clusters = int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
    top = int(sys.argv[6]) if len(sys.argv) > 6 else 5
    meta = json.loads((d_in / f"features-{seed}.json").read_text())
    f = np.fromfile(d_in / f"features-{seed}.f64", dtype="<f8").reshape(meta["rows"], meta["cols"])
    pos = np.array([np.nan if p is None else p for p in meta["right_cycle"]])
    sq = (f * f).sum(1)
    d = np.sqrt(np.maximum(sq[:, None] + sq[None, :] - 2 * f @ f.T, 0.0))
    np.fill_diagonal(d, 0.0)
    cl = hdbscan.HDBSCAN(metric="precomputed", min_cluster_size=mcs, min_samples=ms).fit(d)
    tree = cl.condensed_tree_.to_numpy()
    n = f.shape[0]
    stab = compute_stability(tree)
    root = int(tree["parent"].min())
    children = {}
    parent_of = {}
    for r in tree[tree["child_size"] > 1]:
        children.setdefault(int(r["parent"]), []).append(int(r["child"]))
        parent_of[int(r["child"])] = int(r["parent"])
    # The windows under each cluster: those that fall out of it or of a descendant.
    members = {c: [] for c in stab}
    for r in tree[tree["child_size"] == 1]:
        c = int(r["parent"])
        while True:
            members[c].append(int(r["child"]))
            if c == root:
                break
            c = parent_of[c]

    def where(c):
        p = pos[members[c]]
        p = p[~np.isnan(p)]
        if len(p) == 0:
            return "", 0.0
        # Circular mean of the position in the cycle.
        ang = np.angle(np.exp(2j * np.pi * p).mean()) / (2 * np.pi) % 1.0
        first = np.mean(p < 0.5)
        return f"centre {100 * ang:5.1f} %, {100 * first:5.1f} % in the first half", ang

    print(f"seed {seed}: {n} windows, {len(stab)} clusters in the condensed tree")
    print("| cluster | parent | windows | stability | where |")
    print("|---|---|---|---|---|")
    for c in sorted(stab):
        w, _ = where(c)
        print(f"| {c} | {parent_of.get(c, '')} | {len(members[c])} | {stab[c]:.1f} | {w} |")
    all_covers = [cv for cv in covers(children, root, root, n_clusters) if len(cv) == n_clusters]
    all_covers.sort(key=lambda cv: -sum(stab[c] for c in cv))
    print(f"\n{len(all_covers)} covers by {n_clusters} clusters; the {top} most stable:")
    for cv in all_covers[:top]:
        halves = [0, 0]
        spots = []
        for c in cv:
            _, ang = where(c)
            halves[int(ang >= 0.5)] += 1
            spots.append(f"{c}@{100 * ang:.0f}%")
        total = sum(stab[c] for c in cv)
        print(f"- stability {total:.1f}: {' '.join(spots)}; {halves[0]}/{halves[1]} in the halves")


if __name__ == "__main__":
    main()
