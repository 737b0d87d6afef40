#!/usr/bin/env python3
"""Independent numpy computation of the ergodic coefficients, definitions and metric
(SPEC section 5, thesis eqs. 5.1-5.5) for the task library's fixture test.

Writes services/task-library/tests/fixtures/ergodic_*.json; the Rust test
`numpy_fixtures` (tests/ergodic_properties.rs) recomputes each case and checks it to 1e-9.

The basis here is built by a different route from the Rust code: an explicit meshgrid of
multi-indices, np.cos evaluated on every (sample, k) pair at once, and np.trapezoid over
the sample times. Run: python3 scripts/reference/tasks_numpy.py
"""
import json
import pathlib

import numpy as np

OUT = pathlib.Path(__file__).resolve().parents[2] / "services/task-library/tests/fixtures"


def multi_indices(n, K):
    # Row-major: first dimension slowest, as the Rust basis enumerates them.
    grids = np.meshgrid(*[np.arange(K + 1)] * n, indexing="ij")
    return np.stack([g.ravel() for g in grids], axis=1)


def coefficients(times, states, lo, hi, wraps, K):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    L = hi - lo
    x = np.array(states, float)
    for i, w in enumerate(wraps):
        if w:
            x[:, i] = lo[i] + np.mod(x[:, i] - lo[i], L[i])
    ks = multi_indices(len(lo), K)
    h = np.sqrt(np.prod(np.where(ks == 0, 1.0, 0.5) * L, axis=1))
    # F[j, k] = prod_i cos(k_i pi (x_ji - lo_i) / L_i) / h_k
    arg = (x - lo)[:, None, :] * (np.pi * ks / L)[None, :, :]
    F = np.prod(np.cos(arg), axis=2) / h
    t = np.asarray(times, float)
    return np.trapezoid(F, t, axis=0) / (t[-1] - t[0]), ks


def lam(ks):
    n = ks.shape[1]
    return (1.0 + np.sum(ks.astype(float) ** 2, axis=1)) ** (-(n + 1) / 2)


def random_traj(rng, n, samples, lo, hi, wraps):
    t = np.cumsum(rng.uniform(0.005, 0.05, samples))
    t -= t[0]
    x = np.empty((samples, n))
    for i in range(n):
        L = hi[i] - lo[i]
        walk = lo[i] + L * (0.5 + 0.4 * np.sin(np.cumsum(rng.normal(0, 0.2, samples))))
        if wraps[i]:
            walk = walk + L * rng.integers(-2, 3, samples)  # off-range angles must wrap
        x[:, i] = walk
    return t, x


def main():
    rng = np.random.default_rng(20261214)
    OUT.mkdir(parents=True, exist_ok=True)
    cases = [
        ("ergodic_1d", [-1.0], [2.0], [False], 7, 200),
        ("ergodic_2d", [0.0, -0.5], [1.0, 1.5], [False, False], 10, 300),
        ("ergodic_cartpole", [-np.pi, -6.0], [np.pi, 6.0], [True, False], 8, 400),
        ("ergodic_3d", [0.0, 0.0, -2.0], [1.0, 2.0, 2.0], [False, False, False], 4, 150),
    ]
    for name, lo, hi, wraps, K, samples in cases:
        n = len(lo)
        demos = []
        for label in ["positive", "positive", "negative"]:
            t, x = random_traj(rng, n, samples, lo, hi, wraps)
            c, ks = coefficients(t, x, lo, hi, wraps, K)
            demos.append({"label": label, "times": t.tolist(), "states": x.tolist(),
                          "coefficients": c.tolist(), "duration": float(t[-1] - t[0])})
        beta = 0.5
        pos = [d for d in demos if d["label"] == "positive"]
        neg = [d for d in demos if d["label"] == "negative"]

        def avg(ds):
            w = np.array([d["duration"] for d in ds])
            return (w / w.sum()) @ np.array([d["coefficients"] for d in ds])

        phi = (avg(pos) - beta * avg(neg)) / (1 - beta)
        t, x = random_traj(rng, n, samples, lo, hi, wraps)
        c, ks = coefficients(t, x, lo, hi, wraps, K)
        metric = float(np.sum(lam(ks) * (c - phi) ** 2))
        case = {"lo": lo, "hi": hi, "wraps": wraps, "order": K, "beta": beta,
                "demonstrations": demos, "definition": phi.tolist(),
                "trajectory": {"times": t.tolist(), "states": x.tolist(),
                               "coefficients": c.tolist()},
                "lambda": lam(ks).tolist(), "ergodic_metric": metric}
        (OUT / f"{name}.json").write_text(json.dumps(case))
        print(f"wrote {name}.json: {len(ks)} coefficients, metric {metric:.6g}")


if __name__ == "__main__":
    main()
