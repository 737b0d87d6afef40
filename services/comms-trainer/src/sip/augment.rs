//! Augmentation as in thesis section 4.8.2: each preprocessed demo (smoothed, centred) is
//! distorted by one of (1) a time stretch about the window's centre, (2) an amplitude
//! scale or (3) a shift in time, each with added noise; the thesis made 1000 of them per
//! demo. For the rejection class, rests are distorted the same way, and command demos
//! displaced far from the centre teach the network that half a symbol at the window's edge
//! is not (yet) a command.

use super::preprocess::shift;
use super::{Example, REJECT, SipError, bail};
use crate::rng::Rng;

/// Ranges of the distortions (at the full rate, samples of the scaled signal).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ranges {
    /// Time stretch factor (a log-uniform draw in [1/max, max]).
    pub stretch: f32,
    /// Amplitude factor (log-uniform in [1/max, max]).
    pub amplitude: f32,
    /// Largest shift of a command (samples); symbols are centred, this covers what is
    /// left of their timing.
    pub shift: i64,
    /// A displaced command (rejection class) is shifted by this range of samples, either way.
    pub displaced: (i64, i64),
    /// Largest standard deviation of the added white noise.
    pub noise: f32,
}

impl Default for Ranges {
    fn default() -> Self {
        Ranges {
            stretch: 1.3,
            amplitude: 1.4,
            // 0.2 s either way for a command, and from 0.32 s on for "none": the narrow
            // band between them is where a symbol that is not yet centred in the streaming
            // window was taken for another one (with 0.12 and 0.55 s, 18 of 150 streamed
            // commands came out as the wrong one; docs/sip-and-puff.md).
            shift: 20,
            displaced: (32, 110),
            noise: 0.05,
        }
    }
}

/// `x` stretched in time by `f` about the centre (linear interpolation, zeros outside).
pub fn stretch(x: &[f32], f: f32) -> Vec<f32> {
    let n = x.len();
    let c = n as f32 / 2.0;
    (0..n)
        .map(|i| {
            let s = c + (i as f32 - c) / f;
            if s < 0.0 || s > (n - 1) as f32 {
                return 0.0;
            }
            let j = s.floor() as usize;
            let a = s - j as f32;
            if j + 1 < n {
                x[j] * (1.0 - a) + x[j + 1] * a
            } else {
                x[j]
            }
        })
        .collect()
}

fn log_uniform(rng: &mut Rng, max: f32) -> f32 {
    let l = max.ln();
    (l * (2.0 * rng.uniform() - 1.0)).exp()
}

/// One distortion of a preprocessed demo, chosen at random, with noise.
pub fn distort(x: &[f32], r: &Ranges, rng: &mut Rng) -> Vec<f32> {
    let mut y = match rng.below(3) {
        0 => stretch(x, log_uniform(rng, r.stretch)),
        1 => {
            let a = log_uniform(rng, r.amplitude);
            x.iter().map(|v| v * a).collect()
        }
        _ => shift(x, rng.below(2 * r.shift as usize + 1) as i64 - r.shift),
    };
    let sd = r.noise * rng.uniform();
    y.iter_mut().for_each(|v| *v += sd * rng.normal());
    y
}

/// A command demo displaced beyond the window's centre (labelled as no command), with noise.
pub fn displace(x: &[f32], r: &Ranges, rng: &mut Rng) -> Vec<f32> {
    let (lo, hi) = r.displaced;
    let s = lo + rng.below((hi - lo + 1) as usize) as i64;
    let s = if rng.below(2) == 0 { s } else { -s };
    let mut y = shift(x, s);
    let sd = r.noise * rng.uniform();
    y.iter_mut().for_each(|v| *v += sd * rng.normal());
    y
}

/// `per_demo` distortions of each preprocessed demo (its label kept), and `displaced`
/// displaced copies of each command demo labelled [`REJECT`]; the demos themselves are
/// kept too. Refuses no demos, `per_demo` = 0, or demos of different lengths.
pub fn augment(
    demos: &[Example],
    per_demo: usize,
    displaced: usize,
    r: &Ranges,
    rng: &mut Rng,
) -> Result<Vec<Example>, SipError> {
    if demos.is_empty() {
        bail!("demos: none given to augment");
    }
    if per_demo == 0 {
        bail!("augment = 0: each demo needs at least one distortion");
    }
    let n = demos[0].x.len();
    if let Some(i) = demos.iter().position(|d| d.x.len() != n || n == 0) {
        bail!(
            "demos[{i}]: {} samples, but demos[0] has {n}",
            demos[i].x.len()
        );
    }
    let mut out = Vec::with_capacity(demos.len() * (per_demo + displaced + 1));
    for d in demos {
        out.push(d.clone());
        for _ in 0..per_demo {
            out.push(Example {
                x: distort(&d.x, r, rng),
                label: d.label,
            });
        }
        if d.label != REJECT {
            for _ in 0..displaced {
                out.push(Example {
                    x: displace(&d.x, r, rng),
                    label: REJECT,
                });
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sip::WINDOW;

    fn pulse() -> Vec<f32> {
        let mut x = vec![0.0f32; WINDOW];
        x[90..110].iter_mut().for_each(|v| *v = 1.0);
        x
    }

    #[test]
    fn stretch_about_the_centre() {
        let x = pulse();
        assert_eq!(stretch(&x, 1.0), x);
        let y = stretch(&x, 2.0);
        // The 20-sample pulse becomes about 40 samples, still centred.
        let on: Vec<usize> = (0..WINDOW).filter(|&i| y[i] > 0.5).collect();
        assert!(on.len() >= 38 && on.len() <= 42, "{}", on.len());
        assert!((on[0] as i64 - 80).abs() <= 1 && (*on.last().unwrap() as i64 - 119).abs() <= 1);
    }

    #[test]
    fn augmentation_keeps_lengths_and_labels() {
        let demos = vec![
            Example {
                x: pulse(),
                label: 2,
            },
            Example {
                x: vec![0.0; WINDOW],
                label: REJECT,
            },
        ];
        let mut rng = Rng::new(1);
        let r = Ranges::default();
        let out = augment(&demos, 30, 4, &r, &mut rng).unwrap();
        assert_eq!(out.len(), 2 * 31 + 4);
        assert!(out.iter().all(|e| e.x.len() == WINDOW));
        assert_eq!(out.iter().filter(|e| e.label == 2).count(), 31);
        assert_eq!(out.iter().filter(|e| e.label == REJECT).count(), 35);
        // Distortions differ from the demo and from each other; a displaced command has
        // its pulse away from the centre.
        let twos: Vec<&Example> = out.iter().filter(|e| e.label == 2).collect();
        assert!(twos[1..].iter().all(|e| e.x != demos[0].x));
        assert_ne!(twos[1].x, twos[2].x);
        for e in &out[31..35] {
            assert!(
                e.x[85..115].iter().all(|v| v.abs() < 0.4),
                "{:?}",
                &e.x[85..115]
            );
        }
    }

    #[test]
    fn augmentation_refuses_bad_input() {
        let mut rng = Rng::new(1);
        let r = Ranges::default();
        let e = augment(&[], 10, 0, &r, &mut rng).unwrap_err();
        assert!(e.0.contains("none given"), "{e}");
        let d = [Example {
            x: pulse(),
            label: 0,
        }];
        assert!(
            augment(&d, 0, 0, &r, &mut rng)
                .unwrap_err()
                .0
                .contains("augment = 0")
        );
    }
}
