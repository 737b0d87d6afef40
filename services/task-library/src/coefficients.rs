//! Trajectory coefficients (thesis eq. 5.2): `c_k = 1/T int F_k(x(t)) dt`, by the trapezoid
//! rule over the samples' own timestamps, and the running sum of the past a receding-horizon
//! planner keeps so that its cost sees the whole trajectory so far.

use dyad_kit::{Error, Result};

use crate::basis::{Basis, Scratch};

/// A sampled trajectory: strictly increasing times (seconds) and one state per time, stored
/// row-major (`states[j * dims + i]` is dimension `i` of sample `j`).
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    pub dims: usize,
    pub times: Vec<f64>,
    pub states: Vec<f64>,
}

impl Trajectory {
    /// Checks the shape, that every value is finite and that times strictly increase; at
    /// least two samples (a duration) are needed.
    pub fn new(dims: usize, times: Vec<f64>, states: Vec<f64>) -> Result<Trajectory> {
        if dims == 0 {
            return Err(Error::invalid(
                "dims",
                0,
                "a trajectory needs at least one dimension",
            ));
        }
        if states.len() != times.len() * dims {
            return Err(Error::invalid(
                "states",
                format!("{} values for {} samples", states.len(), times.len()),
                &format!("need {dims} values per sample"),
            ));
        }
        if times.len() < 2 {
            return Err(Error::invalid(
                "samples",
                times.len(),
                "a trajectory needs at least two samples",
            ));
        }
        dyad_kit::validate::all_finite("t", &times)?;
        dyad_kit::validate::all_finite("states", &states)?;
        if let Some(j) = times.windows(2).position(|w| w[1] <= w[0]) {
            return Err(Error::invalid(
                &format!("t[{}]", j + 1),
                times[j + 1],
                &format!("timestamps must strictly increase (previous {})", times[j]),
            ));
        }
        Ok(Trajectory {
            dims,
            times,
            states,
        })
    }

    pub fn len(&self) -> usize {
        self.times.len()
    }

    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }

    pub fn state(&self, j: usize) -> &[f64] {
        &self.states[j * self.dims..(j + 1) * self.dims]
    }

    /// `t_last - t_first`.
    pub fn duration(&self) -> f64 {
        self.times[self.times.len() - 1] - self.times[0]
    }

    /// The trajectory restricted to the given state components, in that order.
    pub fn select(&self, components: &[usize]) -> Result<Trajectory> {
        if let Some(&c) = components.iter().find(|&&c| c >= self.dims) {
            return Err(Error::invalid(
                "component",
                c,
                "past the trajectory's dimensions",
            ));
        }
        let mut states = Vec::with_capacity(self.len() * components.len());
        for j in 0..self.len() {
            let s = self.state(j);
            states.extend(components.iter().map(|&c| s[c]));
        }
        Trajectory::new(components.len(), self.times.clone(), states)
    }
}

/// Checks that a trajectory fits a basis: same dimensions and every sample inside the bounds
/// of the non-wrapping dimensions. Names the first bad sample.
pub fn check_fits(basis: &Basis, traj: &Trajectory) -> Result<()> {
    let d = basis.domain();
    if traj.dims != d.dims() {
        return Err(Error::invalid(
            "dimensions",
            traj.dims,
            &format!("the state space has {} dimensions", d.dims()),
        ));
    }
    for j in 0..traj.len() {
        let x = traj.state(j);
        for (i, &v) in x.iter().enumerate() {
            let inside = d.lo[i] <= v && v <= d.hi[i];
            if !d.wraps[i] && !inside {
                return Err(Error::invalid(
                    &format!("sample {j} dimension {i}"),
                    v,
                    &format!("outside the bounds [{}, {}]", d.lo[i], d.hi[i]),
                ));
            }
        }
    }
    Ok(())
}

/// `c_k` of a whole trajectory (eq. 5.2), trapezoid rule on its own timestamps.
pub fn trajectory_coefficients(basis: &Basis, traj: &Trajectory) -> Result<Vec<f64>> {
    check_fits(basis, traj)?;
    let mut sum = RunningSum::new(basis);
    for j in 0..traj.len() {
        sum.push(basis, traj.times[j], traj.state(j));
    }
    Ok(sum.coefficients())
}

/// `int F_k(x(t)) dt` over the samples so far (trapezoid rule) and the time it spans: the
/// memory of the past that a receding-horizon planner adds to its predicted future.
#[derive(Debug, Clone)]
pub struct RunningSum {
    integral: Vec<f64>,
    duration: f64,
    last: Option<(f64, Vec<f64>)>,
    scratch: Scratch,
}

impl RunningSum {
    pub fn new(basis: &Basis) -> RunningSum {
        RunningSum {
            integral: vec![0.0; basis.len()],
            duration: 0.0,
            last: None,
            scratch: Scratch::default(),
        }
    }

    /// Adds the sample `x` at time `t` (after the previous sample's time; callers check).
    pub fn push(&mut self, basis: &Basis, t: f64, x: &[f64]) {
        let mut f = vec![0.0; basis.len()];
        basis.accumulate(x, 1.0, &mut f, &mut self.scratch);
        if let Some((t0, f0)) = &self.last {
            let half = 0.5 * (t - t0);
            for ((acc, a), b) in self.integral.iter_mut().zip(f0).zip(&f) {
                *acc += half * (a + b);
            }
            self.duration += t - t0;
        }
        self.last = Some((t, f));
    }

    /// `int F_k dt` so far.
    pub fn integral(&self) -> &[f64] {
        &self.integral
    }

    /// Seconds covered so far.
    pub fn duration(&self) -> f64 {
        self.duration
    }

    /// `c_k` of the samples so far; with fewer than two samples, `F_k` of the one sample (the
    /// limit of a vanishing duration), or zeros if there is none.
    pub fn coefficients(&self) -> Vec<f64> {
        if self.duration > 0.0 {
            self.integral.iter().map(|v| v / self.duration).collect()
        } else if let Some((_, f)) = &self.last {
            f.clone()
        } else {
            vec![0.0; self.integral.len()]
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::basis::Domain;

    #[test]
    fn bad_trajectories_are_refused() {
        let e = Trajectory::new(1, vec![0.0, 0.0], vec![0.0, 1.0]).unwrap_err();
        assert!(e.to_string().contains("strictly increase"), "{e}");
        let e = Trajectory::new(2, vec![0.0, 1.0], vec![0.0, 1.0, 2.0]).unwrap_err();
        assert!(e.to_string().contains("need 2 values per sample"), "{e}");
        let e = Trajectory::new(1, vec![0.0], vec![0.0]).unwrap_err();
        assert!(e.to_string().contains("two samples"), "{e}");
        let e = Trajectory::new(1, vec![0.0, f64::NAN], vec![0.0, 1.0]).unwrap_err();
        assert!(e.to_string().contains("finite"), "{e}");
    }

    #[test]
    fn out_of_bounds_is_refused_but_angles_wrap() {
        let b = Basis::new(Domain::boxed(&[(0.0, 1.0)]).unwrap(), 3).unwrap();
        let t = Trajectory::new(1, vec![0.0, 1.0], vec![0.5, 1.5]).unwrap();
        let e = trajectory_coefficients(&b, &t).unwrap_err();
        assert_eq!(
            e.to_string(),
            "sample 1 dimension 0 = 1.5: outside the bounds [0, 1]"
        );
        let pi = std::f64::consts::PI;
        let b = Basis::new(Domain::new(vec![-pi], vec![pi], vec![true]).unwrap(), 3).unwrap();
        assert!(trajectory_coefficients(&b, &t).is_ok());
    }

    #[test]
    fn a_constant_trajectory_has_the_basis_at_its_point() {
        let b = Basis::new(Domain::boxed(&[(0.0, 2.0), (-1.0, 1.0)]).unwrap(), 4).unwrap();
        let t =
            Trajectory::new(2, vec![0.0, 0.3, 1.1], vec![0.4, 0.2, 0.4, 0.2, 0.4, 0.2]).unwrap();
        let c = trajectory_coefficients(&b, &t).unwrap();
        for (a, e) in c.iter().zip(b.evaluate(&[0.4, 0.2])) {
            assert!((a - e).abs() < 1e-12);
        }
    }
}
