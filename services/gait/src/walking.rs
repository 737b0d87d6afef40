//! A walking-data generator: the 12 channels of the thesis's exoskeleton recordings (section
//! 6.4.1: left and right knee and hip angles, angular velocities and motor currents) at any
//! rate, and heel and toe pressure as ground truth.
//!
//! Joint angles follow normative sagittal curves (knee: loading-response flexion ~18°,
//! swing peak ~62° at 73 % of the cycle; hip: ~28° flexion at heel strike, ~8° extension
//! before toe-off), given as periodic splines through key points of the cycle, which starts
//! at heel strike; toe-off is at the stance fraction (62 % in normal gait). Each stride has
//! its own duration and amplitude (stride-to-stride variability), the cadence drifts slowly
//! (speed changes), the knee rings briefly at heel strike (impact), and the motor currents
//! of an unpowered, backdrivable exoskeleton carry the joint's viscous drag plus, in stance
//! only, the gravity load (ramped in over 60 ms after heel strike and out over 80 ms before
//! toe-off), so the dynamics switch around heel strike and toe-off as in a walker.
//! Variants: hemiparetic (paretic left leg with shorter stance, reduced knee flexion and a
//! late step) and stiff knee (both knees flex little in swing).

use dyad_kit::Error;

use crate::ncd::Series;
use crate::rng::Rng;

/// Which gait to generate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GaitKind {
    /// Healthy, symmetric walking.
    Normal,
    /// Hemiparetic: left (paretic) stance 55 % of the cycle, right 68 %, left knee swing
    /// flexion at 55 %, left heel strike at 56 % of the right stride.
    Hemiparetic,
    /// Stiff-knee gait: swing knee flexion at half the normative value on both sides.
    StiffKnee,
}

impl GaitKind {
    /// Parses `normal`, `hemiparetic` or `stiff-knee`.
    pub fn parse(s: &str) -> Result<GaitKind, Error> {
        match s {
            "normal" | "" => Ok(GaitKind::Normal),
            "hemiparetic" => Ok(GaitKind::Hemiparetic),
            "stiff-knee" => Ok(GaitKind::StiffKnee),
            _ => Err(Error::invalid(
                "gait",
                format!("{s:?}"),
                "expected normal, hemiparetic or stiff-knee",
            )),
        }
    }

    /// The name `parse` reads.
    pub fn name(&self) -> &'static str {
        match self {
            GaitKind::Normal => "normal",
            GaitKind::Hemiparetic => "hemiparetic",
            GaitKind::StiffKnee => "stiff-knee",
        }
    }
}

/// Generator settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WalkingParams {
    /// Sampling rate (Hz), in [20, 5000].
    pub rate_hz: f64,
    /// Length of the recording (s), in (0, 600].
    pub duration_s: f64,
    /// Mean stride (heel strike to heel strike of the same leg) duration (s).
    pub stride_s: f64,
    /// Coefficient of variation of stride duration and amplitude.
    pub variability: f64,
    /// Relative amplitude of the slow cadence drift (speed changes), period 12 s.
    pub speed_change: f64,
    /// Noise scale (1 = 0.3° on angles, 3°/s on velocities, 0.02 A on currents).
    pub noise: f64,
    /// The gait.
    pub kind: GaitKind,
    /// Seed.
    pub seed: u64,
}

impl Default for WalkingParams {
    fn default() -> Self {
        WalkingParams {
            rate_hz: 500.0,
            duration_s: 30.0,
            stride_s: 1.1,
            variability: 0.03,
            speed_change: 0.08,
            noise: 1.0,
            kind: GaitKind::Normal,
            seed: 1,
        }
    }
}

/// Generated walking data.
#[derive(Debug, Clone, PartialEq)]
pub struct Walking {
    /// The 12 kinematic channels (rad, rad/s, A).
    pub series: Series,
    /// Heel pressure, left then right (normalized, 1 = full contact).
    pub heel: [Vec<f64>; 2],
    /// Toe pressure, left then right.
    pub toe: [Vec<f64>; 2],
}

/// The channel names, in order.
pub const CHANNELS: [&str; 12] = [
    "knee_angle_l",
    "knee_angle_r",
    "knee_velocity_l",
    "knee_velocity_r",
    "hip_angle_l",
    "hip_angle_r",
    "hip_velocity_l",
    "hip_velocity_r",
    "knee_current_l",
    "knee_current_r",
    "hip_current_l",
    "hip_current_r",
];

/// Normative toe-off at 62 % of the cycle; the key points below are given on that cycle and
/// time-warped to another stance fraction.
const NORMAL_STANCE: f64 = 0.62;
/// Knee flexion (deg) at cycle fractions.
const KNEE: [(f64, f64); 7] = [
    (0.0, 4.0),
    (0.15, 18.0),
    (0.40, 4.0),
    (0.62, 38.0),
    (0.73, 62.0),
    (0.87, 28.0),
    (0.97, 3.0),
];
/// Hip flexion (deg) at cycle fractions.
const HIP: [(f64, f64); 6] = [
    (0.0, 28.0),
    (0.15, 24.0),
    (0.50, -8.0),
    (0.62, 0.0),
    (0.85, 31.0),
    (0.95, 29.0),
];

/// Periodic Catmull-Rom interpolation of key points on [0, 1).
fn periodic_spline(keys: &[(f64, f64)], p: f64) -> f64 {
    let n = keys.len();
    let p = p.rem_euclid(1.0);
    let mut i = n - 1;
    for (k, key) in keys.iter().enumerate() {
        if key.0 <= p {
            i = k;
        }
    }
    let at = |k: isize| -> (f64, f64) {
        let m = n as isize;
        let wraps = k.div_euclid(m) as f64;
        let (x, y) = keys[k.rem_euclid(m) as usize];
        (x + wraps, y)
    };
    let i = i as isize;
    let (x0, y0) = at(i - 1);
    let (x1, y1) = at(i);
    let (x2, y2) = at(i + 1);
    let (x3, y3) = at(i + 2);
    let h = x2 - x1;
    let t = ((p - x1) / h).clamp(0.0, 1.0);
    // Tangents scaled to the (non-uniform) key spacing.
    let m1 = (y2 - y0) / (x2 - x0) * h;
    let m2 = (y3 - y1) / (x3 - x1) * h;
    let t2 = t * t;
    let t3 = t2 * t;
    (2.0 * t3 - 3.0 * t2 + 1.0) * y1
        + (t3 - 2.0 * t2 + t) * m1
        + (-2.0 * t3 + 3.0 * t2) * y2
        + (t3 - t2) * m2
}

/// Maps a leg's own cycle fraction onto the normative one, so toe-off at `stance` lands on
/// the normative 62 %.
fn warp(p: f64, stance: f64) -> f64 {
    if p < stance {
        p / stance * NORMAL_STANCE
    } else {
        NORMAL_STANCE + (p - stance) / (1.0 - stance) * (1.0 - NORMAL_STANCE)
    }
}

/// One leg's shape.
#[derive(Debug, Clone, Copy)]
struct Leg {
    stance: f64,
    knee_swing_scale: f64,
    /// Where this leg's heel strike falls in the right leg's stride.
    offset: f64,
}

/// A smooth 0 → 1 step of half-width `w` centred on 0 (raised cosine).
fn ramp(t: f64, w: f64) -> f64 {
    if t <= -w {
        0.0
    } else if t >= w {
        1.0
    } else {
        0.5 - 0.5 * (std::f64::consts::PI * (t + w) / (2.0 * w)).cos()
    }
}

/// Generates walking data.
pub fn generate(p: &WalkingParams) -> Result<Walking, Error> {
    if !(p.rate_hz.is_finite() && (20.0..=5000.0).contains(&p.rate_hz)) {
        return Err(Error::invalid(
            "sample_rate_hz",
            p.rate_hz,
            "must be in [20, 5000]",
        ));
    }
    if !(p.duration_s.is_finite() && p.duration_s > 0.0 && p.duration_s <= 600.0) {
        return Err(Error::invalid(
            "duration_s",
            p.duration_s,
            "must be in (0, 600]",
        ));
    }
    if !(p.stride_s.is_finite() && (0.5..=3.0).contains(&p.stride_s)) {
        return Err(Error::invalid(
            "stride_s",
            p.stride_s,
            "must be in [0.5, 3]",
        ));
    }
    for (name, v, max) in [
        ("variability", p.variability, 0.2),
        ("speed_change", p.speed_change, 0.3),
        ("noise", p.noise, 10.0),
    ] {
        if !(v.is_finite() && (0.0..=max).contains(&v)) {
            return Err(Error::invalid(name, v, &format!("must be in [0, {max}]")));
        }
    }
    let legs = match p.kind {
        GaitKind::Normal => [
            Leg {
                stance: 0.62,
                knee_swing_scale: 1.0,
                offset: 0.5,
            },
            Leg {
                stance: 0.62,
                knee_swing_scale: 1.0,
                offset: 0.0,
            },
        ],
        GaitKind::Hemiparetic => [
            Leg {
                stance: 0.55,
                knee_swing_scale: 0.55,
                offset: 0.56,
            },
            Leg {
                stance: 0.68,
                knee_swing_scale: 1.0,
                offset: 0.0,
            },
        ],
        GaitKind::StiffKnee => [
            Leg {
                stance: 0.62,
                knee_swing_scale: 0.5,
                offset: 0.5,
            },
            Leg {
                stance: 0.62,
                knee_swing_scale: 0.5,
                offset: 0.0,
            },
        ],
    };
    let n = (p.duration_s * p.rate_hz).round() as usize;
    let dt = 1.0 / p.rate_hz;
    let mut rng = Rng::new(p.seed);
    // Right-leg stride boundaries, with a stride before t = 0 so both legs are mid-cycle.
    let mut strides = vec![-p.stride_s];
    let mut amp: Vec<[f64; 4]> = Vec::new();
    let mut t = 0.0;
    while t <= p.duration_s + 3.0 * p.stride_s {
        strides.push(t);
        let drift = 1.0 + p.speed_change * (std::f64::consts::TAU * t / 12.0).sin();
        let jitter = (1.0 + p.variability * rng.normal()).clamp(0.7, 1.3);
        t += p.stride_s * drift * jitter;
        amp.push(std::array::from_fn(|_| {
            (1.0 + p.variability * 1.5 * rng.normal()).clamp(0.7, 1.3)
        }));
    }
    amp.push([1.0; 4]);
    let deg = std::f64::consts::PI / 180.0;
    // Clean angles first (velocities are their exact time derivatives, by central differences
    // on a fine step), then the currents from the clean signals, then noise.
    let angle = |leg: usize, time: f64| -> (f64, f64, f64, f64) {
        // (knee rad, hip rad, in stance, time since this leg's heel strike)
        let k = strides.partition_point(|&s| s <= time).saturating_sub(1);
        let (s0, s1) = (strides[k], strides[(k + 1).min(strides.len() - 1)]);
        let len = (s1 - s0).max(1e-9);
        let pr = (time - s0) / len;
        let l = legs[leg];
        let pl = (pr - l.offset).rem_euclid(1.0);
        // Which stride this leg's cycle belongs to (for its amplitudes).
        let ks = if pr < l.offset {
            k.saturating_sub(1)
        } else {
            k
        };
        let a = amp[ks.min(amp.len() - 1)];
        let q = warp(pl, l.stance);
        let mut knee = periodic_spline(&KNEE, q);
        if q > 0.45 {
            // Swing flexion scales above the stance baseline (4°), blended from 45 % of the
            // cycle so the curve stays smooth.
            let blend = ramp(q - 0.5, 0.05);
            knee = 4.0 + (knee - 4.0) * (1.0 + (l.knee_swing_scale * a[leg * 2] - 1.0) * blend);
        } else {
            knee *= a[leg * 2];
        }
        let hip = periodic_spline(&HIP, q) * a[leg * 2 + 1];
        let since = pl * len;
        // Impact at heel strike: the knee rings at 25 Hz, decaying in 15 ms.
        let ring = 0.6 * (-since / 0.015).exp() * (std::f64::consts::TAU * 25.0 * since).sin();
        // Body weight comes onto the leg over the 60 ms after heel strike (loading response)
        // and leaves it over the 80 ms before toe-off (pre-swing), as ground reaction force
        // does; 0 in swing.
        let until_toe_off = (l.stance - pl) * len;
        let smooth = |x: f64| {
            let x = x.clamp(0.0, 1.0);
            x * x * (3.0 - 2.0 * x)
        };
        let load = if pl < l.stance {
            smooth(since / 0.06).min(smooth(until_toe_off / 0.08))
        } else {
            0.0
        };
        (knee * deg + ring * deg, hip * deg, load, since)
    };
    let mut ch: Vec<Vec<f64>> = (0..12).map(|_| Vec::with_capacity(n)).collect();
    let mut heel = [Vec::with_capacity(n), Vec::with_capacity(n)];
    let mut toe = [Vec::with_capacity(n), Vec::with_capacity(n)];
    let h = 1e-4;
    for i in 0..n {
        // The recording starts 0.3 strides in, so it does not open on an event.
        let time = i as f64 * dt + 0.3 * p.stride_s;
        for leg in 0..2 {
            let (knee, hip, load, _) = angle(leg, time);
            let (kp, hp, _, _) = angle(leg, time + h);
            let (km, hm, _, _) = angle(leg, time - h);
            let kv = (kp - km) / (2.0 * h);
            let hv = (hp - hm) / (2.0 * h);
            // Backdriven motors: viscous drag always; the gravity load through the joint in
            // stance.
            let kc = 0.08 * kv + load * 1.2 * knee;
            let hc = 0.06 * hv - load * 0.9 * hip;
            ch[leg].push(knee + p.noise * 0.3 * deg * rng.normal());
            ch[2 + leg].push(kv + p.noise * 3.0 * deg * rng.normal());
            ch[4 + leg].push(hip + p.noise * 0.3 * deg * rng.normal());
            ch[6 + leg].push(hv + p.noise * 3.0 * deg * rng.normal());
            ch[8 + leg].push(kc + p.noise * 0.02 * rng.normal());
            ch[10 + leg].push(hc + p.noise * 0.02 * rng.normal());
            // Pressure: heel on from heel strike to heel-off (40 % of the normative cycle,
            // warped), toe on from foot-flat (8 %) to toe-off; 10 ms ramps centred on the
            // events, so the 0.5 threshold crosses exactly at them.
            let pr_leg = {
                let k = strides.partition_point(|&s| s <= time).saturating_sub(1);
                let (s0, s1) = (strides[k], strides[(k + 1).min(strides.len() - 1)]);
                let len = (s1 - s0).max(1e-9);
                (((time - s0) / len - legs[leg].offset).rem_euclid(1.0), len)
            };
            let (pl, len) = pr_leg;
            let st = legs[leg].stance;
            let heel_off = 0.40 / NORMAL_STANCE * st;
            let flat = 0.08;
            let tau = |x: f64| x * len; // cycle fraction to seconds
            // Distance (s) to each event, taking the nearest cycle boundary for heel strike.
            let since_hs = tau(pl);
            let until_hs = tau(1.0 - pl);
            // This cycle's contact, or the next heel strike's ramp already rising before it.
            let heel_p = ramp(since_hs, 0.01)
                .min(1.0 - ramp(tau(pl - heel_off), 0.01))
                .max(ramp(-until_hs, 0.01));
            let toe_p = ramp(tau(pl - flat), 0.01).min(1.0 - ramp(tau(pl - st), 0.01));
            heel[leg].push((heel_p + p.noise * 0.01 * rng.normal()).max(0.0));
            toe[leg].push((toe_p + p.noise * 0.01 * rng.normal()).max(0.0));
        }
    }
    Ok(Walking {
        series: Series {
            rate_hz: p.rate_hz,
            names: CHANNELS.iter().map(|s| s.to_string()).collect(),
            channels: ch,
        },
        heel,
        toe,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::events;

    #[test]
    fn spline_hits_its_keys_and_is_periodic() {
        for (x, y) in KNEE {
            assert!((periodic_spline(&KNEE, x) - y).abs() < 1e-9);
        }
        assert!((periodic_spline(&HIP, 0.999999) - periodic_spline(&HIP, 0.0)).abs() < 1e-3);
    }

    #[test]
    fn events_come_once_per_stride_at_the_stance_fraction() {
        let w = generate(&WalkingParams {
            duration_s: 20.0,
            ..WalkingParams::default()
        })
        .unwrap();
        assert_eq!(w.series.channels.len(), 12);
        assert_eq!(w.series.len(), 10_000);
        let ev = events::detect(&w.heel, &w.toe, 0.5);
        for side in [events::Side::Left, events::Side::Right] {
            let hs: Vec<usize> = ev
                .iter()
                .filter(|e| e.side == side && e.kind == events::Kind::HeelStrike)
                .map(|e| e.index)
                .collect();
            let to: Vec<usize> = ev
                .iter()
                .filter(|e| e.side == side && e.kind == events::Kind::ToeOff)
                .map(|e| e.index)
                .collect();
            // ~1.1 s strides over 20 s.
            assert!(
                (16..=20).contains(&hs.len()),
                "{side:?}: {} heel strikes",
                hs.len()
            );
            assert!(to.len().abs_diff(hs.len()) <= 1);
            // Toe-off 55-70 % of the way from one heel strike to the next.
            for pair in hs.windows(2) {
                let t = to
                    .iter()
                    .find(|&&t| t > pair[0] && t < pair[1])
                    .copied()
                    .unwrap();
                let f = (t - pair[0]) as f64 / (pair[1] - pair[0]) as f64;
                assert!((0.55..0.70).contains(&f), "{f}");
            }
        }
        assert!(
            generate(&WalkingParams {
                rate_hz: 0.0,
                ..WalkingParams::default()
            })
            .is_err()
        );
    }
}
