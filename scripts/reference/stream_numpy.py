#!/usr/bin/env python3
"""numpy reference for the streaming QADR benchmark (services/assessment/benches/stream.rs).

Reads fx, fy, lifted (little-endian float64, concatenated, equal lengths) and computes the
standard method's energy@resonance (SPEC section 3) on every window of `window` samples,
`hop` apart, as a competent numpy user would for a live stream: per window, centre the
valid samples, zero the masked ones, rfft both axes, keep 0 < f <= 4 Hz, unit energy per
axis, combine by energy, renormalize, sum the window |f - f0| <= w/2 + 1e-9. Each window is
timed on its own (perf_counter_ns). Prints JSON {"us": [...], "energy_at_resonance": [...]}.

usage: stream_numpy.py FILE FS WINDOW HOP F0 W
"""
import json
import sys
import time

import numpy as np


def main():
    path, fs, window, hop, f0, w = sys.argv[1:7]
    fs, window, hop, f0, w = float(fs), int(window), int(hop), float(f0), float(w)
    data = np.fromfile(path, dtype="<f8")
    n = data.size // 3
    fx, fy, lifted = data[:n], data[n:2 * n], data[2 * n:]
    freqs = np.fft.rfftfreq(window, 1.0 / fs)
    df = fs / window
    band = (freqs > 0) & (freqs <= 4.0 + 1e-9)
    fb = freqs[band]
    sel = np.abs(fb - f0) <= w / 2 + 1e-9
    us, energies = [], []
    for start in range(0, n - window + 1, hop):
        t0 = time.perf_counter_ns()
        m = lifted[start:start + window]
        nv = m.sum()
        if nv / fs < 1.25:
            e = 0.0
        else:
            xy = np.stack([fx[start:start + window], fy[start:start + window]])
            mean = (xy * m).sum(axis=1, keepdims=True) / nv
            amp = np.abs(np.fft.rfft((xy - mean) * m, axis=1)[:, band])
            amp /= np.sqrt((amp ** 2).sum(axis=1, keepdims=True) * df)
            a = np.sqrt((amp ** 2).sum(axis=0))
            a /= np.sqrt((a ** 2).sum() * df)
            e = float((a[sel] ** 2).sum() * df)
        us.append((time.perf_counter_ns() - t0) / 1e3)
        energies.append(e)
    json.dump({"us": us, "energy_at_resonance": energies}, sys.stdout)


if __name__ == "__main__":
    main()
