//! The `dyad tasks` commands through `cli::run`, as the lead wires them.

use clap::Parser;
use dyad_task_library::cli::{Command, run};

#[derive(Parser)]
struct Wrapper {
    #[command(subcommand)]
    cmd: Command,
}

fn parse(args: &[&str]) -> Command {
    Wrapper::try_parse_from(std::iter::once("tasks").chain(args.iter().copied()))
        .unwrap()
        .cmd
}

fn write(dir: &std::path::Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.display().to_string()
}

fn sweep(n: usize, f: impl Fn(f64) -> (f64, f64)) -> String {
    let mut s = String::from("t,x,y\n");
    for j in 0..n {
        let a = j as f64 / (n - 1) as f64;
        let (x, y) = f(a);
        s.push_str(&format!("{},{x},{y}\n", j as f64 * 0.05));
    }
    s
}

#[test]
fn coefficients_metric_and_plan_run() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let a = write(d, "a.csv", &sweep(200, |a| (0.1 + 0.8 * a, 0.8)));
    let b = write(d, "b.csv", &sweep(200, |a| (0.2, 0.1 + 0.8 * a)));
    let neg = write(d, "n.csv", &sweep(100, |a| (0.5 + 0.05 * a, 0.5)));
    run(&parse(&[
        "coefficients",
        "--input",
        &a,
        "--bounds",
        "0:1,0:1",
        "--order",
        "3",
    ]))
    .unwrap();
    run(&parse(&[
        "metric",
        "--trajectory",
        &a,
        "--positive",
        &format!("{a},{b}"),
        "--negative",
        &neg,
        "--bounds",
        "0:1,0:1",
        "--order",
        "5",
    ]))
    .unwrap();
    let out = d.join("plan.csv");
    let svg = d.join("plan.svg");
    run(&parse(&[
        "plan",
        "--model",
        "double-integrator",
        "--positive",
        &a,
        "--negative",
        &neg,
        "--steps",
        "10",
        "--output",
        out.to_str().unwrap(),
        "--plot",
        svg.to_str().unwrap(),
        "--order",
        "5",
        "--initial-state",
        "0.2,0.2,0,0",
    ]))
    .unwrap();
    let csv = std::fs::read_to_string(&out).unwrap();
    assert!(
        csv.starts_with("t,x,y,x_dot,y_dot,x_ddot,y_ddot\n"),
        "{}",
        &csv[..40]
    );
    assert_eq!(csv.lines().count(), 1 + 11);
    assert!(std::fs::read_to_string(&svg).unwrap().starts_with("<svg"));
}

#[test]
fn bad_arguments_fail_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let a = write(dir.path(), "a.csv", &sweep(20, |a| (a, a)));
    let err = |args: &[&str]| run(&parse(args)).unwrap_err().to_string();
    let e = err(&[
        "coefficients",
        "--input",
        &a,
        "--bounds",
        "0:1,0:1",
        "--order",
        "0",
    ]);
    assert!(e.starts_with("order = 0"), "{e}");
    let e = err(&[
        "coefficients",
        "--input",
        &a,
        "--bounds",
        "0:1",
        "--order",
        "3",
    ]);
    assert!(
        e.contains("2 dimension columns, the state space has 1"),
        "{e}"
    );
    let e = err(&[
        "coefficients",
        "--input",
        &a,
        "--bounds",
        "0:0.5,0:1",
        "--order",
        "3",
    ]);
    assert!(e.contains("outside the bounds"), "{e:#}");
    let e = err(&[
        "plan",
        "--model",
        "unicycle",
        "--positive",
        &a,
        "--steps",
        "3",
        "--output",
        "/dev/null",
    ]);
    assert!(e.contains("unicycle"), "{e}");
    let e = err(&[
        "plan",
        "--model",
        "cart-pole",
        "--positive",
        &a,
        "--steps",
        "3",
        "--output",
        "/dev/null",
        "--horizon",
        "0",
        "--bounds",
        "0:1,0:1",
    ]);
    assert!(e.starts_with("horizon = 0"), "{e}");
    let e = err(&[
        "plan",
        "--model",
        "double-integrator",
        "--positive",
        &a,
        "--steps",
        "3",
        "--output",
        "/dev/null",
        "--negative-density-weight=-1",
        "--bounds",
        "0:1,0:1",
    ]);
    assert!(e.starts_with("negative_density_weight = -1"), "{e}");
}
