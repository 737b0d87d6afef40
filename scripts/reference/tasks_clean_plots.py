"""Plots of the cleaning study's demonstrations, definitions and planned paths, from the CSV
files `tasks_clean_probe` writes with DUMP=DIR (docs/tasks-results.md):

    DUMP=/tmp/clean cargo run --release -p dyad-task-library --example tasks_clean_probe -- 10 60 10 d
    python3 scripts/reference/tasks_clean_plots.py /tmp/clean OUT.png

One row: the positive and negative demonstrations over the 5 x 5 grid with the object, then
for posonly, negonly and posneg the definition's density (its negative part hatched in blue
tones) with the planned path from the first start whose file is found. Also prints, per
definition, the share of its mass in each 5 x 5 cell and in the ring 0.1-0.2 m around the
object, and per demonstration the share of its time in each cell, so the demonstrations can
be compared with what the thesis describes.
"""

import glob
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

OBJECT = (0.5, 0.5)
RADIUS = 0.1


def load(path):
    return np.genfromtxt(path, delimiter=",", names=True)


def cells(x, y, w=None):
    """Share of the weights w (or of the samples) in each 5 x 5 cell, row 0 at y in [0, 0.2)."""
    i = np.clip((y * 5).astype(int), 0, 4)
    j = np.clip((x * 5).astype(int), 0, 4)
    out = np.zeros((5, 5))
    np.add.at(out, (i, j), 1.0 if w is None else w)
    return out / out.sum()


def grid_axes(ax):
    for v in np.linspace(0, 1, 6):
        ax.axhline(v, color="0.7", lw=0.5)
        ax.axvline(v, color="0.7", lw=0.5)
    ax.add_patch(plt.Circle(OBJECT, RADIUS, color="red", fill=False, lw=1.5))
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_aspect("equal")


def main():
    d, out = sys.argv[1], sys.argv[2]
    fig, axes = plt.subplots(1, 4, figsize=(20, 5))
    ax = axes[0]
    grid_axes(ax)
    for f in sorted(glob.glob(os.path.join(d, "positive_*.csv"))):
        t = load(f)
        ax.plot(t["x"], t["y"], "k-", lw=0.6)
        print(os.path.basename(f), "time share per cell (rows y up):")
        print(np.round(cells(t["x"], t["y"])[::-1], 3))
    for f in sorted(glob.glob(os.path.join(d, "negative_*.csv"))):
        t = load(f)
        ax.plot(t["x"], t["y"], "r-", lw=0.6)
        print(os.path.basename(f), "time share per cell (rows y up):")
        print(np.round(cells(t["x"], t["y"])[::-1], 3))
    ax.set_title("demonstrations: positive (black), negative (red)")
    for ax, which in zip(axes[1:], ["posonly", "negonly", "posneg"]):
        g = load(os.path.join(d, f"density_{which}.csv"))
        n = int(round(np.sqrt(len(g))))
        z = g["density"].reshape(n, n)
        lim = np.abs(z).max()
        im = ax.imshow(z, origin="lower", extent=[0, 1, 0, 1], cmap="RdBu_r", vmin=-lim, vmax=lim)
        fig.colorbar(im, ax=ax, shrink=0.8)
        grid_axes(ax)
        r = np.hypot(g["x"] - OBJECT[0], g["y"] - OBJECT[1])
        print(
            f"{which}: density min {z.min():.2f} max {z.max():.2f}; at the centre "
            f"{z[n // 2, n // 2]:.2f}; mass inside the object {np.sum(g['density'][r < RADIUS]) / len(g):.3f}, "
            f"in the ring 0.1-0.2 m {np.sum(g['density'][(r >= RADIUS) & (r < 0.2)]) / len(g):.3f} "
            f"(uniform: {np.pi * RADIUS**2:.3f}, {np.pi * (0.04 - 0.01):.3f})"
        )
        print(f"{which} mass share per cell (rows y up):")
        print(np.round(cells(g["x"], g["y"], g["density"])[::-1], 3))
        plans = sorted(glob.glob(os.path.join(d, f"plan_{which}_*.csv")))
        if plans:
            p = load(plans[0])
            ax.plot(p["x"], p["y"], "k-", lw=0.5)
            ax.plot(p["x"][0], p["y"][0], "go")
            hit = np.hypot(p["x"] - OBJECT[0], p["y"] - OBJECT[1]) < RADIUS
            ax.set_title(
                f"{which}: path from ({p['x'][0]:.2f}, {p['y'][0]:.2f}), "
                + (f"contact at {p['t'][hit][0]:.1f} s" if hit.any() else "no contact")
            )
    fig.tight_layout()
    fig.savefig(out, dpi=80)


if __name__ == "__main__":
    main()
