//! A density reconstructed from coefficients, for display: `p(x) = sum_k phi_k F_k(x)`,
//! marginalized onto two dimensions of the state space.

use dyad_kit::{Error, Result};

use crate::basis::Basis;

/// A density image: `values[row * width + col]`, row 0 at the lower bound of `dims.1`, column
/// 0 at the lower bound of `dims.0`, each pixel sampled at its centre.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    pub width: usize,
    pub height: usize,
    pub dims: (usize, usize),
    pub values: Vec<f64>,
}

/// Largest side of a density image.
pub const MAX_IMAGE_SIDE: usize = 1024;

/// The marginal density of `phi` on dimensions `(a, b)` (the same dimension twice is refused;
/// a one-dimensional space gives an image of height 1). Integrating `F_k` over a dimension
/// `j` not shown leaves `L_j` when `k_j = 0` and nothing otherwise, so the marginal is exact.
pub fn marginal_image(
    basis: &Basis,
    phi: &[f64],
    dims: (usize, usize),
    width: usize,
    height: usize,
) -> Result<Image> {
    let n = basis.dims();
    if phi.len() != basis.len() {
        return Err(Error::invalid(
            "coefficients",
            phi.len(),
            &format!("the basis has {} coefficients", basis.len()),
        ));
    }
    for (name, side) in [("width", width), ("height", height)] {
        if side == 0 || side > MAX_IMAGE_SIDE {
            return Err(Error::invalid(
                name,
                side,
                &format!("must be 1 to {MAX_IMAGE_SIDE}"),
            ));
        }
    }
    let one_d = n == 1;
    if dims.0 >= n || (!one_d && (dims.1 >= n || dims.0 == dims.1)) {
        return Err(Error::invalid(
            "dims",
            format!("{}:{}", dims.0, dims.1),
            &format!("need two different dimensions below {n}"),
        ));
    }
    let height = if one_d { 1 } else { height };
    let d = basis.domain();
    let pi = std::f64::consts::PI;
    let mut values = vec![0.0; width * height];
    for (j, &phi_j) in phi.iter().enumerate() {
        if phi_j == 0.0 {
            continue;
        }
        let k = basis.index(j);
        let shown = |i: usize| i == dims.0 || (!one_d && i == dims.1);
        if (0..n).any(|i| !shown(i) && k[i] != 0) {
            continue;
        }
        let rest: f64 = (0..n).filter(|&i| !shown(i)).map(|i| d.length(i)).product();
        let scale = phi_j * basis.inv_h()[j] * rest;
        let cols: Vec<f64> = (0..width)
            .map(|c| ((k[dims.0] as f64) * pi * (c as f64 + 0.5) / width as f64).cos())
            .collect();
        for r in 0..height {
            let fr = if one_d {
                1.0
            } else {
                ((k[dims.1] as f64) * pi * (r as f64 + 0.5) / height as f64).cos()
            };
            for (c, fc) in cols.iter().enumerate() {
                values[r * width + c] += scale * fr * fc;
            }
        }
    }
    Ok(Image {
        width,
        height,
        dims,
        values,
    })
}
