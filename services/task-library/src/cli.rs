//! `dyad tasks ...`: the task library's commands on the same domain code, printing JSON.
//!
//! ```text
//! dyad tasks coefficients --input TRAJ.csv --bounds LO:HI[,LO:HI...] --order K [--wrap I,..]
//! dyad tasks metric --trajectory TRAJ.csv --positive A.csv[,B.csv] [--negative C.csv[,...]]
//!   --bounds ... --order K [--wrap I,..] [--beta B]
//! dyad tasks plan --model double-integrator|cart-pole --positive ... [--negative ...]
//!   --steps N --output TRAJ.csv [--plot FILE.svg] [--bounds ...] [--order K]
//!   [--initial-state A,B,C,D] [--obstacle X,Y,R] [--horizon H] [--negative-density-weight W]
//! ```
//!
//! CSV files have a `t` column and one column per dimension of the state space, in the
//! order of `--bounds`. `--wrap` lists the dimensions (from 0) that are angles.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, bail};

use crate::basis::{Basis, Domain};
use crate::coefficients::{Trajectory, trajectory_coefficients};
use crate::definition::{DEFAULT_BETA, Kind, Label, Summary, combine};
use crate::demonstrators::time_inverted;
use crate::density::marginal_image;
use crate::formats;
use crate::metric::ergodic_metric;
use crate::models::Model;
use crate::planner::{NegativeDensityWeight, Obstacle, Planner, PlannerConfig, run_closed_loop};
use crate::plot::{Line, density_svg};

#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Print a trajectory's ergodic coefficients phi_k.
    Coefficients(CoefficientsArgs),
    /// Print the ergodic metric of a trajectory against a definition built from demonstrations.
    Metric(MetricArgs),
    /// Run the ergodic planner closed-loop and write its trajectory.
    Plan(PlanArgs),
}

#[derive(Debug, Clone, clap::Args)]
pub struct SpaceArgs {
    /// The state space: LO:HI per dimension, comma separated.
    #[arg(long)]
    pub bounds: Option<String>,
    /// Coefficient order K (k_i = 0..K per dimension).
    #[arg(long)]
    pub order: Option<usize>,
    /// Dimensions (from 0) that are angles and wrap.
    #[arg(long, value_delimiter = ',')]
    pub wrap: Vec<usize>,
}

#[derive(Debug, Clone, clap::Args)]
pub struct CoefficientsArgs {
    #[arg(long)]
    pub input: PathBuf,
    #[command(flatten)]
    pub space: SpaceArgs,
}

#[derive(Debug, Clone, clap::Args)]
pub struct DemoArgs {
    /// Positive demonstrations (CSV), comma separated.
    #[arg(long, value_delimiter = ',')]
    pub positive: Vec<PathBuf>,
    /// Negative demonstrations (CSV), comma separated.
    #[arg(long, value_delimiter = ',')]
    pub negative: Vec<PathBuf>,
    /// Weight of the negative demonstrations, in [0, 1).
    #[arg(long, default_value_t = DEFAULT_BETA)]
    pub beta: f64,
}

#[derive(Debug, Clone, clap::Args)]
pub struct MetricArgs {
    #[arg(long)]
    pub trajectory: PathBuf,
    #[command(flatten)]
    pub demos: DemoArgs,
    #[command(flatten)]
    pub space: SpaceArgs,
}

#[derive(Debug, Clone, clap::Args)]
pub struct PlanArgs {
    /// double-integrator or cart-pole.
    #[arg(long)]
    pub model: String,
    #[command(flatten)]
    pub demos: DemoArgs,
    /// Control steps to run.
    #[arg(long)]
    pub steps: usize,
    /// Where to write the planned trajectory (CSV: t, states, inputs).
    #[arg(long)]
    pub output: PathBuf,
    /// An SVG of the definition's density with the trajectory over it.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// The model's initial state, four values (default: hanging at rest, or the table's
    /// centre at rest).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub initial_state: Vec<f64>,
    /// An obstacle disc X,Y,R in the task's first two dimensions (repeatable).
    #[arg(long)]
    pub obstacle: Vec<String>,
    /// Knots in the planning horizon (default: the model's).
    #[arg(long)]
    pub horizon: Option<usize>,
    /// Weight `w_n` of the planner's penalty on time spent where the definition's density is
    /// negative, per second (default: the model's, 0 = off).
    #[arg(long)]
    pub negative_density_weight: Option<f64>,
    #[command(flatten)]
    pub space: SpaceArgs,
}

/// Bounds per dimension and which dimensions wrap.
pub type Space = (Vec<(f64, f64)>, Vec<bool>);

/// The task space a model plans in, unless `--bounds` says otherwise.
pub fn default_space(model: &Model) -> Space {
    match model {
        Model::CartPole(_) => (
            vec![(-std::f64::consts::PI, std::f64::consts::PI), (-7.0, 7.0)],
            vec![true, false],
        ),
        Model::DoubleIntegrator(_) => (vec![(0.0, 1.0), (0.0, 1.0)], vec![false, false]),
    }
}

/// Default coefficient order.
pub const DEFAULT_ORDER: usize = 10;

fn parse_bounds(text: &str) -> anyhow::Result<Vec<(f64, f64)>> {
    text.split(',')
        .map(|p| {
            let (a, b) = p
                .split_once(':')
                .with_context(|| format!("--bounds {p:?}: expected LO:HI"))?;
            Ok((
                a.trim()
                    .parse()
                    .with_context(|| format!("--bounds {p:?}: LO is not a number"))?,
                b.trim()
                    .parse()
                    .with_context(|| format!("--bounds {p:?}: HI is not a number"))?,
            ))
        })
        .collect()
}

fn basis_of(space: &SpaceArgs, default: Option<Space>) -> anyhow::Result<Basis> {
    let (bounds, mut wraps) = match (&space.bounds, default) {
        (Some(b), _) => {
            let b = parse_bounds(b)?;
            let n = b.len();
            (b, vec![false; n])
        }
        (None, Some(d)) => d,
        (None, None) => bail!("--bounds is required"),
    };
    for &i in &space.wrap {
        if i >= wraps.len() {
            bail!("--wrap {i}: the state space has {} dimensions", wraps.len());
        }
        wraps[i] = true;
    }
    let domain = Domain::new(
        bounds.iter().map(|b| b.0).collect(),
        bounds.iter().map(|b| b.1).collect(),
        wraps,
    )?;
    Ok(Basis::new(domain, space.order.unwrap_or(DEFAULT_ORDER))?)
}

fn read_csv(path: &PathBuf, dims: usize) -> anyhow::Result<Trajectory> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let (t, _) = formats::from_csv(&text, None).with_context(|| format!("{}", path.display()))?;
    if t.dims != dims {
        bail!(
            "{}: {} dimension columns, the state space has {dims}",
            path.display(),
            t.dims
        );
    }
    Ok(t)
}

fn definition(basis: &Basis, demos: &DemoArgs) -> anyhow::Result<(Vec<f64>, Kind)> {
    let mut summaries = Vec::new();
    for (label, paths) in [
        (Label::Positive, &demos.positive),
        (Label::Negative, &demos.negative),
    ] {
        for p in paths {
            let t = read_csv(p, basis.dims())?;
            let c =
                trajectory_coefficients(basis, &t).with_context(|| format!("{}", p.display()))?;
            summaries.push(Summary {
                label,
                weight: 1.0,
                duration: t.duration(),
                coefficients: c,
            });
        }
    }
    if summaries.is_empty() {
        bail!("give at least one --positive or --negative demonstration");
    }
    Ok(combine(basis, &summaries, demos.beta)?)
}

/// Runs one command, printing JSON on stdout.
pub fn run(cmd: &Command) -> anyhow::Result<()> {
    let out = match cmd {
        Command::Coefficients(a) => {
            let basis = basis_of(&a.space, None)?;
            let t = read_csv(&a.input, basis.dims())?;
            let c = trajectory_coefficients(&basis, &t)?;
            let phi: Vec<serde_json::Value> = c
                .iter()
                .enumerate()
                .map(|(j, v)| serde_json::json!({"k": basis.index(j), "value": v}))
                .collect();
            serde_json::json!({"order": basis.order(), "duration_s": t.duration(), "phi": phi})
        }
        Command::Metric(a) => {
            let basis = basis_of(&a.space, None)?;
            let (phi, kind) = definition(&basis, &a.demos)?;
            let t = read_csv(&a.trajectory, basis.dims())?;
            let c = trajectory_coefficients(&basis, &t)?;
            serde_json::json!({
                "ergodic_metric": ergodic_metric(&basis, &c, &phi)?,
                "definition": kind.name(),
                "beta": a.demos.beta,
            })
        }
        Command::Plan(a) => plan(a)?,
    };
    let mut stdout = std::io::stdout().lock();
    serde_json::to_writer_pretty(&mut stdout, &out)?;
    writeln!(stdout)?;
    Ok(())
}

fn plan(a: &PlanArgs) -> anyhow::Result<serde_json::Value> {
    let model = Model::from_name(&a.model)?;
    let basis = basis_of(&a.space, Some(default_space(&model)))?;
    let (phi, kind) = definition(&basis, &a.demos)?;
    let mut config = PlannerConfig::for_model(&model);
    if let Some(h) = a.horizon {
        config.horizon = h;
    }
    if let Some(w) = a.negative_density_weight {
        config.negative_density_weight = NegativeDensityWeight::Absolute(w);
    }
    for o in &a.obstacle {
        let v: Vec<f64> = o
            .split(',')
            .map(|s| s.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .with_context(|| format!("--obstacle {o:?}: expected X,Y,R"))?;
        if v.len() != 3 {
            bail!("--obstacle {o:?}: expected X,Y,R");
        }
        config.obstacles.push(Obstacle {
            center: [v[0], v[1]],
            radius: v[2],
        });
    }
    let x0 = if a.initial_state.is_empty() {
        match model {
            Model::CartPole(_) => vec![std::f64::consts::PI, 0.0, 0.0, 0.0],
            Model::DoubleIntegrator(_) => vec![0.5, 0.5, 0.0, 0.0],
        }
    } else {
        a.initial_state.clone()
    };
    let mut planner = Planner::new(model.clone(), basis.clone(), phi.clone(), config)?;
    // The platform's progress bar: drawn on stderr only when it is a terminal.
    let mut bar = dyad_kit::progress::Bar::new(a.steps as u64, "steps");
    let steps = a.steps;
    let run = run_closed_loop(&mut planner, &x0, steps, |i, r, _| {
        if i % 10 == 0 || i + 1 == steps {
            bar.set(
                (i + 1) as u64,
                &format!("{:.1} ms/step", r.solve_seconds * 1e3),
            );
        }
        true
    })?;
    bar.finish();
    // The CSV: t, every state component, every input.
    let m = model.input_dim();
    let mut names: Vec<String> = model.state_names().iter().map(|s| s.to_string()).collect();
    names.extend(model.input_names().iter().map(|s| s.to_string()));
    let mut rows = Vec::with_capacity(run.times.len() * (4 + m));
    for j in 0..run.times.len() {
        rows.extend_from_slice(&run.states[j * 4..j * 4 + 4]);
        rows.extend_from_slice(&run.controls[j * m..(j + 1) * m]);
    }
    let table = Trajectory {
        dims: 4 + m,
        times: run.times.clone(),
        states: rows,
    };
    std::fs::write(&a.output, formats::to_csv(&table, &names))
        .with_context(|| format!("cannot write {}", a.output.display()))?;
    if let Some(p) = &a.plot {
        let img = marginal_image(&basis, &phi, (0, 1), 96, 96)?;
        let d = basis.domain();
        let points = run
            .states
            .chunks(4)
            .map(|x| [d.wrap(0, x[0]), x[1]])
            .collect();
        let circles: Vec<(f64, f64, f64, &str)> = planner
            .config()
            .obstacles
            .iter()
            .map(|o| (o.center[0], o.center[1], o.radius, "red"))
            .collect();
        let svg = density_svg(
            &img,
            [d.lo[0], d.hi[0], d.lo[1], d.hi[1]],
            &[Line {
                points,
                color: "white",
                width: 1.2,
            }],
            &circles,
            &format!("{} plan, {} definition", model.name(), kind.name()),
            (model.state_names()[0], model.state_names()[1]),
        );
        std::fs::write(p, svg).with_context(|| format!("cannot write {}", p.display()))?;
    }
    let mut solve = run.solve_seconds.clone();
    solve.sort_by(f64::total_cmp);
    let q = |p: f64| solve[((solve.len() - 1) as f64 * p).round() as usize] * 1e3;
    let tasks: Vec<f64> = run.states.chunks(4).flat_map(|x| [x[0], x[1]]).collect();
    let task_traj = Trajectory::new(2, run.times.clone(), tasks)?;
    let mut summary = serde_json::json!({
        "model": model.name(),
        "definition": kind.name(),
        "steps": steps,
        "duration_s": run.times.last().copied().unwrap_or(0.0),
        "ergodic_metric": ergodic_metric(&basis, &trajectory_coefficients(&basis, &task_traj)?, &phi)?,
        "solve_ms_median": q(0.5),
        "solve_ms_p99": q(0.99),
        "fallbacks": run.fallbacks,
        "negative_density_weight": planner.negative_density_weight(),
        "output": a.output.display().to_string(),
    });
    if let Model::CartPole(_) = model {
        summary["time_inverted_s"] = serde_json::json!(time_inverted(&run.times, &run.states));
    }
    Ok(summary)
}
