#!/usr/bin/env python3
"""One line per `dyad simulate compare` report: the mean and worst group spectrum error, the
mean per resonance, and where the error lies (the mean over the 16 groups of the signed
difference, simulated minus recorded, over the recorded level, in percent: bins more than a
bin below the resonance f0, within a bin of it, within a bin of 3 f0, the other bins above),
then the group medians within 0.04.

    python3 scripts/fidelity/spectrum_summary.py REPORT.json [LABEL]

numpy only; the bands are recomputed from the report's spectra (the same split as the Rust
side's `fit::stats::spectrum_error_bands`, which `examples/fit_scan.rs` prints).
"""

import json
import sys

import numpy as np

BINS = np.array([0.15 * (j + 1) for j in range(24)])
RES = [0.5, 1.0, 1.5, 2.5]


def bands(a, b, f0):
    d = (b - a) / a.sum() * 100
    peak = np.abs(BINS - f0) <= 0.15 + 1e-9
    harm = (np.abs(BINS - 3 * f0) <= 0.15 + 1e-9) & ~peak
    below = (BINS < f0) & ~peak
    above = ~(peak | harm | below)
    return [d[m].sum() for m in (below, peak, harm, above)]


def main():
    rep = json.load(open(sys.argv[1]))
    label = sys.argv[2] if len(sys.argv) > 2 else rep["population"]
    gs = [g for g in rep["comparison"]["groups"] if g["sim_spectrum"]]
    errs = np.array([100 * g["spectrum_error"] for g in gs])
    b = np.mean([bands(np.array(g["real_spectrum"]), np.array(g["sim_spectrum"]), g["resonance_hz"]) for g in gs],
                axis=0)
    per = " ".join(f"{np.mean([100 * g['spectrum_error'] for g in gs if g['resonance_hz'] == f]):.1f}" for f in RES)
    print(f"{label}: spectra mean {errs.mean():.1f} %, worst {errs.max():.1f} %; per resonance {per} %; "
          f"below {b[0]:+.1f}, peak {b[1]:+.1f}, 3f0 {b[2]:+.1f}, above {b[3]:+.1f} %; "
          f"medians within 0.04 {rep['medians_within_0_04']}/16 (worst {rep['worst_median_error']:.3f})")


if __name__ == "__main__":
    main()
