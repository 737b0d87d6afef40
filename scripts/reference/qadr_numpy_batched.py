#!/usr/bin/env python3
"""The QADR metrics of scripts/reference/qadr_numpy.py, batched over a whole study group as a
numpy user would write them: one (trials x samples) array per channel, one FFT call over the
sample axis, window masks as one boolean matrix and every windowed energy as one matrix
product, the median frequency from one cumulative sum. No Python loop runs per trial or per
frequency bin. `dynamictasks` drops masked rows, so trials keep different lengths; trials
of one remaining length are batched together (a loop over the distinct lengths, not over
trials).

The per-trial reference (qadr_numpy.py) stays the readable statement of the method ("the
lab's style"); this one is the baseline a numpy user would time. Both compute the same
numbers (same rules, same constants, imported from qadr_numpy.py): --compare checks every
metric of every trial against the per-trial reference.

  python3 scripts/reference/qadr_numpy_batched.py --bench DIR [--repeat N]
      Times this version on the study the Rust benchmark writes into DIR (manifest.json and
      raw little-endian float64 files, trials x [fx, fy, lifted, green] x samples) and prints
      JSON timings in the format of qadr_numpy.py --bench.

  python3 scripts/reference/qadr_numpy_batched.py --compare DIR
      Scores the study with both versions and prints the largest difference of each metric.

Only numpy is needed.
"""

import argparse
import json
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import qadr_numpy as ref  # noqa: E402  (constants and the per-trial reference)

METHODS = ("standard", "dynamictasks")


def window_matrix(method, f, centers, widths):
    """Boolean (windows x bins) matrix: bin k of frequency f[k] in window i (the same edge
    rules as ref.window_mask)."""
    c = np.asarray(centers, dtype=float)[:, None]
    w = np.asarray(widths, dtype=float)[:, None]
    if method == "standard":
        return np.abs(f[None, :] - c) <= w / 2.0 + ref.EDGE_TOL
    h = w / 2.0 + ref.DT_EDGE_TOL
    return (f[None, :] > c - h) & (f[None, :] < c + h)


def batch_metrics(method, f, a, df, f0, w):
    """Every metric of a (trials x bins) block of normalized amplitude spectra on one grid."""
    centers = [f0] + ref.TASK_FREQS + ref.AA_CENTERS
    widths = [w] * (1 + len(ref.TASK_FREQS)) + [ref.AA_WIDTH] * len(ref.AA_CENTERS)
    m = window_matrix(method, f, centers, widths).astype(float)
    e = a * a
    energies = (e @ m.T) * df
    # Median frequency: half the total energy reached, each bin spread over its width.
    eb = e * df
    cum = np.cumsum(eb, axis=1)
    half = cum[:, -1] / 2.0
    k = np.argmax(cum >= half[:, None], axis=1)
    rows = np.arange(len(k))
    before = np.where(k > 0, cum[rows, np.maximum(k - 1, 0)], 0.0)
    median = f[k] - df / 2.0 + (half - before) / eb[rows, k] * df
    return {
        "energy_at_resonance": energies[:, 0],
        "energy_at_frequency": energies[:, 1:1 + len(ref.TASK_FREQS)],
        "median_frequency": median,
        "average_amplitude": energies[:, 1 + len(ref.TASK_FREQS):],
    }


def no_motion(x, weights, count):
    """ref.no_motion on each row's valid samples (weights 0/1): RMS about the mean at most
    1e-12 of the largest magnitude."""
    safe = np.maximum(count, 1)
    mean = (x * weights).sum(axis=1) / safe
    dev = (x - mean[:, None]) * weights
    rms = np.sqrt((dev * dev).sum(axis=1) / safe)
    peak = np.abs(x * weights).max(axis=1)
    return (count == 0) | (peak == 0.0) | (rms <= ref.NO_MOTION_RMS * peak), mean


# Trials per block of the standard method: a block's temporaries (a few arrays of
# block x samples float64 and its rfft) stay in the 2 MiB L2 cache for the short trials
# instead of streaming through memory; long trials take a few trials at a time.
BLOCK_VALUES = 1 << 17


def standard(data, fs, f0, w):
    """The standard method on a (trials x 4 x n) group, in blocks of trials (each block one
    rfft call per axis); the results are joined in trial order."""
    block = max(1, BLOCK_VALUES // data.shape[2])
    parts = [standard_block(data[i:i + block], fs, f0, w) for i in range(0, data.shape[0], block)]
    included = np.concatenate([p[0] for p in parts])
    metrics = {k: np.concatenate([p[1][k] for p in parts]) for k in parts[0][1]}
    return included, metrics


def standard_block(data, fs, f0, w):
    """The standard method on a (trials x 4 x n) block: masked samples set to 0 after removing
    the mean of the valid ones, one rfft over the sample axis per force axis."""
    fx, fy, lifted, green = (data[:, c, :] for c in range(4))
    n = data.shape[2]
    valid = (lifted == 1.0) & (green != 1.0)
    weights = valid.astype(float)
    count = valid.sum(axis=1)
    freqs = np.fft.rfftfreq(n, d=1.0 / fs)
    band = (freqs > 0) & (freqs <= ref.BAND_MAX + ref.EDGE_TOL)
    df = fs / n
    included = count / fs >= ref.MIN_VALID_S
    if not band.any():
        included[:] = False
    total = np.zeros((data.shape[0], int(band.sum())))
    moving = np.zeros(data.shape[0], dtype=bool)
    for v in (fx, fy):
        still, mean = no_motion(v, weights, count)
        x = (v - mean[:, None]) * weights
        amp = np.abs(np.fft.rfft(x, axis=1)[:, band])
        band_energy = (amp * amp).sum(axis=1)
        ok = ~still & (band_energy > ref.NO_BAND_ENERGY * n * (x * x).sum(axis=1))
        norm = np.sqrt(np.where(ok, band_energy, 1.0) * df)
        total += np.where(ok[:, None], (amp / norm[:, None]) ** 2, 0.0)
        moving |= ok
    included &= moving
    a = np.sqrt(total[included])
    a /= np.sqrt((a * a).sum(axis=1) * df)[:, None]
    return included, batch_metrics("standard", freqs[band], a, df, f0, w)


def dt_binned(x, fs, centers):
    """The lab's 25-bin amplitude of each row of x (rows of one length): magnitudes of the
    ortho FFT over the first n // 2 bins at numpy's fftfreq frequencies, averaged per bin as
    one matrix product with the bin-membership matrix. Returns the bins and which rows
    carry motion in bins 1..24."""
    n = x.shape[1]
    still, _ = no_motion(x, np.ones_like(x), np.full(x.shape[0], n))
    frq = np.fft.fftfreq(n, d=1.0 / fs)[: n // 2]
    dw = centers[1] - centers[0]
    member = (frq[:, None] >= centers - dw / 2) & (frq[:, None] < centers + dw / 2)
    # Only FFT bins inside some 0.15 Hz bin matter: the magnitude of the others is never read.
    used = np.flatnonzero(member.any(axis=1))
    member = member[used].astype(float)
    counts = member.sum(axis=0)
    mag = np.abs(np.fft.rfft(x, axis=1, norm="ortho")[:, used])
    a = (mag @ member) / np.maximum(counts, 1)
    e = (a[:, 1:] ** 2).sum(axis=1)
    ok = ~still & (e > ref.NO_BAND_ENERGY * (x * x).sum(axis=1))
    a = a * np.sqrt(1.0 / np.where(ok, e * dw, 1.0))[:, None]
    return np.where(ok[:, None], a, 0.0), ok


def dynamictasks(data, fs, f0, w):
    """The dynamictasks method on a (trials x 4 x n) group: masked rows dropped, so trials of
    each remaining length are batched together."""
    fx, fy, lifted, green = (data[:, c, :] for c in range(4))
    valid = (lifted == 1.0) & (green != 1.0)
    count = valid.sum(axis=1)
    centers = ref.dt_centers()
    dw = centers[1] - centers[0]
    included = np.zeros(data.shape[0], dtype=bool)
    spectra = np.zeros((data.shape[0], len(centers)))
    for n in np.unique(count[count > ref.DT_MAX_EXCLUDED_ROWS]):
        rows = np.flatnonzero(count == n)
        keep = valid[rows]
        total = np.zeros((len(rows), len(centers)))
        moving = np.zeros(len(rows), dtype=bool)
        for v in (fx, fy):
            a, ok = dt_binned(v[rows][keep].reshape(len(rows), n), fs, centers)
            total += a
            moving |= ok
        norm = np.sqrt(1.0 / np.where(moving, (total[:, 1:] ** 2).sum(axis=1) * dw, 1.0))
        spectra[rows] = total * norm[:, None]
        included[rows] = moving
    a = spectra[included, 1:]
    return included, batch_metrics("dynamictasks", centers[1:], a, dw, f0, w)


BATCHED = {"standard": standard, "dynamictasks": dynamictasks}


def load(directory):
    with open(f"{directory}/manifest.json") as fh:
        manifest = json.load(fh)
    for g in manifest["groups"]:
        data = np.fromfile(f"{directory}/{g['file']}", dtype="<f8").reshape(g["trials"], 4, g["samples"])
        yield g, data


def bench(directory, repeat):
    """Best of `repeat` runs per group and method, as qadr_numpy.py --bench reports them."""
    out = {"numpy": np.__version__, "repeat": repeat, "style": "batched", "groups": []}
    for g, data in load(directory):
        res = {"name": g["name"], "trials": g["trials"], "samples": g["samples"]}
        for method in METHODS:
            best_wall, best_cpu, checksum = math.inf, math.inf, 0.0
            for _ in range(repeat):
                w0, c0 = time.perf_counter(), time.thread_time()
                included, m = BATCHED[method](data, g["rate_hz"], g["task_frequency_hz"], g["window_hz"])
                checksum = float(m["energy_at_resonance"].sum())
                best_wall = min(best_wall, time.perf_counter() - w0)
                best_cpu = min(best_cpu, time.thread_time() - c0)
            res[method] = {"seconds": best_wall, "cpu_seconds": best_cpu, "checksum": checksum,
                           "included": int(included.sum())}
        out["groups"].append(res)
    out["huge_page_mib"] = ref.huge_page_mib()
    json.dump(out, sys.stdout)
    print()


def compare(directory):
    """Largest absolute difference of every metric between this version and the per-trial
    reference, over every trial of the study; the same trials must be included."""
    worst = {}
    for g, data in load(directory):
        fs, f0, w = g["rate_hz"], g["task_frequency_hz"], g["window_hz"]
        for method in METHODS:
            included, m = BATCHED[method](data, fs, f0, w)
            row = 0
            for t in range(g["trials"]):
                r = ref.score(method, *data[t], fs, f0, w)
                if (r.get("excluded") is None) != bool(included[t]):
                    raise SystemExit(f"{g['name']} {method} trial {t}: exclusion differs")
                if not included[t]:
                    continue
                for key in ("energy_at_resonance", "energy_at_frequency", "median_frequency", "average_amplitude"):
                    d = float(np.max(np.abs(np.asarray(r[key]) - m[key][row])))
                    worst[f"{method} {key}"] = max(worst.get(f"{method} {key}", 0.0), d)
                row += 1
            print(f"{g['name']} {method}: {row} of {g['trials']} trials included in both", file=sys.stderr)
    json.dump(worst, sys.stdout, indent=1)
    print()


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bench", help="time this version on the study in this directory")
    ap.add_argument("--compare", help="compare every metric with the per-trial reference on this study")
    ap.add_argument("--repeat", type=int, default=3, help="with --bench: best of this many runs")
    a = ap.parse_args()
    if a.bench:
        bench(a.bench, a.repeat)
    elif a.compare:
        compare(a.compare)
    else:
        ap.error("give --bench DIR or --compare DIR")


if __name__ == "__main__":
    main()
