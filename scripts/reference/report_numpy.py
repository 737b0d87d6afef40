"""Reference values for the report's spectrum rules (gateway/src/report/spectrum.rs),
computed independently with numpy: the energy-weighted combination of unit-energy amplitude
spectra, the lab's per-loading-level weighting, energy within a resonance window, percent
loss in function, and the inclusion check's peak ratio.

    python3 scripts/reference/report_numpy.py > gateway/src/report/fixtures/spectra_numpy.json
"""
import json

import numpy as np

rng = np.random.default_rng(20261215)
DF = 4.0 / 128  # bins of 1/32 Hz from 0 to 4 Hz
F = np.arange(129) * DF
W = 0.5  # resonance window width, Hz


def unit(a):
    """An amplitude spectrum scaled so sum(A^2) df = 1."""
    return a / np.sqrt(np.sum(a * a) * DF)


def trial(f0, gain):
    a = rng.rayleigh(0.3, F.size) + gain * np.exp(-0.5 * ((F - f0) / 0.08) ** 2)
    return unit(a)


def combine(spectra):
    e = np.sum(np.square(spectra), axis=0)
    return np.sqrt(e / (np.sum(e) * DF))


def window(f0, w):
    return np.abs(F - f0) <= w / 2 + 1e-9


def energy_within(a, f0, w):
    m = window(f0, w)
    return float(np.sum(a[m] ** 2) * DF)


cases = []
for f0 in (0.5, 1.0, 1.5, 2.5):
    # Paretic and nonparetic arms, two loading levels with unequal trial counts.
    paretic = [[trial(f0, 0.6) for _ in range(3)], [trial(f0, 0.3) for _ in range(2)]]
    nonparetic = [[trial(f0, 1.5) for _ in range(2)], [trial(f0, 1.2) for _ in range(4)]]
    p = combine(np.array([combine(np.array(l)) for l in paretic]))
    n = combine(np.array([combine(np.array(l)) for l in nonparetic]))
    e_p, e_n = energy_within(p, f0, W), energy_within(n, f0, W)
    near = window(f0, 2 * W)
    k = np.flatnonzero(near)[np.argmax(n[near])]
    cases.append({
        "resonance_hz": f0,
        "paretic_levels": [[t.tolist() for t in l] for l in paretic],
        "nonparetic_levels": [[t.tolist() for t in l] for l in nonparetic],
        "combined_paretic": p.tolist(),
        "combined_nonparetic": n.tolist(),
        "energy_at_resonance_paretic": e_p,
        "energy_at_resonance_nonparetic": e_n,
        "percent_loss": (e_n - e_p) / e_n * 100,
        "inclusion_peak_hz": float(F[k]),
        "inclusion_peak_ratio": float(n[k] ** 2 / np.mean(n ** 2)),
    })

print(json.dumps({"bin_width_hz": DF, "frequencies": F.tolist(), "window_hz": W,
                  "cases": cases}))
