//! The reachable workspace on the table: a grid of cells, each covered or not. Calibration
//! measures it ("clean the table"); ball-in-bowl places its targets inside it.

use dyad_kit::Error;
use serde::Serialize;

use crate::rng::Rng;

/// Workspace grid cell, m.
pub const DEFAULT_CELL_M: f64 = 0.01;
/// Largest grid accepted, cells per side (a 1 cm grid over 1 m).
pub const MAX_CELLS_PER_SIDE: u32 = 100;

/// The reachable workspace on the table: a grid of cells, each covered or not.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Workspace {
    /// Cell size, m.
    pub cell_m: f64,
    /// Lower-left corner of cell (0, 0), m.
    pub origin_m: [f64; 2],
    pub nx: u32,
    pub ny: u32,
    /// Row-major (x fastest) indices of the covered cells, ascending.
    pub covered: Vec<u32>,
}

impl Workspace {
    /// Every cell of the rectangle `x` by `y` (m) covered: the default when no calibration is
    /// given (+-0.15 m, the first cut's target area).
    pub fn rectangle(x: [f64; 2], y: [f64; 2]) -> Self {
        let nx = (((x[1] - x[0]) / DEFAULT_CELL_M).round() as u32).max(1);
        let ny = (((y[1] - y[0]) / DEFAULT_CELL_M).round() as u32).max(1);
        Workspace {
            cell_m: DEFAULT_CELL_M,
            origin_m: [x[0], y[0]],
            nx,
            ny,
            covered: (0..nx * ny).collect(),
        }
    }

    /// A workspace from its parts, checked (errors name `field`'s subfields).
    pub fn from_parts(
        field: &str,
        cell_m: f64,
        origin_m: [f64; 2],
        nx: u32,
        ny: u32,
        mut covered: Vec<u32>,
    ) -> Result<Self, Error> {
        if !(cell_m.is_finite() && (0.001..=0.1).contains(&cell_m)) {
            return Err(Error::invalid(
                &format!("{field}.cell_m"),
                cell_m,
                "must be in [0.001, 0.1] m",
            ));
        }
        if !origin_m.iter().all(|v| v.is_finite() && v.abs() <= 1.0) {
            return Err(Error::invalid(
                &format!("{field}.origin"),
                format!("{origin_m:?}"),
                "must be finite and within 1 m of home",
            ));
        }
        for (name, n) in [("nx", nx), ("ny", ny)] {
            if n == 0 || n > MAX_CELLS_PER_SIDE {
                return Err(Error::invalid(
                    &format!("{field}.{name}"),
                    n,
                    "must be 1-100",
                ));
            }
        }
        covered.sort_unstable();
        covered.dedup();
        if let Some(bad) = covered.iter().find(|c| **c >= nx * ny) {
            return Err(Error::invalid(
                &format!("{field}.covered"),
                bad,
                "cell index outside the grid",
            ));
        }
        if covered.is_empty() {
            return Err(Error::invalid(
                &format!("{field}.covered"),
                "[]",
                "at least one cell must be covered",
            ));
        }
        Ok(Workspace {
            cell_m,
            origin_m,
            nx,
            ny,
            covered,
        })
    }

    /// Centre of cell `index`, m.
    pub fn cell_centre(&self, index: u32) -> [f64; 2] {
        let (i, j) = (index % self.nx, index / self.nx);
        [
            self.origin_m[0] + (f64::from(i) + 0.5) * self.cell_m,
            self.origin_m[1] + (f64::from(j) + 0.5) * self.cell_m,
        ]
    }

    /// Whether `p` (m) lies in a covered cell.
    pub fn contains(&self, p: [f64; 2]) -> bool {
        let i = ((p[0] - self.origin_m[0]) / self.cell_m).floor();
        let j = ((p[1] - self.origin_m[1]) / self.cell_m).floor();
        if i < 0.0 || j < 0.0 || i >= f64::from(self.nx) || j >= f64::from(self.ny) {
            return false;
        }
        let index = j as u32 * self.nx + i as u32;
        self.covered.binary_search(&index).is_ok()
    }

    /// Covered area, m^2.
    pub fn area_m2(&self) -> f64 {
        self.covered.len() as f64 * self.cell_m * self.cell_m
    }

    /// A uniformly random point of the covered area.
    pub fn sample(&self, rng: &mut Rng) -> [f64; 2] {
        if self.covered.is_empty() {
            return [0.0, 0.0];
        }
        let k = ((rng.uniform() * self.covered.len() as f64) as usize).min(self.covered.len() - 1);
        let c = self.cell_centre(self.covered[k]);
        [
            c[0] + self.cell_m * (rng.uniform() - 0.5),
            c[1] + self.cell_m * (rng.uniform() - 0.5),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_workspace_parts_name_the_field() {
        let e = Workspace::from_parts("calibration.workspace", 0.0, [0.0, 0.0], 3, 3, vec![1]);
        assert!(
            e.unwrap_err()
                .to_string()
                .starts_with("calibration.workspace.cell_m = 0")
        );
        let e = Workspace::from_parts("w", 0.01, [0.0, 0.0], 3, 3, vec![9]);
        assert!(e.unwrap_err().to_string().starts_with("w.covered = 9"));
        let e = Workspace::from_parts("w", 0.01, [0.0, 0.0], 3, 3, vec![]);
        assert!(e.is_err());
        assert!(Workspace::from_parts("w", 0.01, [0.0, 0.0], 3, 3, vec![4, 4]).is_ok());
    }
}
