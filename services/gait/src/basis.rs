//! Basis functions Ψ(x) that lift a state into the space where the Koopman operator acts
//! (thesis section 6.2.2). Every basis starts with the constant 1 and the state itself;
//! `quadratic`, `cubic` and `trig` add elementwise terms of each (scaled) channel, and may be
//! combined (`quadratic+trig`). Elementwise terms keep N linear in the channel count
//! (12 channels, quadratic: N = 25), so a window of a few tenths of a second at 100 Hz still
//! has more samples than basis functions.

use dyad_kit::Error;

/// Which families of terms a basis holds, beyond the constant and the linear terms.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Basis {
    /// x_i^2 for each channel.
    pub quadratic: bool,
    /// x_i^3 for each channel.
    pub cubic: bool,
    /// sin(x_i) and cos(x_i) for each channel (the scaled channel, so one unit is one
    /// standard deviation).
    pub trig: bool,
}

impl Basis {
    /// Only the constant and linear terms (plain DMD with an affine term).
    pub const LINEAR: Basis = Basis {
        quadratic: false,
        cubic: false,
        trig: false,
    };

    /// Parses `linear`, `quadratic`, `cubic`, `trig` or a `+`-joined combination
    /// (`quadratic+trig`, `cubic+trig`, ...). Order and repeats do not matter.
    pub fn parse(name: &str) -> Result<Basis, Error> {
        let mut b = Basis::LINEAR;
        if name.trim().is_empty() {
            return Err(Error::invalid(
                "basis",
                "\"\"",
                "expected linear, quadratic, cubic, trig or a combination such as quadratic+trig",
            ));
        }
        for part in name.split('+') {
            match part.trim().to_ascii_lowercase().as_str() {
                "linear" => {}
                "quadratic" => b.quadratic = true,
                "cubic" => b.cubic = true,
                "trig" | "trigonometric" => b.trig = true,
                _ => {
                    return Err(Error::invalid(
                        "basis",
                        format!("{name:?}"),
                        "expected linear, quadratic, cubic, trig or a combination such as quadratic+trig",
                    ));
                }
            }
        }
        Ok(b)
    }

    /// The canonical name (`linear`, `quadratic+trig`, ...), which `parse` reads back.
    pub fn name(&self) -> String {
        let mut parts = Vec::new();
        if self.quadratic {
            parts.push("quadratic");
        }
        if self.cubic {
            parts.push("cubic");
        }
        if self.trig {
            parts.push("trig");
        }
        if parts.is_empty() {
            "linear".to_string()
        } else {
            parts.join("+")
        }
    }

    /// Number of basis functions N for `channels` inputs (the constant included).
    pub fn len(&self, channels: usize) -> usize {
        let per =
            1 + usize::from(self.quadratic) + usize::from(self.cubic) + 2 * usize::from(self.trig);
        1 + per * channels
    }

    /// Writes Ψ(x) into `out` (length `self.len(x.len())`): 1, x, then each family in the
    /// order quadratic, cubic, trig (sin then cos).
    pub fn lift_into(&self, x: &[f64], out: &mut [f64]) {
        let n = x.len();
        out[0] = 1.0;
        out[1..=n].copy_from_slice(x);
        let mut at = 1 + n;
        if self.quadratic {
            for (o, v) in out[at..at + n].iter_mut().zip(x) {
                *o = v * v;
            }
            at += n;
        }
        if self.cubic {
            for (o, v) in out[at..at + n].iter_mut().zip(x) {
                *o = v * v * v;
            }
            at += n;
        }
        if self.trig {
            for (i, v) in x.iter().enumerate() {
                let (s, c) = v.sin_cos();
                out[at + i] = s;
                out[at + n + i] = c;
            }
        }
    }

    /// Ψ(x) as a new vector.
    pub fn lift(&self, x: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; self.len(x.len())];
        self.lift_into(x, &mut out);
        out
    }
}

/// Per-channel affine scaling to zero mean and unit standard deviation (the "input scaling"
/// of the pipeline): operators of channels in radians and in amperes become comparable, and
/// the polynomial terms stay of order one.
#[derive(Debug, Clone, PartialEq)]
pub struct Scaler {
    /// Mean of each channel.
    pub mean: Vec<f64>,
    /// Standard deviation of each channel (1 for a constant channel, so it maps to 0).
    pub scale: Vec<f64>,
}

impl Scaler {
    /// Fits the scaling to `channels` (one slice per channel, all of equal length > 0).
    pub fn fit(channels: &[Vec<f64>]) -> Scaler {
        Scaler::fit_paired(channels, None)
    }

    /// As [`Scaler::fit`], but channel `i` and channel `partner[i]` (the same quantity on the
    /// other leg) share one mean and one standard deviation, those of their samples pooled;
    /// a channel that is its own partner is scaled alone. `partner` must be an involution on
    /// the channel indices.
    pub fn fit_paired(channels: &[Vec<f64>], partner: Option<&[usize]>) -> Scaler {
        let mut mean = vec![0.0; channels.len()];
        let mut scale = vec![1.0; channels.len()];
        for i in 0..channels.len() {
            let p = partner.map_or(i, |m| m[i]);
            if p < i {
                continue; // done with its partner
            }
            let group: &[usize] = if p == i { &[i] } else { &[i, p] };
            let n = group
                .iter()
                .map(|&c| channels[c].len())
                .sum::<usize>()
                .max(1) as f64;
            let m = group
                .iter()
                .map(|&c| channels[c].iter().sum::<f64>())
                .sum::<f64>()
                / n;
            let var = group
                .iter()
                .map(|&c| channels[c].iter().map(|v| (v - m) * (v - m)).sum::<f64>())
                .sum::<f64>()
                / n;
            let sd = var.sqrt();
            // A constant channel carries no dynamics; scale 1 keeps it finite (all zeros).
            let sd = if sd > 1e-12 * (1.0 + m.abs()) {
                sd
            } else {
                1.0
            };
            for &c in group {
                mean[c] = m;
                scale[c] = sd;
            }
        }
        Scaler { mean, scale }
    }

    /// Scales one sample in place.
    pub fn apply(&self, x: &mut [f64]) {
        for ((v, m), s) in x.iter_mut().zip(&self.mean).zip(&self.scale) {
            *v = (*v - m) / s;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_sizes() {
        for name in [
            "linear",
            "quadratic",
            "cubic",
            "trig",
            "quadratic+trig",
            "quadratic+cubic+trig",
        ] {
            let b = Basis::parse(name).unwrap();
            assert_eq!(b.name(), name);
            let x: Vec<f64> = (0..12).map(|i| i as f64 * 0.1).collect();
            assert_eq!(b.lift(&x).len(), b.len(12));
        }
        assert_eq!(Basis::parse("quadratic").unwrap().len(12), 25);
        assert_eq!(
            Basis::parse("trig+quadratic").unwrap().name(),
            "quadratic+trig"
        );
        let e = Basis::parse("spline").unwrap_err();
        assert!(e.to_string().contains("basis = \"spline\""), "{e}");
    }

    #[test]
    fn lift_terms() {
        let b = Basis::parse("quadratic+cubic+trig").unwrap();
        let psi = b.lift(&[2.0, -1.0]);
        let want = [
            1.0,
            2.0,
            -1.0,
            4.0,
            1.0,
            8.0,
            -1.0,
            2f64.sin(),
            (-1f64).sin(),
            2f64.cos(),
            (-1f64).cos(),
        ];
        assert_eq!(psi, want);
    }

    #[test]
    fn scaler_standardizes() {
        let s = Scaler::fit(&[vec![1.0, 3.0], vec![5.0, 5.0]]);
        let mut x = [3.0, 5.0];
        s.apply(&mut x);
        assert_eq!(x, [1.0, 0.0]);
        // Paired: channels 0 and 1 pooled (mean 3.5, sd of [1, 3, 5, 5]), channel 2 alone.
        let p = Scaler::fit_paired(
            &[vec![1.0, 3.0], vec![5.0, 5.0], vec![2.0, 6.0]],
            Some(&[1, 0, 2]),
        );
        let sd = ((2.5f64.powi(2) + 0.5f64.powi(2) + 2.0 * 1.5f64.powi(2)) / 4.0).sqrt();
        assert_eq!(p.mean, vec![3.5, 3.5, 4.0]);
        assert!((p.scale[0] - sd).abs() < 1e-12 && p.scale[1] == p.scale[0]);
        assert_eq!(p.scale[2], 2.0);
    }
}
