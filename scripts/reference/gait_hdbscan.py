#!/usr/bin/env python3
"""HDBSCAN fixtures for dyad-gait: the Python `hdbscan` package on precomputed Euclidean
distances, the way NCD calls it (metric="precomputed").

Writes services/gait/tests/fixtures/hdbscan_*.json, each with the points, the settings and
the package's labels (-1 noise). The Rust test recomputes the distances from the points
through its Gram-matrix path and requires an adjusted Rand index >= 0.99.

    pip install numpy hdbscan scikit-learn
    python3 scripts/reference/gait_hdbscan.py
"""
import json
import pathlib

import hdbscan
import numpy as np
from sklearn.metrics import adjusted_rand_score

OUT = pathlib.Path(__file__).resolve().parents[2] / "services/gait/tests/fixtures"


def blobs(rng, centres, spreads, counts, dim, noise):
    pts = [rng.normal(c, s, size=(n, dim)) for c, s, n in zip(centres, spreads, counts)]
    lo, hi = np.min(centres) - 3, np.max(centres) + 3
    pts.append(rng.uniform(lo, hi, size=(noise, dim)))
    return np.vstack(pts)


def case(name, x, min_cluster_size, min_samples, method="eom"):
    d = np.sqrt(((x[:, None, :] - x[None, :, :]) ** 2).sum(-1))
    labels = hdbscan.HDBSCAN(
        metric="precomputed",
        min_cluster_size=min_cluster_size,
        min_samples=min_samples,
        cluster_selection_method=method,
    ).fit_predict(d)
    OUT.mkdir(parents=True, exist_ok=True)
    doc = {
        "generator": "scripts/reference/gait_hdbscan.py",
        "hdbscan_version": hdbscan.__version__ if hasattr(hdbscan, "__version__") else "unknown",
        "min_cluster_size": min_cluster_size,
        "min_samples": min_samples,
        "cluster_selection_method": method,
        "points": [[round(float(v), 6) for v in row] for row in x],
        "labels": [int(v) for v in labels],
    }
    # The points are rounded for the file; the labels must not depend on that rounding.
    xr = np.array(doc["points"])
    dr = np.sqrt(((xr[:, None, :] - xr[None, :, :]) ** 2).sum(-1))
    again = hdbscan.HDBSCAN(metric="precomputed", min_cluster_size=min_cluster_size,
                            min_samples=min_samples,
                            cluster_selection_method=method).fit_predict(dr)
    assert adjusted_rand_score(labels, again) == 1.0
    (OUT / f"hdbscan_{name}.json").write_text(json.dumps(doc))
    print(name, "clusters", len(set(labels) - {-1}), "noise", int((labels < 0).sum()))


def main():
    rng = np.random.default_rng(11)
    # Three clusters of different density in 6-D with uniform noise.
    x = blobs(rng, [0.0, 4.0, 9.0], [0.4, 0.8, 1.2], [120, 90, 70], 6, 20)
    case("density", x, 10, 5)
    # Five small clusters in 3-D, min_samples left equal to min_cluster_size.
    x = blobs(rng, [0.0, 3.0, 6.0, 9.0, 12.0], [0.3] * 5, [40, 35, 30, 45, 25], 3, 15)
    case("five", x, 8, None)
    # Operator-like features: 400 points in 40-D on two elongated clusters.
    a = rng.normal(0, 1, size=(200, 40)) * np.linspace(2.0, 0.1, 40)
    b = rng.normal(0, 1, size=(200, 40)) * np.linspace(2.0, 0.1, 40) + 6.0
    case("elongated", np.vstack([a, b]), 15, 3)
    # Nested clusters: two groups of three tight blobs each. Excess of mass keeps the two
    # groups; leaf selection splits them into the six blobs.
    centres = [0.0, 0.7, 1.4, 12.0, 12.7, 13.4]
    x = blobs(rng, centres, [0.2] * 6, [40, 45, 50, 40, 45, 50], 2, 10)
    case("nested_eom", x, 10, 5, "eom")
    case("nested_leaf", x, 10, 5, "leaf")
    case("density_leaf", blobs(rng, [0.0, 4.0, 9.0], [0.4, 0.8, 1.2], [120, 90, 70], 6, 20),
         10, 5, "leaf")


if __name__ == "__main__":
    main()
