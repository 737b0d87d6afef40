#!/usr/bin/env python3
"""The Python reference for the dyad-gait benchmark: NCD as a gait researcher would chain it
by hand (numpy EDMD, the `hdbscan` package, scikit-learn's linear SVM), vectorized and
batched, with the same settings and window bounds as the Rust side.

    python3 scripts/reference/gait_ncd.py WALK.csv RATE_HZ WINDOW STEP MIN_CLUSTER_SIZE RUNS

WALK.csv is what `dyad gait generate` writes (a `t` column, then the channels). Prints one
JSON line: fit times per run (s), modes found, and per-sample streaming latencies (p50, p99,
max in microseconds) of the indicator function evaluated with numpy.
"""
import json
import sys
import time

import numpy as np


def fit(x, window, step, min_cluster_size, lam=1e-3):
    import hdbscan
    from sklearn.svm import LinearSVC

    n, c = x.shape
    mean, sd = x.mean(0), x.std(0)
    sd[sd <= 1e-12 * (1 + np.abs(mean))] = 1.0
    z = (x - mean) / sd
    psi = np.hstack([np.ones((n, 1)), z])  # linear basis: [1, x]
    nb = psi.shape[1]
    starts = np.arange(0, n - window + 1, step)
    # Every window's pairs at once: (S, window, N) views, then batched Gram products.
    win = np.lib.stride_tricks.sliding_window_view(psi, (window, nb))[starts, 0]
    xk, yk = win[:, :-1, :], win[:, 1:, :]
    m = window - 1
    g = np.einsum("swi,swj->sij", xk, xk, optimize=True) / m
    a = np.einsum("swi,swj->sij", yk, xk, optimize=True) / m
    reg = g + lam * np.eye(nb)
    # K = A (G + lam I)^-1  <=>  (G + lam I) K^T = A^T (G symmetric).
    k = np.transpose(np.linalg.solve(reg, np.transpose(a, (0, 2, 1))), (0, 2, 1))
    f = k[:, 1:, :].reshape(len(starts), -1)
    fsd = f.std(0)
    f = (f - f.mean(0)) / np.where(fsd > 1e-12, fsd, np.inf)
    sq = (f * f).sum(1)
    d = np.sqrt(np.maximum(sq[:, None] + sq[None, :] - 2 * f @ f.T, 0.0))
    np.fill_diagonal(d, 0.0)
    labels = hdbscan.HDBSCAN(metric="precomputed", min_cluster_size=min_cluster_size).fit_predict(d)
    # Each sample takes the label of the covering window with the nearest centre.
    centre = starts + (window - 1) / 2.0
    idx = np.arange(starts[-1] + window)
    w = np.clip(np.rint((idx - (window - 1) / 2.0) / step), 0, len(starts) - 1).astype(int)
    lo = np.ceil(np.maximum(idx + 1 - window, 0) / step).astype(int)
    hi = np.minimum(idx // step, len(starts) - 1)
    w = np.clip(w, lo, hi)
    del centre
    lab = labels[w]
    keep = lab >= 0
    feats = psi[:, 1:]
    svm = LinearSVC(C=1.0, loss="hinge", dual=True, max_iter=2000, tol=1e-3)
    svm.fit(feats[idx[keep]], lab[keep])
    modes = svm.predict(feats)
    return svm, mean, sd, modes, len(set(labels) - {-1})


def main():
    path, rate, window, step, mcs, runs = sys.argv[1:7]
    window, step, mcs, runs = int(window), int(step), int(mcs), int(runs)
    data = np.genfromtxt(path, delimiter=",", names=True)
    cols = [c for c in data.dtype.names if c != "t"]
    x = np.column_stack([data[c] for c in cols]).astype(float)
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        svm, mean, sd, modes, found = fit(x, window, step, mcs)
        times.append(time.perf_counter() - t0)
    # Streaming: one sample at a time, as a control loop would call it. sklearn's predict
    # costs ~50 us of input checking per call, so a competent user evaluates the linear
    # indicator with numpy directly.
    coef, bias = svm.coef_, svm.intercept_
    two = coef.shape[0] == 1
    lat = []
    for i in range(x.shape[0]):
        t0 = time.perf_counter_ns()
        zz = (x[i] - mean) / sd
        s = coef @ zz + bias
        _ = int(s[0] > 0) if two else int(np.argmax(s))
        lat.append(time.perf_counter_ns() - t0)
    lat = np.array(lat) / 1000.0
    print(json.dumps({
        "fit_s": times,
        "modes": found,
        "stream_us": {"p50": float(np.percentile(lat, 50)), "p99": float(np.percentile(lat, 99)),
                      "max": float(lat.max())},
        "samples": int(x.shape[0]),
    }))


if __name__ == "__main__":
    main()
