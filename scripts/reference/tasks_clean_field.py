#!/usr/bin/env python3
"""Where the cleaning definitions ask a plan to spend more time, computed with numpy from the
CSV files `tasks_clean_probe` writes with DUMP=DIR (docs/tasks-results.md, "Cleaning"):

    DUMP=/tmp/clean cargo run --release -p dyad-task-library --example tasks_clean_probe -- 10 60 10 d
    python3 scripts/reference/tasks_clean_field.py /tmp/clean OUT.png

The definitions are rebuilt here from the dumped demonstrations (tasks_numpy.py's basis, K = 10
on the table [0, 1]^2, duration weights, phi = (P - 0.5 N) / 0.5; negonly's P is the uniform
density) and checked against the densities the Rust code dumped.

For a trajectory of length T with coefficients c, adding a short stay dT at a point x changes
the ergodic metric eps = sum_k Lambda_k (c_k - phi_k)^2 by

    d eps = (2 dT / T) (g(x) - g_bar),   g(x) = sum_k Lambda_k (c_k - phi_k) F_k(x),
                                        g_bar = sum_k Lambda_k (c_k - phi_k) c_k,

(the stay adds F_k(x) dT to T c_k and dT to T). So time at x lowers the metric where
g(x) < g_bar ("wanted") and raises it where g(x) > g_bar. For each planned path this prints
the metric, and for the eight 5 x 5 cells around the object whether the path entered it and
which share of the cell is wanted at the end of the path; the metric of each demonstration
against each definition; the metric's change when a posneg path's last 2 s are replaced by one
lap around the object; and ring averages of each definition's density and of what the metric
sees of it, S(x) = sum_k Lambda_k phi_k F_k(x) (the definition smoothed by the metric's
weights). The figure: posneg's density with the cells and the first posneg path, S - 1, and
g - g_bar at that path's end (green: g = g_bar), then ring averages of phi, S and the plans'
time for posneg and negonly.
"""

import glob
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from tasks_clean_plots import OBJECT, RADIUS, grid_axes, load  # noqa: E402
from tasks_numpy import coefficients, lam, multi_indices  # noqa: E402

K = 10
LO, HI, WRAPS = [0.0, 0.0], [1.0, 1.0], [False, False]
# The eight cells around the object's cell (row, column), row 0 at y in [0, 0.2).
NEIGHBOURS = [(r, c) for r in (1, 2, 3) for c in (1, 2, 3) if (r, c) != (2, 2)]


def coeffs(traj):
    c, _ = coefficients(traj["t"], np.column_stack([traj["x"], traj["y"]]), LO, HI, WRAPS, K)
    return c


def basis_at(points):
    """F_k at each point, (points, coefficients)."""
    ks = multi_indices(2, K)
    h = np.sqrt(np.prod(np.where(ks == 0, 1.0, 0.5), axis=1))
    return np.prod(np.cos(points[:, None, :] * np.pi * ks[None, :, :]), axis=2) / h


def definition(pos, neg):
    def avg(ds):
        w = np.array([d["t"][-1] - d["t"][0] for d in ds])
        return (w / w.sum()) @ np.array([coeffs(d) for d in ds])

    uniform = np.zeros(len(lam(multi_indices(2, K))))
    uniform[0] = 1.0  # F_0 = 1 on the unit square
    p = avg(pos) if pos else uniform
    return (p - 0.5 * avg(neg)) / 0.5 if neg else p


def mean_or_nan(v):
    return float(np.mean(v)) if v else float("nan")


def metric(c, phi, lk):
    return float(np.sum(lk * (c - phi) ** 2))


def main():
    d, out = sys.argv[1], sys.argv[2]
    lk = lam(multi_indices(2, K))
    pos = [load(f) for f in sorted(glob.glob(os.path.join(d, "positive_*.csv")))]
    neg = [load(f) for f in sorted(glob.glob(os.path.join(d, "negative_*.csv")))]
    defs = {"posonly": definition(pos, []), "negonly": definition([], neg),
            "posneg": definition(pos[:3], neg)}
    grid = load(os.path.join(d, "density_posneg.csv"))
    pts = np.column_stack([grid["x"], grid["y"]])
    F = basis_at(pts)
    n = int(round(np.sqrt(len(pts))))
    for which, phi in defs.items():
        rust = load(os.path.join(d, f"density_{which}.csv"))["density"]
        print(f"{which}: density, numpy against the Rust dump: max |diff| "
              f"{np.abs(F @ phi - rust).max():.2e}")
    print("metric of each demonstration against each definition:")
    for name, ds in [("positive", pos), ("negative", neg)]:
        for i, t in enumerate(ds):
            c = coeffs(t)
            print(f"  {name}_{i} ({t['t'][-1]:.1f} s): "
                  + ", ".join(f"{w} {metric(c, phi, lk):.3f}" for w, phi in defs.items()))
    # Sample points inside each neighbouring cell (10 x 10), to measure the wanted share.
    sub = (np.arange(10) + 0.5) / 50.0
    cell_pts = {rc: np.array([[0.2 * rc[1] + a, 0.2 * rc[0] + b] for b in sub for a in sub])
                for rc in NEIGHBOURS}
    cell_F = {rc: basis_at(p) for rc, p in cell_pts.items()}
    first = {}
    for which in ["posneg", "negonly"]:
        phi = defs[which]
        tally = {"edge": [0, 0], "corner": [0, 0]}
        print(f"{which} plans: metric; neighbouring cells as entered (in) or not (out), with the "
              "share of the cell where more time lowers the metric at the path's end")
        for f in sorted(glob.glob(os.path.join(d, f"plan_{which}_*.csv"))):
            p = load(f)
            c = coeffs(p)
            gbar = float(np.sum(lk * (c - phi) * c))
            row = np.clip((p["y"] * 5).astype(int), 0, 4)
            col = np.clip((p["x"] * 5).astype(int), 0, 4)
            entered = set(zip(row.tolist(), col.tolist()))
            parts = []
            wanted_missed, wanted_entered = [], []
            for rc in NEIGHBOURS:
                share = float(np.mean(cell_F[rc] @ (lk * (c - phi)) < gbar))
                parts.append(f"{'in' if rc in entered else 'out'}:{share:.2f}")
                (wanted_entered if rc in entered else wanted_missed).append(share)
                kind = "edge" if abs(rc[0] - 2) + abs(rc[1] - 2) == 1 else "corner"
                tally[kind][0] += rc in entered
                tally[kind][1] += 1
            near = np.hypot(p["x"] - OBJECT[0], p["y"] - OBJECT[1]).min()
            gg = F @ (lk * (c - phi)) - gbar
            rr = np.hypot(pts[:, 0] - OBJECT[0], pts[:, 1] - OBJECT[1])
            around = (rr >= RADIUS) & (rr < 0.3)
            eight = np.concatenate([cell_F[rc] @ (lk * (c - phi)) - gbar for rc in NEIGHBOURS])
            parts.append(f"| wanted: {np.mean(gg[around] < 0):.3f} of the ring 0.1-0.3 m, "
                         f"{np.mean(eight < 0):.3f} of the eight cells")
            print(f"  start ({p['x'][0]:.3f}, {p['y'][0]:.3f}): metric {metric(c, phi, lk):.4f}, "
                  f"nearest {near:.3f} m, cells " + " ".join(parts)
                  + f" | mean wanted share, missed cells: {mean_or_nan(wanted_missed):.2f}"
                  f", entered: {mean_or_nan(wanted_entered):.2f}")
            if which not in first:
                first[which] = (p, F @ (lk * (c - phi)) - gbar)
        print(f"  entered: {tally['edge'][0]} of {tally['edge'][1]} cells sharing an edge with "
              f"the object's cell (wholly within 0.32 m of its centre), {tally['corner'][0]} of "
              f"{tally['corner'][1]} sharing a corner")
        # The radius inside which no direction is wanted, at the end of the first path.
        g = first[which][1]
        r = np.hypot(pts[:, 0] - OBJECT[0], pts[:, 1] - OBJECT[1])
        rings = []
        for lo_r in np.arange(0.10, 0.36, 0.025):
            ring = (r >= lo_r) & (r < lo_r + 0.025)
            rings.append(f"{lo_r:.3f}:{np.mean(g[ring] < 0):.2f}")
        print(f"  first {which} path: share of each 2.5 cm ring around the object that is "
              "wanted: " + " ".join(rings))

    # The price the definition puts on wiping the cells around the object: the metric of each
    # posneg path with its last 2 s replaced by one lap around the object at radius r (each
    # lap at 0.15-0.26 m enters all eight cells around the object's), minus the path's own.
    print("posneg: metric change when a path's last 2 s become one lap at radius r around the "
          "object (the lap enters all eight cells around it)")
    phi = defs["posneg"]
    for f in sorted(glob.glob(os.path.join(d, "plan_posneg_*.csv"))):
        p = load(f)
        e0 = metric(coeffs(p), phi, lk)
        parts = []
        for rad in (0.15, 0.18, 0.22, 0.26):
            lap = {"t": p["t"], "x": p["x"].copy(), "y": p["y"].copy()}
            m = p["t"] > p["t"][-1] - 2.0
            a = 2.0 * np.pi * (p["t"][m] - p["t"][m][0]) / 2.0
            lap["x"][m] = OBJECT[0] + rad * np.cos(a)
            lap["y"][m] = OBJECT[1] + rad * np.sin(a)
            parts.append(f"r {rad:.2f}: {metric(coeffs(lap), phi, lk) - e0:+.4f}")
        print(f"  start ({p['x'][0]:.3f}, {p['y'][0]:.3f}): metric {e0:.4f}; " + ", ".join(parts))

    # What the metric sees of a definition: S(x) = sum_k Lambda_k phi_k F_k(x), the definition
    # smoothed by the metric's weights (an empty stay's pull is -S).
    r = np.hypot(pts[:, 0] - OBJECT[0], pts[:, 1] - OBJECT[1])
    smooth = {w: F @ (lk * phi) for w, phi in defs.items()}
    for w in defs:
        dens = F @ defs[w]
        print(f"{w}: ring averages (2.5 cm rings from r), density / smoothed by Lambda: "
              + " ".join(f"{a:.2f}:{dens[(r >= a) & (r < a + 0.025)].mean():.2f}/"
                         f"{smooth[w][(r >= a) & (r < a + 0.025)].mean():.3f}"
                         for a in np.arange(0.0, 0.45, 0.05)))

    fig, axes = plt.subplots(1, 4, figsize=(21, 5))
    p, g = first["posneg"]
    z = (F @ defs["posneg"]).reshape(n, n)
    panels = [
        (axes[0], z, np.abs(z).max(), "posneg density phi, first plan (60 s)"),
        (axes[1], smooth["posneg"].reshape(n, n) - 1.0, None,
         "what the metric sees: sum Lambda_k phi_k F_k(x), minus 1"),
        (axes[2], g.reshape(n, n), np.abs(g).max(),
         "g(x) - g_bar at the plan's end (blue: time there lowers the metric)"),
    ]
    for ax, field, v, title in panels:
        v = np.abs(field).max() if v is None else v
        im = ax.imshow(field, origin="lower", extent=[0, 1, 0, 1], cmap="RdBu_r", vmin=-v, vmax=v)
        fig.colorbar(im, ax=ax, shrink=0.8)
        ax.contour(np.linspace(0, 1, n), np.linspace(0, 1, n), g.reshape(n, n), levels=[0.0],
                   colors="green", linewidths=1.2)
        ax.plot(p["x"], p["y"], "k-", lw=0.4)
        ax.plot(p["x"][0], p["y"][0], "go")
        grid_axes(ax)
        ax.set_title(title, fontsize=9)
    ax = axes[3]
    bins = np.arange(0.0, 0.5, 0.02)
    mid = bins[:-1] + 0.01
    idx = np.digitize(r, bins)
    for which, colour in [("posneg", "C0"), ("negonly", "C1")]:
        dens = F @ defs[which]
        ax.plot(mid, [dens[idx == i].mean() for i in range(1, len(bins))], colour + "-",
                label=f"{which}: density phi")
        ax.plot(mid, [smooth[which][idx == i].mean() for i in range(1, len(bins))], colour + ":",
                lw=2, label=f"{which}: smoothed by Lambda")
        pr = np.concatenate([np.hypot(load(f)["x"] - OBJECT[0], load(f)["y"] - OBJECT[1])
                             for f in glob.glob(os.path.join(d, f"plan_{which}_*.csv"))])
        hist, _ = np.histogram(pr, bins=bins)
        ring_area = np.pi * (bins[1:] ** 2 - bins[:-1] ** 2)
        ax.step(mid, hist / len(pr) / ring_area, colour, where="mid", alpha=0.6,
                label=f"{which}: the 10 plans' time per area (density)")
    ax.axvline(RADIUS, color="red", lw=1)
    ax.axhline(0.0, color="0.5", lw=0.5)
    ax.set_ylim(-2, 8)
    ax.set_xlim(0, 0.48)
    ax.set_xlabel("distance from the object's centre (m); red: the object's edge")
    ax.legend(fontsize=7)
    ax.set_title("averages on rings around the object", fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=80)


if __name__ == "__main__":
    main()
