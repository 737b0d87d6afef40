#!/usr/bin/env python3
"""Figures and tables of docs/sim-fidelity.md, from what `dyad simulate compare` and
`dyad simulate cross-validate` wrote (JSON), checked against the lab's CSV files.

    python3 scripts/fidelity/plots.py --data /work/shared/data/dynamictasks \
        --compare fitted.json [--before hand-tuned.json] [--folds loo.json] \
        [--width] --out docs/img

Needs numpy and matplotlib (pip install matplotlib). Writes docs/img/fidelity-*.png and
prints the markdown tables of the report.

Independent check: the real group medians, IQRs and mean normalized spectra are recomputed
here from the CSV files with numpy (numpy.percentile's linear rule, spectra renormalized to
unit energy over 0.15-3.6 Hz and averaged per group); the script stops if the Rust report's
real numbers differ by more than 1e-9. The simulated summaries (median, spectrum error, peak
bin) are recomputed from the report's per-trial values and spectra, with the same check.
"""

import argparse
import csv
import json
import os
import sys

import numpy as np

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

RES = [0.5, 1.0, 1.5, 2.5]
SEVERITIES = ["mild", "mod-severe"]
ARMS = ["paretic", "nonparetic"]
BINS = np.array([0.15 * (j + 1) for j in range(24)])


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def real_groups(data_dir):
    """(severity, arm, resonance) -> (energies, mean normalized spectrum), from the CSVs."""
    rows = read_csv(os.path.join(data_dir, "stroke-energy-at-resonance.csv"))
    severity_of = {}
    energies = {}
    for r in rows:
        e = float(r["EResonance"])
        severity_of[r["Subject"]] = r["Severity"]
        if e <= 0:  # the lab's unscored trials
            continue
        key = (r["Severity"], r["Arm"], float(r["BallFreq"].rstrip("Hz")))
        energies.setdefault(key, []).append(e)
    spectra = {}
    for r in read_csv(os.path.join(data_dir, "stroke-spectra.csv")):
        cols = [c for c in r if c not in ("Subject", "FMA", "Arm", "Loading", "BallFreq")]
        freqs = np.array([float(c) for c in cols])
        amp = np.array([float(r[c]) for c in cols])
        keep = (freqs > 0.1) & (freqs < 3.7)
        a = amp[keep]
        a = a / np.sqrt(np.sum(a * a) * 0.15)
        key = (severity_of[r["Subject"]], r["Arm"], float(r["BallFreq"].rstrip("Hz")))
        spectra.setdefault(key, []).append(a)
    return energies, {k: np.mean(v, axis=0) for k, v in spectra.items()}


def peak_hz(a, f0):
    band = np.abs(BINS - f0) <= 0.6 + 1e-9
    idx = np.where(band)[0]
    return BINS[idx[np.argmax(a[idx])]]


def check(groups, data_dir):
    energies, spectra = real_groups(data_dir)
    worst = 0.0
    for g in groups:
        key = (g["severity"], g["arm"], g["resonance_hz"])
        re = np.array(energies[key])
        got = [g["real_median"], g["real_iqr"][0], g["real_iqr"][1]]
        want = [np.percentile(re, 50), np.percentile(re, 25), np.percentile(re, 75)]
        worst = max(worst, max(abs(a - b) for a, b in zip(got, want)))
        if g["real_spectrum"]:
            worst = max(worst, float(np.max(np.abs(np.array(g["real_spectrum"]) - spectra[key]))))
        se = np.array(g["sim_values"])
        worst = max(worst, abs(np.percentile(se, 50) - g["sim_median"]))
        if g["sim_spectrum"]:
            a, b = np.array(g["real_spectrum"]), np.array(g["sim_spectrum"])
            err = np.sum(np.abs(b - a)) / np.sum(a)
            worst = max(worst, abs(err - g["spectrum_error"]))
            worst = max(worst, abs(peak_hz(b, g["resonance_hz"]) - g["sim_peak_hz"]))
            worst = max(worst, abs(peak_hz(a, g["resonance_hz"]) - g["real_peak_hz"]))
    if worst > 1e-9:
        sys.exit(f"the report disagrees with numpy's recomputation by {worst:g}")
    return worst


def boxplots(groups, path, title):
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5), sharey=True)
    for i, sev in enumerate(SEVERITIES):
        for j, arm in enumerate(ARMS):
            ax = axes[i][j]
            rows = {g["resonance_hz"]: g for g in groups if g["severity"] == sev and g["arm"] == arm}
            data, pos, colors = [], [], []
            for k, f0 in enumerate(RES):
                if f0 not in rows:
                    continue
                data += [rows[f0]["real_values"], rows[f0]["sim_values"]]
                pos += [3 * k, 3 * k + 1]
                colors += ["#4c72b0", "#dd8452"]
            bp = ax.boxplot(data, positions=pos, widths=0.8, patch_artist=True, showfliers=True)
            for patch, c in zip(bp["boxes"], colors):
                patch.set_facecolor(c)
            ax.set_xticks([3 * k + 0.5 for k in range(len(RES))])
            ax.set_xticklabels([f"{f} Hz" for f in RES])
            ax.set_title(f"{sev}, {arm} arm")
            ax.set_ylabel("energy@resonance")
            ax.grid(axis="y", alpha=0.3)
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in ["#4c72b0", "#dd8452"]]
    fig.legend(handles, ["recorded", "simulated"], loc="upper right")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def spectra_plot(groups, path, title):
    fig, axes = plt.subplots(4, 4, figsize=(14, 11), sharex=True)
    for i, (sev, arm) in enumerate([(s, a) for s in SEVERITIES for a in ARMS]):
        for k, f0 in enumerate(RES):
            ax = axes[i][k]
            g = next(
                (g for g in groups if g["severity"] == sev and g["arm"] == arm and g["resonance_hz"] == f0),
                None,
            )
            if g is None or not g["real_spectrum"]:
                ax.set_visible(False)
                continue
            ax.plot(BINS, g["real_spectrum"], "o-", color="#4c72b0", ms=3, label="recorded")
            ax.plot(BINS, g["sim_spectrum"], "s--", color="#dd8452", ms=3, label="simulated")
            ax.axvline(f0, color="grey", lw=0.8, ls=":")
            ax.set_title(f"{sev} {arm}, {f0} Hz: err {100 * g['spectrum_error']:.0f} %", fontsize=9)
            if k == 0:
                ax.set_ylabel("normalized amplitude")
            if i == 3:
                ax.set_xlabel("Hz")
    axes[0][0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def bands(a, b, f0):
    """Where sim b's error against real a lies (percent of the real level, signed): bins more
    than a bin below f0, within a bin of it, within a bin of 3 f0, the rest above (as the Rust
    side's stats::spectrum_error_bands; recomputed here independently)."""
    d = (np.asarray(b) - np.asarray(a)) / np.sum(a) * 100
    peak = np.abs(BINS - f0) <= 0.15 + 1e-9
    harm = (np.abs(BINS - 3 * f0) <= 0.15 + 1e-9) & ~peak
    below = (BINS < f0) & ~peak
    above = ~(peak | harm | below)
    return {k: (float(np.sum(np.abs(d[m]))), float(np.sum(d[m])))
            for k, m in [("below", below), ("peak", peak), ("3f0", harm), ("above", above)]}


def width_table(groups, label):
    print(f"\n### Where the spectrum error lies: {label} (|sim - real| per band, % of the real level; signed in brackets)\n")
    print("| group | error | below f0 - 1 bin | f0 +- 1 bin | 3 f0 +- 1 bin | above (rest) | real / sim peak height |")
    print("|---|---|---|---|---|---|---|")
    for g in groups:
        if not g["sim_spectrum"]:
            continue
        a, b = np.array(g["real_spectrum"]), np.array(g["sim_spectrum"])
        bd = bands(a, b, g["resonance_hz"])
        cells = " | ".join(f"{bd[k][0]:.1f} ({bd[k][1]:+.1f})" for k in ["below", "peak", "3f0", "above"])
        print(f"| {g['severity']} {g['arm']} {g['resonance_hz']} Hz | {100 * g['spectrum_error']:.1f} % | {cells} | "
              f"{a.max():.2f} / {b.max():.2f} |")


def width_plot(groups, path, title):
    """Simulated minus recorded mean normalized spectrum per group, per resonance."""
    fig, axes = plt.subplots(1, 4, figsize=(16, 4.2), sharey=True)
    styles = {("mild", "paretic"): "-", ("mild", "nonparetic"): "--",
              ("mod-severe", "paretic"): "-.", ("mod-severe", "nonparetic"): ":"}
    for k, f0 in enumerate(RES):
        ax = axes[k]
        for g in groups:
            if g["resonance_hz"] != f0 or not g["sim_spectrum"]:
                continue
            d = np.array(g["sim_spectrum"]) - np.array(g["real_spectrum"])
            ax.plot(BINS, d, styles[(g["severity"], g["arm"])], marker="o", ms=2.5,
                    label=f"{g['severity']} {g['arm']}")
        ax.axhline(0, color="k", lw=0.6)
        ax.axvspan(f0 - 0.15, f0 + 0.15, color="grey", alpha=0.2)
        if 3 * f0 < 3.7:
            ax.axvspan(3 * f0 - 0.15, 3 * f0 + 0.15, color="green", alpha=0.12)
        ax.set_title(f"{f0} Hz bowl (grey: f0 +- 1 bin, green: 3 f0)", fontsize=9)
        ax.set_xlabel("Hz")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("simulated - recorded amplitude")
    axes[0].legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def table(rep, label):
    c = rep["comparison"]
    print(f"\n### {label}: {rep['population']} (seed {rep['seed']}, {rep['trials_per_condition']} trials per condition)\n")
    print("| group | real median | sim median | diff | real IQR | sim IQR | spectrum err | real peak | sim peak |")
    print("|---|---|---|---|---|---|---|---|---|")
    for g in c["groups"]:
        d = g["sim_median"] - g["real_median"]
        ok = "" if abs(d) <= 0.04 else " **miss**"
        serr = g["spectrum_error"]
        sok = "" if serr <= 0.10 else " **miss**"
        pk = "" if abs(g["sim_peak_hz"] - g["real_peak_hz"]) <= 0.15 + 1e-9 else " **miss**"
        print(
            f"| {g['severity']} {g['arm']} {g['resonance_hz']} Hz | {g['real_median']:.3f} | {g['sim_median']:.3f} | "
            f"{d:+.3f}{ok} | {g['real_iqr'][0]:.2f}-{g['real_iqr'][1]:.2f} | {g['sim_iqr'][0]:.2f}-{g['sim_iqr'][1]:.2f} | "
            f"{100 * serr:.1f} %{sok} | {g['real_peak_hz']:.2f} | {g['sim_peak_hz']:.2f}{pk} |"
        )
    print("\n| resonance | real haptic ratio | sim | err | real still/moving | sim | err |")
    print("|---|---|---|---|---|---|---|")
    for a in c["able"]:
        eh = a["sim_haptic_ratio"] / a["real_haptic_ratio"] - 1
        es = a["sim_still_ratio"] / a["real_still_ratio"] - 1
        print(
            f"| {a['resonance_hz']} Hz | {a['real_haptic_ratio']:.3f} | {a['sim_haptic_ratio']:.3f} | {100 * eh:+.0f} %"
            f"{'' if abs(eh) <= 0.2 else ' **miss**'} | {a['real_still_ratio']:.3f} | {a['sim_still_ratio']:.3f} | "
            f"{100 * es:+.0f} %{'' if abs(es) <= 0.2 else ' **miss**'} |"
        )
    print(
        f"\nmedians within 0.04: {rep['medians_within_0_04']}/{len(c['groups'])} (worst {rep['worst_median_error']:.3f}); "
        f"worst spectrum error {100 * rep['worst_spectrum_error']:.1f} %; peaks off by more than a bin: "
        f"{rep['peaks_off_by_more_than_a_bin']}; worst able-bodied ratio error {100 * rep['worst_able_ratio_error']:.1f} %"
    )


MEANING = {
    "visual_delay_s": "visual feedback delay, s (times the person's delay scale)",
    "prediction_fraction": "fraction of the feedback delay the internal model predicts away",
    "tempo_bias": "how far the settling rhythm's own rate sits below the bowl's resonance (fraction)",
    "lock_gain_hz": "how tightly the settling rhythm locks to the seen ball phase, Hz",
    "phase_diffusion_visual": "timing noise with visual timing, rad^2/s per Hz",
    "phase_diffusion_haptic": "timing noise with haptic timing, rad^2/s per Hz",
    "haptic_bandwidth_hz": "haptic timing cues are used up to this ball rhythm, Hz",
    "cap_loss_at_full_impairment": "fraction of the rhythm cap lost at UE-FMA 0 (bandwidth)",
    "cap_loss_exponent": "exponent of impairment in that loss (above 1: mild stroke nearly unaffected)",
    "load_impaired": "how much abduction loading lowers an impaired arm's cap",
    "nonparetic_share": "fraction of the paretic arm's impairment the nonparetic arm shares",
    "ball_damping_per_cycle": "fraction of the ball's energy the settling drive removes per cycle (strength)",
    "reach_frequency_hz": "natural frequency of target reaching, Hz",
    "noise_signal_fraction": "signal-dependent motor noise, fraction of the command",
    "noise_floor_n": "motor noise floor, N per axis",
    "settle_dwell_cycles": "ball periods the ball must look green before turning to the targets",
    "motor_cutoff_ratio": "motor output low-pass cutoff over the arm's rhythm cap (bandwidth)",
    "reach_smoothing_s": "time constant of the reach plan's lag toward a new target, s",
    "strength_spread": "v7: person-to-person spread of that strength (log sd of a per-person factor)",
    "push_harmonic": "v7: third harmonic of the settling push at slow ball rhythms, over its fundamental",
    "push_harmonic_corner_hz": "v7: ball rhythm at which that harmonic has fallen to half, Hz",
}


def read_params(path):
    """The [params] table of a population file (flat `name = value` lines)."""
    out, on = {}, False
    for line in open(path):
        line = line.strip()
        if line.startswith("["):
            on = line == "[params]"
        elif on and "=" in line and not line.startswith("#"):
            k, v = line.split("=", 1)
            out[k.strip()] = float(v)
    return out


def params_table(fitted, start):
    f, s = read_params(fitted), read_params(start)
    print("\n### Parameters\n")
    print("| parameter | hand-tuned | fitted | meaning |")
    print("|---|---|---|---|")
    for k, v in f.items():
        m = MEANING.get(k)
        mark = "" if m else " (not fitted)"
        print(f"| `{k}` | {s.get(k, float('nan')):.4g} | {v:.4g} | {m or ''}{mark} |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--compare", required=True, help="dyad simulate compare's JSON (the shipped population)")
    ap.add_argument("--before", help="the same for the hand-tuned constants")
    ap.add_argument("--folds", help="dyad simulate cross-validate's JSON")
    ap.add_argument("--params", help="the fitted population file")
    ap.add_argument("--start", help="the hand-tuned population file")
    ap.add_argument("--out", required=True)
    ap.add_argument("--width", action="store_true",
                    help="also plot simulated minus recorded spectra and print where the error lies")
    a = ap.parse_args()
    if a.params and a.start:
        params_table(a.params, a.start)
    os.makedirs(a.out, exist_ok=True)
    reps = [("fitted", json.load(open(a.compare)))]
    if a.before:
        reps.append(("hand-tuned", json.load(open(a.before))))
    for label, rep in reps:
        worst = check(rep["comparison"]["groups"], a.data)
        print(f"{label}: report agrees with numpy's recomputation (largest difference {worst:.1e})")
        stem = "" if label == "fitted" else "-handtuned"
        title = f"{label} population {rep['population']}, fresh seed {rep['seed']}"
        boxplots(rep["comparison"]["groups"], os.path.join(a.out, f"fidelity-boxplots{stem}.png"), title)
        spectra_plot(rep["comparison"]["groups"], os.path.join(a.out, f"fidelity-spectra{stem}.png"), title)
        table(rep, label)
        if a.width:
            width_plot(rep["comparison"]["groups"], os.path.join(a.out, f"fidelity-spectra-diff{stem}.png"), title)
            width_table(rep["comparison"]["groups"], label)
    if a.folds:
        f = json.load(open(a.folds))
        print("\n### Leave one person out\n")
        print("| left out | UE-FMA | error per group (arm x resonance) | median |")
        print("|---|---|---|---|")
        for fold in f["folds"]:
            errs = ", ".join(f"{e:.3f}" for e in fold["group_errors"])
            print(f"| {fold['subject']} | {fold['ue_fma']} | {errs} | {fold['median_error']:.3f} |")
        print(
            f"\nmedian of the folds' median errors {f['median_of_median_errors']:.3f}, "
            f"worst fold {f['worst_median_error']:.3f}"
        )


if __name__ == "__main__":
    main()
