#!/usr/bin/env python3
"""Reference QADR metrics in numpy, written from the text of SPEC section 3 and
docs/qadr.md (not from the Rust code), to check the assessment service against.

Two uses:

  python3 scripts/reference/qadr_numpy.py --fixture services/assessment/tests/fixtures/qadr_numpy.json
      Generates random and structured signals of several lengths (odd, even, prime), with and
      without masks, at 20/50/200 Hz, and writes every metric of both methods, plus percent
      loss, haptic improvement and the inclusion check on groups of them, to a JSON fixture.
      Signals are stored as recipes (tones, seeded splitmix64 noise and random walks, run-length
      masks) that the Rust test regenerates; checksums of each generated channel guard the
      regeneration.

  python3 scripts/reference/qadr_numpy.py --bench DIR
      Times this reference on the study written by the Rust benchmark into DIR
      (manifest.json + raw little-endian float64 files) and prints JSON timings.

Only numpy is needed.
"""

import argparse
import json
import math
import sys
import time

import numpy as np

BAND_MAX = 4.0
EDGE_TOL = 1e-9  # standard window edges
DT_EDGE_TOL = 1e-13  # dynamictasks window edges
MIN_VALID_S = 1.25
TASK_FREQS = [0.5, 1.0, 1.5, 2.5]
AA_CENTERS = [i * 0.25 for i in range(14)]  # 0, 0.25, ..., 3.25 Hz
AA_WIDTH = 1.0
NO_MOTION_RMS = 1e-12
NO_BAND_ENERGY = 1e-20
DT_BINS = 25
DT_MAX_EXCLUDED_ROWS = 25


# ---------------------------------------------------------------------------------------------
# Signals: portable recipes


GAMMA = np.uint64(0x9E3779B97F4A7C15)
M1 = np.uint64(0xBF58476D1CE4E5B9)
M2 = np.uint64(0x94D049BB133111EB)


def splitmix_uniform(seed, n):
    """Uniform [-1, 1) from splitmix64: output i mixes seed + (i + 1) * gamma (mod 2^64)."""
    with np.errstate(over="ignore"):
        z = np.uint64(seed) + (np.arange(1, n + 1, dtype=np.uint64) * GAMMA)
        z = (z ^ (z >> np.uint64(30))) * M1
        z = (z ^ (z >> np.uint64(27))) * M2
        z = z ^ (z >> np.uint64(31))
    u = (z >> np.uint64(11)).astype(np.float64) * (1.0 / float(1 << 53))
    return u * 2.0 - 1.0


def make_channel(recipe, n, fs):
    i = np.arange(n, dtype=np.float64)
    x = np.zeros(n)
    for c in recipe:
        k = c["kind"]
        if k == "tone":
            x = x + c["amp"] * np.sin(2.0 * math.pi * c["freq"] * i / fs + c["phase"])
        elif k == "noise":
            x = x + c["amp"] * splitmix_uniform(c["seed"], n)
        elif k == "walk":
            x = x + c["amp"] * np.cumsum(splitmix_uniform(c["seed"], n))
        elif k == "offset":
            x = x + c["value"]
        else:
            raise ValueError(k)
    return x


def make_mask(rle, n):
    if rle is None:
        return None
    m = np.concatenate([np.full(cnt, float(v)) for v, cnt in rle])
    assert len(m) == n, (len(m), n)
    return m


def checks(x):
    return {"sum": float(np.sum(x)), "sumsq": float(np.sum(x * x)), "head": [float(v) for v in x[:3]]}


# ---------------------------------------------------------------------------------------------
# Common pieces


def valid_samples(n, lifted, green):
    """Valid: arm lifted and ball not green, for the masks that exist."""
    v = np.ones(n, dtype=bool)
    if lifted is not None:
        v &= lifted == 1.0
    if green is not None:
        v &= green != 1.0
    return v


def no_motion(v):
    """RMS about the mean at most 1e-12 of the largest magnitude (docs/qadr.md)."""
    if len(v) == 0:
        return True
    peak = np.max(np.abs(v))
    if peak == 0.0:
        return True
    return math.sqrt(np.mean((v - v.mean()) ** 2)) <= NO_MOTION_RMS * peak


def window_mask(method, f, c, width):
    if method == "standard":
        return np.abs(f - c) <= width / 2.0 + EDGE_TOL
    h = width / 2.0 + DT_EDGE_TOL
    return (f > c - h) & (f < c + h)


def energy_in(method, f, a, df, c, width):
    m = window_mask(method, f, c, width)
    return float(np.sum(a[m] ** 2) * df)


def median_frequency(f, a, df):
    """Half the total energy reached, each bin spread over [f - df/2, f + df/2]."""
    e = a ** 2 * df
    half = e.sum() / 2.0
    cum = np.cumsum(e)
    k = int(np.argmax(cum >= half))
    before = cum[k - 1] if k > 0 else 0.0
    return float(f[k] - df / 2.0 + (half - before) / e[k] * df)


def metrics(method, f, a, df, f0, w):
    out = {
        "energy_at_resonance": None if f0 is None else energy_in(method, f, a, df, f0, w),
        "energy_at_frequency": [energy_in(method, f, a, df, c, w) for c in TASK_FREQS],
        "median_frequency": median_frequency(f, a, df),
        "average_amplitude": [energy_in(method, f, a, df, c, AA_WIDTH) for c in AA_CENTERS],
        "frequencies": [float(v) for v in f],
        "amplitude": [float(v) for v in a],
        "bin_width_hz": float(df),
    }
    return out


# ---------------------------------------------------------------------------------------------
# standard (SPEC section 3)


def standard_spectrum(fx, fy, lifted, green, fs):
    n = len(fx)
    valid = valid_samples(n, lifted, green)
    nv = int(valid.sum())
    res = {"valid_samples": nv, "valid_seconds": nv / fs}
    if nv / fs < MIN_VALID_S:
        res["excluded"] = "too little valid time"
        return res, None
    freqs = np.fft.rfftfreq(n, d=1.0 / fs)
    band = (freqs > 0) & (freqs <= BAND_MAX + EDGE_TOL)
    if not band.any():
        res["excluded"] = "too short"
        return res, None
    df = fs / n
    amps = []
    for v in (fx, fy):
        kept = v[valid]
        if no_motion(kept):
            continue
        x = np.where(valid, v - kept.mean(), 0.0)
        a = np.abs(np.fft.rfft(x))[band]
        if not np.sum(a ** 2) > NO_BAND_ENERGY * n * np.sum(x ** 2):
            continue
        amps.append(a / math.sqrt(np.sum(a ** 2) * df))
    if not amps:
        res["excluded"] = "no motion"
        return res, None
    a = np.sqrt(sum(x ** 2 for x in amps))
    a = a / math.sqrt(np.sum(a ** 2) * df)
    return res, (freqs[band], a, df)


# ---------------------------------------------------------------------------------------------
# dynamictasks (SPEC section 3: the lab's published pipeline)


def dt_centers():
    w = [0.0]
    for _ in range(DT_BINS - 1):
        w.append(w[-1] + 0.15)
    return np.array(w)


def dt_normalize(a, dw):
    e = np.sum(a[1:] ** 2) * dw
    return a * math.sqrt(1.0 / e)


def dt_axis(y, fs, w):
    n = len(y)
    if no_motion(y):
        return None
    mag = np.abs(np.fft.fft(y, norm="ortho"))[: n // 2]
    frq = np.fft.fftfreq(n, d=1.0 / fs)[: n // 2]
    dw = w[1] - w[0]
    a = np.zeros(len(w))
    for j in range(len(w)):
        sel = (frq >= w[j] - dw / 2) & (frq < w[j] + dw / 2)
        if sel.any():
            a[j] = mag[sel].mean()
    if not np.sum(a[1:] ** 2) > NO_BAND_ENERGY * np.sum(y ** 2):
        return None
    return dt_normalize(a, dw)


def dynamictasks_spectrum(fx, fy, lifted, green, fs):
    valid = valid_samples(len(fx), lifted, green)
    x, y = fx[valid], fy[valid]
    n = len(x)
    res = {"valid_samples": n, "valid_seconds": n / fs}
    if n <= DT_MAX_EXCLUDED_ROWS:
        res["excluded"] = "25 or fewer rows"
        return res, None
    w = dt_centers()
    dw = w[1] - w[0]
    axes = [a for a in (dt_axis(x, fs, w), dt_axis(y, fs, w)) if a is not None]
    if not axes:
        res["excluded"] = "no motion"
        return res, None
    a = dt_normalize(sum(axes), dw)
    return res, (w[1:], a[1:], dw)


SPECTRUM = {"standard": standard_spectrum, "dynamictasks": dynamictasks_spectrum}


def score(method, fx, fy, lifted, green, fs, f0, w):
    res, sp = SPECTRUM[method](fx, fy, lifted, green, fs)
    if sp is None:
        return res
    res["excluded"] = None
    res.update(metrics(method, *sp, f0, w))
    return res


# ---------------------------------------------------------------------------------------------
# Comparisons of groups (percent loss, haptic improvement, inclusion check)


def combine(method, spectra):
    """Sum and renormalize: energy for standard, amplitude for dynamictasks."""
    f, _, df = spectra[0]
    if method == "standard":
        a = np.sqrt(sum(s[1] ** 2 for s in spectra))
    else:
        a = sum(s[1] for s in spectra)
    return f, a / math.sqrt(np.sum(a ** 2) * df), df


def group_metrics(method, a_group, b_group, f0, w):
    """a_group: paretic / haptic; b_group: nonparetic / no haptics."""
    fa, aa, df = combine(method, a_group)
    fb, ab, _ = combine(method, b_group)
    e_a = energy_in(method, fa, aa, df, f0, w)
    e_b = energy_in(method, fb, ab, df, f0, w)
    # Inclusion check on the b group as the nonparetic arm.
    region = window_mask(method, fb, f0, 2.0 * w)
    idx = np.flatnonzero(region)
    k = idx[int(np.argmax(ab[idx]))]
    ratio = float(ab[k] ** 2 / np.mean(ab ** 2))
    in_win = bool(window_mask(method, np.array([fb[k]]), f0, w)[0])
    return {
        "energy_a": e_a,
        "energy_b": e_b,
        "percent_loss": (e_b - e_a) / e_b * 100.0,
        "haptic_improvement": (e_a - e_b) / e_b,
        "inclusion": {"included": bool(ratio >= 2.0 and in_win), "peak_frequency_hz": float(fb[k]), "peak_ratio": ratio},
    }


# ---------------------------------------------------------------------------------------------
# Fixture cases


def rle_runs(rng, n, p_on, mean_run):
    runs, left, v = [], n, int(rng.random() < p_on)
    while left > 0:
        cnt = int(min(left, max(1, rng.geometric(1.0 / mean_run))))
        runs.append([v, cnt])
        left -= cnt
        v = 1 - v
    return runs


def random_recipe(rng, fs, structured):
    comps = []
    if structured:
        for _ in range(int(rng.integers(1, 4))):
            comps.append({"kind": "tone", "amp": float(np.round(rng.uniform(0.2, 3.0), 3)),
                          "freq": float(np.round(rng.uniform(0.2, 3.9), 4)),
                          "phase": float(np.round(rng.uniform(0, 6.28), 3))})
        comps.append({"kind": "noise", "seed": int(rng.integers(0, 2 ** 63)), "amp": 0.05})
    else:
        comps.append({"kind": "noise", "seed": int(rng.integers(0, 2 ** 63)), "amp": float(np.round(rng.uniform(0.5, 2), 3))})
        comps.append({"kind": "walk", "seed": int(rng.integers(0, 2 ** 63)), "amp": float(np.round(rng.uniform(0.05, 0.3), 3))})
        comps.append({"kind": "tone", "amp": float(np.round(rng.uniform(0.5, 2), 3)),
                      "freq": float(rng.choice(TASK_FREQS)), "phase": 0.7})
    comps.append({"kind": "offset", "value": float(np.round(rng.uniform(-5, 5), 3))})
    return comps


def build_cases(rng):
    cases = []
    params = [(1.0, 0.4), (1.5, 0.6), (2.5, 0.6), (0.5, 0.4), (None, 0.6), (0.77, 0.25), (2.0, 1.0), (1.5, 0.4)]
    pi = 0

    def add(name, n, fs, fx, fy, lifted=None, green=None, p=None):
        nonlocal pi
        if p is None:
            p = params[pi % len(params)]
            pi += 1
        cases.append({"name": name, "n": n, "fs": fs, "fx": fx, "fy": fy, "lifted": lifted,
                      "green": green, "task_frequency_hz": p[0], "window_hz": p[1]})

    shapes = [(599, 20.0), (600, 20.0), (601, 20.0), (997, 50.0), (1024, 20.0), (6000, 50.0),
              (6000, 200.0), (24000, 200.0)]
    for n, fs in shapes:
        for kind in ("random", "structured"):
            st = kind == "structured"
            add(f"{kind} n={n} fs={fs:g}", n, fs, random_recipe(rng, fs, st), random_recipe(rng, fs, st))
            if n <= 6000 or kind == "random":
                add(f"{kind} masked n={n} fs={fs:g}", n, fs, random_recipe(rng, fs, st),
                    random_recipe(rng, fs, st), lifted=rle_runs(rng, n, 0.8, 80), green=rle_runs(rng, n, 0.3, 40))
    # Only one mask of each kind.
    add("lifted only n=600", 600, 20.0, random_recipe(rng, 20.0, False), random_recipe(rng, 20.0, True),
        lifted=rle_runs(rng, 600, 0.7, 60))
    add("green only n=601", 601, 20.0, random_recipe(rng, 20.0, True), random_recipe(rng, 20.0, False),
        green=rle_runs(rng, 601, 0.3, 30))
    # Pure tones on the grid: all energy at one frequency.
    add("tone 1.5 Hz on bin", 600, 20.0, [{"kind": "tone", "amp": 2.0, "freq": 1.5, "phase": 0.1}],
        [{"kind": "tone", "amp": 1.0, "freq": 1.5, "phase": 1.0}], p=(1.5, 0.6))
    add("two tones 1.05/2.55 Hz", 400, 20.0,
        [{"kind": "tone", "amp": 2.0, "freq": 1.05, "phase": 0.0}, {"kind": "tone", "amp": 1.0, "freq": 2.55, "phase": 0.2}],
        [{"kind": "offset", "value": 0.0}], p=(1.0, 0.4))
    # Exclusions and edges.
    add("constant", 600, 20.0, [{"kind": "offset", "value": 0.1}], [{"kind": "offset", "value": -2.3}], p=(1.0, 0.4))
    add("one axis constant", 600, 20.0, random_recipe(rng, 20.0, True), [{"kind": "offset", "value": 0.3}], p=(1.0, 0.4))
    add("24 valid samples", 600, 20.0, random_recipe(rng, 20.0, False), random_recipe(rng, 20.0, False),
        lifted=[[0, 576], [1, 24]], p=(1.0, 0.4))
    add("25 valid samples", 600, 20.0, random_recipe(rng, 20.0, False), random_recipe(rng, 20.0, False),
        lifted=[[1, 25], [0, 575]], p=(1.0, 0.4))
    add("26 valid samples", 600, 20.0, random_recipe(rng, 20.0, False), random_recipe(rng, 20.0, False),
        green=[[1, 300], [0, 26], [1, 274]], p=(1.0, 0.4))
    add("short 37 samples", 37, 20.0, random_recipe(rng, 20.0, False), random_recipe(rng, 20.0, False), p=(1.0, 0.4))
    add("low rate 7 Hz", 211, 7.0, random_recipe(rng, 7.0, False), random_recipe(rng, 7.0, True), p=(2.5, 0.6))
    return cases


def generate(case):
    n, fs = case["n"], case["fs"]
    fx = make_channel(case["fx"], n, fs)
    fy = make_channel(case["fy"], n, fs)
    return fx, fy, make_mask(case["lifted"], n), make_mask(case["green"], n)


def build_fixture(seed):
    rng = np.random.default_rng(seed)
    cases = build_cases(rng)
    spectra = {"standard": [], "dynamictasks": []}
    for idx, c in enumerate(cases):
        fx, fy, lifted, green = generate(c)
        c["checks"] = {"fx": checks(fx), "fy": checks(fy)}
        c["results"] = {}
        for method in ("standard", "dynamictasks"):
            r = score(method, fx, fy, lifted, green, c["fs"], c["task_frequency_hz"], c["window_hz"])
            c["results"][method] = r
            if r["excluded"] is None:
                spectra[method].append((idx, c["n"], c["fs"], r))
    # Groups: trials of one grid split into an "a" group (paretic / haptic) and a "b" group
    # (nonparetic / no haptics).
    groups = []
    for method in ("standard", "dynamictasks"):
        by_grid = {}
        for idx, n, fs, r in spectra[method]:
            key = (n, fs) if method == "standard" else "bins"
            by_grid.setdefault(key, []).append((idx, r))
        for key, members in sorted(by_grid.items(), key=lambda kv: str(kv[0])):
            if len(members) < 3:
                continue
            for f0, w in ((1.0, 0.4), (2.5, 0.6), (1.5, 0.6)):
                a = [m[0] for m in members[: len(members) // 2]]
                b = [m[0] for m in members[len(members) // 2:]]
                sp = lambda ids: [(np.array(cases[i]["results"][method]["frequencies"]),
                                   np.array(cases[i]["results"][method]["amplitude"]),
                                   cases[i]["results"][method]["bin_width_hz"]) for i in ids]
                g = group_metrics(method, sp(a), sp(b), f0, w)
                if g["energy_b"] <= 0:
                    continue
                groups.append({"method": method, "a": a, "b": b, "task_frequency_hz": f0, "window_hz": w, **g})
            if method == "dynamictasks":
                break
    return {"generator": "scripts/reference/qadr_numpy.py", "seed": seed, "numpy": np.__version__,
            "splitmix64": "output i (from 0) mixes seed + (i + 1) * 0x9E3779B97F4A7C15; u = (z >> 11) / 2^53; value = 2u - 1",
            "cases": cases, "groups": groups}


# ---------------------------------------------------------------------------------------------
# Benchmark


def huge_page_mib():
    """This process's anonymous memory on transparent huge pages, in MiB (Linux; 0 elsewhere).
    numpy asks for them for large arrays by default, so the study's arrays are on them."""
    try:
        with open("/proc/self/smaps_rollup") as fh:
            for line in fh:
                if line.startswith("AnonHugePages:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def bench(directory, repeat):
    """Best of `repeat` runs per group and method: wall time and this thread's CPU time (the
    latter is not inflated by other processes on a shared machine)."""
    with open(f"{directory}/manifest.json") as fh:
        manifest = json.load(fh)
    out = {"numpy": np.__version__, "repeat": repeat, "groups": []}
    for g in manifest["groups"]:
        data = np.fromfile(f"{directory}/{g['file']}", dtype="<f8").reshape(g["trials"], 4, g["samples"])
        res = {"name": g["name"], "trials": g["trials"], "samples": g["samples"]}
        for method in ("standard", "dynamictasks"):
            best_wall, best_cpu, checksum = math.inf, math.inf, 0.0
            for _ in range(repeat):
                w0, c0 = time.perf_counter(), time.thread_time()
                checksum = 0.0
                for t in range(g["trials"]):
                    fx, fy, lifted, green = data[t]
                    r = score(method, fx, fy, lifted, green, g["rate_hz"], g["task_frequency_hz"], g["window_hz"])
                    if r.get("excluded") is None:
                        checksum += r["energy_at_resonance"]
                best_wall = min(best_wall, time.perf_counter() - w0)
                best_cpu = min(best_cpu, time.thread_time() - c0)
            res[method] = {"seconds": best_wall, "cpu_seconds": best_cpu, "checksum": checksum}
        out["groups"].append(res)
    out["huge_page_mib"] = huge_page_mib()
    json.dump(out, sys.stdout)
    print()


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--fixture", help="write the JSON fixture here")
    ap.add_argument("--seed", type=int, default=20240607)
    ap.add_argument("--bench", help="time the reference on the study in this directory")
    ap.add_argument("--repeat", type=int, default=3, help="with --bench: best of this many runs")
    a = ap.parse_args()
    if a.fixture:
        fx = build_fixture(a.seed)
        with open(a.fixture, "w") as fh:
            json.dump(fx, fh, separators=(",", ":"))
            fh.write("\n")
        print(f"wrote {a.fixture}: {len(fx['cases'])} cases, {len(fx['groups'])} groups")
    elif a.bench:
        bench(a.bench, a.repeat)
    else:
        ap.error("give --fixture FILE or --bench DIR")


if __name__ == "__main__":
    main()
