//! Property tests of the ergodic core (issue "Done when", first item) and the numpy fixtures.

use dyad_task_library::basis::{Basis, Domain};
use dyad_task_library::coefficients::{Trajectory, trajectory_coefficients};
use dyad_task_library::definition::{Label, Summary, combine};
use dyad_task_library::metric::ergodic_metric;
use proptest::prelude::*;

/// `int g(x) dx` over a 2-D box by the midpoint rule on `n x n` cells. For products of two
/// basis cosines of orders below `n` per dimension the rule is exact (its aliasing starts at
/// frequency `2n`), so the checks below measure the basis, not the quadrature.
fn midpoint_2d(d: &Domain, n: usize, mut g: impl FnMut(&[f64; 2], f64)) {
    let (l0, l1) = (d.length(0), d.length(1));
    let cell = l0 * l1 / (n * n) as f64;
    for a in 0..n {
        for b in 0..n {
            let x = [
                d.lo[0] + l0 * (a as f64 + 0.5) / n as f64,
                d.lo[1] + l1 * (b as f64 + 0.5) / n as f64,
            ];
            g(&x, cell);
        }
    }
}

fn domain_2d() -> impl Strategy<Value = Domain> {
    (-5.0..5.0f64, 0.1..10.0f64, -5.0..5.0f64, 0.1..10.0f64)
        .prop_map(|(a, la, b, lb)| Domain::boxed(&[(a, a + la), (b, b + lb)]).unwrap())
}

/// A smooth random walk inside the box, with time steps of varying length.
fn walk(d: &Domain, seed: u64, samples: usize) -> Trajectory {
    let mut rng = dyad_kit::rng::SplitMix64::new(seed);
    let mut unit = move || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
    let n = d.dims();
    let mut t = 0.0;
    let mut times = Vec::new();
    let mut states = Vec::new();
    let mut phase = vec![0.0; n];
    for _ in 0..samples {
        times.push(t);
        t += 0.005 + 0.05 * unit();
        for (i, p) in phase.iter_mut().enumerate() {
            *p += 0.4 * (unit() - 0.5);
            states.push(d.lo[i] + d.length(i) * (0.5 + 0.45 * p.sin()));
        }
    }
    Trajectory::new(n, times, states).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn basis_is_orthonormal_on_the_domain(d in domain_2d(), order in 1usize..8) {
        let b = Basis::new(d.clone(), order).unwrap();
        let mut gram = vec![0.0; b.len() * b.len()];
        midpoint_2d(&d, 2 * order + 2, |x, w| {
            let f = b.evaluate(x);
            for j in 0..f.len() {
                for k in 0..f.len() {
                    gram[j * f.len() + k] += w * f[j] * f[k];
                }
            }
        });
        for j in 0..b.len() {
            for k in 0..b.len() {
                let expect = if j == k { 1.0 } else { 0.0 };
                prop_assert!((gram[j * b.len() + k] - expect).abs() < 1e-9,
                    "<F_{:?}, F_{:?}> = {}", b.index(j), b.index(k), gram[j * b.len() + k]);
            }
        }
    }

    #[test]
    fn a_uniform_density_has_only_phi_0(d in domain_2d(), order in 1usize..10) {
        let b = Basis::new(d.clone(), order).unwrap();
        let v = d.volume();
        let mut phi = vec![0.0; b.len()];
        midpoint_2d(&d, order + 1, |x, w| {
            for (p, f) in phi.iter_mut().zip(b.evaluate(x)) {
                *p += w * f / v;
            }
        });
        prop_assert!((phi[0] - 1.0 / v.sqrt()).abs() < 1e-12);
        for (j, p) in phi.iter().enumerate().skip(1) {
            prop_assert!(p.abs() < 1e-12, "phi_{:?} = {p}", b.index(j));
        }
        let u = b.uniform();
        prop_assert!((u[0] - phi[0]).abs() < 1e-12 && u[1..].iter().all(|&c| c == 0.0));
    }

    #[test]
    fn a_trajectory_against_its_own_coefficients_is_zero(d in domain_2d(), order in 1usize..12, seed in any::<u64>()) {
        let b = Basis::new(d.clone(), order).unwrap();
        let t = walk(&d, seed, 200);
        let c = trajectory_coefficients(&b, &t).unwrap();
        prop_assert_eq!(ergodic_metric(&b, &c, &c).unwrap(), 0.0);
        // A one-demonstration definition is that demonstration's coefficients.
        let demo = Summary { label: Label::Positive, weight: 1.0, duration: t.duration(), coefficients: c.clone() };
        let (phi, _) = combine(&b, &[demo], 0.5).unwrap();
        prop_assert!(ergodic_metric(&b, &c, &phi).unwrap() < 1e-30);
    }

    #[test]
    fn covering_a_target_longer_lowers_the_metric(fx in 0.3..1.1f64, which in 0usize..4, phase in 0.0..1.0f64, order in 4usize..11) {
        // The target: the uniform density on the unit square. A bouncing (triangle-wave)
        // Lissajous curve whose frequency ratio is a quadratic irrational covers it evenly,
        // so its time average converges to the uniform one and its metric falls over time.
        let ratio = [2f64.sqrt(), (1.0 + 5f64.sqrt()) / 2.0, 3f64.sqrt(), 7f64.sqrt() - 1.0][which];
        let d = Domain::boxed(&[(0.0, 1.0), (0.0, 1.0)]).unwrap();
        let b = Basis::new(d, order).unwrap();
        let target = b.uniform();
        let fy = fx * ratio;
        let tri = |u: f64| 1.0 - (2.0 * u.rem_euclid(1.0) - 1.0).abs();
        let curve = |seconds: f64| {
            let dt = 0.01;
            let n = (seconds / dt) as usize + 1;
            let times: Vec<f64> = (0..n).map(|j| j as f64 * dt).collect();
            let mut states = Vec::with_capacity(2 * n);
            for &t in &times {
                states.push(tri(fx * t));
                states.push(tri(fy * t + phase));
            }
            Trajectory::new(2, times, states).unwrap()
        };
        let metric = |s: f64| ergodic_metric(&b, &trajectory_coefficients(&b, &curve(s)).unwrap(), &target).unwrap();
        let short = metric(3.0);
        let medium = metric(30.0);
        let long = metric(300.0);
        prop_assert!(short > medium && medium > long, "{short} {medium} {long}");
    }

    #[test]
    fn angle_dimensions_wrap(turns in proptest::collection::vec(-3i32..4, 50), order in 1usize..9, seed in any::<u64>()) {
        let pi = std::f64::consts::PI;
        let d = Domain::new(vec![-pi, -6.0], vec![pi, 6.0], vec![true, false]).unwrap();
        let b = Basis::new(d.clone(), order).unwrap();
        let t = walk(&d, seed, 50);
        let mut shifted = t.clone();
        for (j, k) in turns.iter().enumerate() {
            shifted.states[2 * j] += f64::from(*k) * std::f64::consts::TAU;
        }
        let a = trajectory_coefficients(&b, &t).unwrap();
        let s = trajectory_coefficients(&b, &shifted).unwrap();
        for (x, y) in a.iter().zip(&s) {
            prop_assert!((x - y).abs() < 1e-9);
        }
    }
}

#[test]
fn a_spinning_pole_wraps_into_the_domain() {
    // theta runs through several turns unwrapped; its coefficients equal those of the same
    // motion with theta folded into [-pi, pi) by hand.
    let pi = std::f64::consts::PI;
    let d = Domain::new(vec![-pi, -6.0], vec![pi, 6.0], vec![true, false]).unwrap();
    let b = Basis::new(d, 6).unwrap();
    let times: Vec<f64> = (0..500).map(|j| j as f64 * 0.01).collect();
    let raw: Vec<f64> = times.iter().flat_map(|t| [3.0 * t, 3.0]).collect();
    let folded: Vec<f64> = times
        .iter()
        .flat_map(|t| [(3.0 * t + pi).rem_euclid(2.0 * pi) - pi, 3.0])
        .collect();
    let a = trajectory_coefficients(&b, &Trajectory::new(2, times.clone(), raw).unwrap()).unwrap();
    let f = trajectory_coefficients(&b, &Trajectory::new(2, times, folded).unwrap()).unwrap();
    for (x, y) in a.iter().zip(&f) {
        assert!((x - y).abs() < 1e-9);
    }
}

#[derive(serde::Deserialize)]
struct FixtureTraj {
    times: Vec<f64>,
    states: Vec<Vec<f64>>,
    coefficients: Vec<f64>,
}

#[derive(serde::Deserialize)]
struct FixtureDemo {
    label: String,
    #[serde(flatten)]
    traj: FixtureTraj,
}

#[derive(serde::Deserialize)]
struct Fixture {
    lo: Vec<f64>,
    hi: Vec<f64>,
    wraps: Vec<bool>,
    order: usize,
    beta: f64,
    demonstrations: Vec<FixtureDemo>,
    definition: Vec<f64>,
    trajectory: FixtureTraj,
    lambda: Vec<f64>,
    ergodic_metric: f64,
}

fn traj(f: &FixtureTraj) -> Trajectory {
    let dims = f.states[0].len();
    Trajectory::new(dims, f.times.clone(), f.states.concat()).unwrap()
}

fn close(what: &str, got: &[f64], want: &[f64]) {
    assert_eq!(got.len(), want.len(), "{what}");
    for (j, (g, w)) in got.iter().zip(want).enumerate() {
        assert!((g - w).abs() <= 1e-9, "{what}[{j}]: {g} vs numpy {w}");
    }
}

/// Fixtures written by `scripts/reference/tasks_numpy.py` (numpy meshgrid + np.trapezoid).
#[test]
fn numpy_fixtures() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let mut seen = 0;
    for name in ["ergodic_1d", "ergodic_2d", "ergodic_cartpole", "ergodic_3d"] {
        let text = std::fs::read_to_string(dir.join(format!("{name}.json"))).unwrap();
        let f: Fixture = serde_json::from_str(&text).unwrap();
        let b = Basis::new(Domain::new(f.lo, f.hi, f.wraps).unwrap(), f.order).unwrap();
        close(&format!("{name} lambda"), b.lambda(), &f.lambda);
        let mut demos = Vec::new();
        for (i, d) in f.demonstrations.iter().enumerate() {
            let t = traj(&d.traj);
            let c = trajectory_coefficients(&b, &t).unwrap();
            close(&format!("{name} demo {i}"), &c, &d.traj.coefficients);
            demos.push(Summary {
                label: Label::from_name(&d.label).unwrap(),
                weight: 1.0,
                duration: t.duration(),
                coefficients: c,
            });
        }
        let (phi, _) = combine(&b, &demos, f.beta).unwrap();
        close(&format!("{name} definition"), &phi, &f.definition);
        let c = trajectory_coefficients(&b, &traj(&f.trajectory)).unwrap();
        close(
            &format!("{name} trajectory"),
            &c,
            &f.trajectory.coefficients,
        );
        let m = ergodic_metric(&b, &c, &phi).unwrap();
        assert!(
            (m - f.ergodic_metric).abs() <= 1e-9,
            "{name}: {m} vs {}",
            f.ergodic_metric
        );
        seen += 1;
    }
    assert_eq!(seen, 4);
}
