//! Task definitions from labelled demonstrations (thesis eq. 5.3, SPEC section 5).
//!
//! Positive demonstrations combine with weights proportional to `weight * duration`, summing
//! to 1, into `P_k`; negative ones likewise into `N_k`; the definition is
//! `phi_k = (P_k - beta N_k) / (1 - beta)`, which keeps unit mass because `P_0 = N_0`. With no
//! positive demonstration `P_k` is the uniform density's (the thesis's "uniform distribution
//! introduced into the demonstration set"); with no negative one, `phi_k = P_k`.

use dyad_kit::{Error, Result};

use crate::basis::Basis;

/// The default weight of the negative demonstrations.
pub const DEFAULT_BETA: f64 = 0.5;

/// Whether a demonstration shows what to do or what not to do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Label {
    Positive,
    Negative,
}

impl Label {
    pub fn name(self) -> &'static str {
        match self {
            Label::Positive => "positive",
            Label::Negative => "negative",
        }
    }

    pub fn from_name(s: &str) -> Option<Label> {
        match s {
            "positive" => Some(Label::Positive),
            "negative" => Some(Label::Negative),
            _ => None,
        }
    }
}

/// What a definition needs of one demonstration.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    pub label: Label,
    /// A relative weight (> 0); 1 for every demonstration in the thesis.
    pub weight: f64,
    /// Seconds.
    pub duration: f64,
    /// `c_k` in basis order.
    pub coefficients: Vec<f64>,
}

/// Which demonstrations a definition was built from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    PosOnly,
    NegOnly,
    PosNeg,
}

impl Kind {
    pub fn name(self) -> &'static str {
        match self {
            Kind::PosOnly => "posonly",
            Kind::NegOnly => "negonly",
            Kind::PosNeg => "posneg",
        }
    }
}

/// Combines demonstrations into `phi_k`.
pub fn combine(basis: &Basis, demos: &[Summary], beta: f64) -> Result<(Vec<f64>, Kind)> {
    if !(0.0..1.0).contains(&beta) {
        return Err(Error::invalid("beta", beta, "must be in [0, 1)"));
    }
    for (i, d) in demos.iter().enumerate() {
        if d.coefficients.len() != basis.len() {
            return Err(Error::invalid(
                &format!("demonstrations[{i}].coefficients"),
                d.coefficients.len(),
                &format!("the basis has {} coefficients", basis.len()),
            ));
        }
        if !(d.weight > 0.0 && d.weight.is_finite()) {
            return Err(Error::invalid(
                &format!("demonstrations[{i}].weight"),
                d.weight,
                "must be finite and > 0",
            ));
        }
        if !(d.duration > 0.0 && d.duration.is_finite()) {
            return Err(Error::invalid(
                &format!("demonstrations[{i}].duration"),
                d.duration,
                "must be finite and > 0",
            ));
        }
    }
    let average = |label: Label| -> Option<Vec<f64>> {
        let total: f64 = demos
            .iter()
            .filter(|d| d.label == label)
            .map(|d| d.weight * d.duration)
            .sum();
        if total <= 0.0 {
            return None;
        }
        let mut acc = vec![0.0; basis.len()];
        for d in demos.iter().filter(|d| d.label == label) {
            let w = d.weight * d.duration / total;
            for (a, c) in acc.iter_mut().zip(&d.coefficients) {
                *a += w * c;
            }
        }
        Some(acc)
    };
    let p = average(Label::Positive);
    let n = average(Label::Negative);
    let kind = match (&p, &n) {
        (Some(_), None) => Kind::PosOnly,
        (None, Some(_)) => Kind::NegOnly,
        (Some(_), Some(_)) => Kind::PosNeg,
        (None, None) => {
            return Err(Error::invalid(
                "demonstrations",
                0,
                "a definition needs at least one demonstration",
            ));
        }
    };
    let p = p.unwrap_or_else(|| basis.uniform());
    let phi = match n {
        None => p,
        Some(n) => p
            .iter()
            .zip(&n)
            .map(|(p, n)| (p - beta * n) / (1.0 - beta))
            .collect(),
    };
    Ok((phi, kind))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::basis::Domain;

    fn summary(label: Label, duration: f64, c: Vec<f64>) -> Summary {
        Summary {
            label,
            weight: 1.0,
            duration,
            coefficients: c,
        }
    }

    #[test]
    fn rule_of_spec_section_5() {
        let b = Basis::new(Domain::boxed(&[(0.0, 1.0)]).unwrap(), 1).unwrap();
        // P = (1*[1, 0.2] + 3*[1, 0.6]) / 4 = [1, 0.5]; N = [1, -0.4]; beta 0.5.
        let demos = [
            summary(Label::Positive, 1.0, vec![1.0, 0.2]),
            summary(Label::Positive, 3.0, vec![1.0, 0.6]),
            summary(Label::Negative, 2.0, vec![1.0, -0.4]),
        ];
        let (phi, kind) = combine(&b, &demos, 0.5).unwrap();
        assert_eq!(kind, Kind::PosNeg);
        assert!((phi[0] - 1.0).abs() < 1e-15, "unit mass kept");
        assert!((phi[1] - (0.5 + 0.2) / 0.5).abs() < 1e-12);
        let (phi, kind) = combine(&b, &demos[2..], 0.5).unwrap();
        assert_eq!(kind, Kind::NegOnly);
        // P is uniform [1, 0]: phi = [(1 - 0.5) / 0.5, (0 + 0.5 * 0.4) / 0.5] = [1, 0.4].
        assert!((phi[0] - 1.0).abs() < 1e-15 && (phi[1] - 0.4).abs() < 1e-15);
    }

    #[test]
    fn bad_inputs_are_refused() {
        let b = Basis::new(Domain::boxed(&[(0.0, 1.0)]).unwrap(), 1).unwrap();
        assert!(combine(&b, &[], 0.5).is_err());
        let d = [summary(Label::Positive, 1.0, vec![1.0, 0.0])];
        assert!(
            combine(&b, &d, 1.0)
                .unwrap_err()
                .to_string()
                .starts_with("beta = 1")
        );
        let d = [summary(Label::Positive, 1.0, vec![1.0])];
        assert!(combine(&b, &d, 0.5).is_err());
    }
}
