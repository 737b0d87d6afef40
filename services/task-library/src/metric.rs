//! The ergodic metric (thesis eq. 5.5): `sum_k Lambda_k (c_k - phi_k)^2`.

use dyad_kit::{Error, Result};

use crate::basis::Basis;

/// The ergodic metric of coefficients `c` against a definition `phi`, both in basis order.
pub fn ergodic_metric(basis: &Basis, c: &[f64], phi: &[f64]) -> Result<f64> {
    if c.len() != basis.len() || phi.len() != basis.len() {
        return Err(Error::invalid(
            "coefficients",
            format!("{} and {}", c.len(), phi.len()),
            &format!("the basis has {} coefficients", basis.len()),
        ));
    }
    Ok(basis
        .lambda()
        .iter()
        .zip(c.iter().zip(phi))
        .map(|(l, (a, b))| l * (a - b) * (a - b))
        .sum())
}
