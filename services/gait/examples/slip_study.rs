//! NCD on the SLIP hopper against its analytic guard (thesis section 6.3.1).
//!
//!     cargo run --release -p dyad-gait --example slip_study
use dyad_gait::slip::{self, Mode, SlipParams};
use dyad_gait::{Basis, NcdConfig, ncd};

fn main() {
    let p = SlipParams::default();
    let train = slip::simulate(&p, &[0.0, 0.4, 0.2, 0.4, -0.2, 0.4], 30.0, 500.0);
    let stance = train.modes.iter().filter(|m| **m == Mode::Stance).count();
    println!(
        "training: {} samples, stance {:.1} %",
        train.modes.len(),
        100.0 * stance as f64 / train.modes.len() as f64
    );
    println!(
        "| basis | window | min_cluster_size | modes | agreement with the guard (training run) | agreement (constant 0.4 m/s run) | agreement (varying-speed run) |"
    );
    println!("|---|---|---|---|---|---|---|");
    let constant = slip::simulate(&p, &[0.4], 20.0, 500.0);
    let varying = slip::simulate(&p, &[0.3, -0.3, 0.5, 0.0], 20.0, 500.0);
    let (tr, cs, vs) = (
        slip::relative_series(&train),
        slip::relative_series(&constant),
        slip::relative_series(&varying),
    );
    for basis in ["linear", "quadratic", "cubic"] {
        for (window, mcs) in [
            (None, None),
            (Some(25usize), None),
            (None, Some(150usize)),
            (Some(25), Some(150)),
        ] {
            let cfg = NcdConfig {
                basis: Basis::parse(basis).unwrap(),
                window,
                min_cluster_size: mcs,
                ..NcdConfig::default()
            };
            match ncd::fit(&tr, &cfg) {
                Ok(fit) => {
                    let a = slip::agreement(&fit.modes, &train.modes);
                    let c =
                        slip::agreement(&fit.model.classify_series(&cs).unwrap(), &constant.modes);
                    let v =
                        slip::agreement(&fit.model.classify_series(&vs).unwrap(), &varying.modes);
                    println!(
                        "| {basis} | {} | {} | {} | {:.2} % | {:.2} % | {:.2} % |",
                        fit.resolved.windows.len,
                        fit.resolved.cluster.min_cluster_size,
                        fit.mode_count,
                        100.0 * a,
                        100.0 * c,
                        100.0 * v
                    );
                }
                Err(e) => println!("| {basis} | {window:?} | {mcs:?} | {e} | | | |"),
            }
        }
    }
}
