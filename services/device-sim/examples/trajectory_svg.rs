//! Draws one simulated ball-in-bowl trial as an SVG: the bowl's path on the table (grey where
//! the ball was green, blue where the standard method scores it), the reachable workspace,
//! and the x force over time.
//! `cargo run --release -p dyad-device-sim --example trajectory_svg -- OUT.svg [F0] [UE-FMA]`

use std::fmt::Write;

use dyad_proto::study::MAX_UE_FMA;

use dyad_device_sim::trial::{
    ArmRole, BallMotion, Conditions, Group, ParticipantSpec, Side, TaskKind, TrialSpec, run_trial,
};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let out = args.first().cloned().unwrap_or_else(|| "trial.svg".into());
    let f0: f64 = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(1.5);
    let fma: Option<u32> = args.get(2).and_then(|a| a.parse().ok());
    let (group, role) = match fma {
        Some(_) => (Group::Stroke, ArmRole::Paretic),
        None => (Group::AbleBodied, ArmRole::Unaffected),
    };
    let spec = TrialSpec::new(
        Conditions {
            task: TaskKind::BallInBowl,
            resonance_hz: f0,
            haptics: true,
            ball: BallMotion::Moving,
            side: Side::Right,
            arm_role: role,
            loading_fraction: 0.0,
            duration_s: 0.0,
        },
        ParticipantSpec {
            group,
            ue_fma: fma.unwrap_or(MAX_UE_FMA),
            seed: 1,
            person_seed: Some(1),
        },
    );
    let rec = run_trial(&spec).map_err(|e| anyhow::anyhow!("{e}"))?;
    let col = |n: &str| rec.channel(n).unwrap_or_default();
    let (x, y, fx, t) = (col("x"), col("y"), col("fx"), col("t"));
    let (lifted, green) = (col("lifted"), col("green"));
    // Table plane: +-0.25 m onto 400 px; force panel below.
    let px = |v: f64| 200.0 + v * 800.0;
    let py = |v: f64| 200.0 - v * 800.0;
    let mut svg = String::new();
    writeln!(
        svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="400" height="560" font-family="sans-serif" font-size="11">"#
    )?;
    writeln!(svg, r#"<rect width="400" height="560" fill="white"/>"#)?;
    if let Ok(v) = serde_json::from_str::<serde_json::Value>(&rec.config_json) {
        let w = &v["setup"]["workspace"];
        let (cell, ox, oy, nx) = (
            w["cell_m"].as_f64().unwrap_or(0.01),
            w["origin_m"][0].as_f64().unwrap_or(0.0),
            w["origin_m"][1].as_f64().unwrap_or(0.0),
            w["nx"].as_u64().unwrap_or(1),
        );
        for c in w["covered"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|c| c.as_u64())
        {
            let (i, j) = ((c % nx) as f64, (c / nx) as f64);
            writeln!(
                svg,
                r##"<rect x="{:.1}" y="{:.1}" width="{:.1}" height="{:.1}" fill="#eef4ee"/>"##,
                px(ox + i * cell),
                py(oy + (j + 1.0) * cell),
                cell * 800.0,
                cell * 800.0
            )?;
        }
    }
    for k in 1..x.len() {
        let scored = lifted[k] > 0.5 && green[k] < 0.5;
        let colour = if scored { "#1f5fbf" } else { "#aaaaaa" };
        writeln!(
            svg,
            r#"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="{colour}" stroke-width="1.2"/>"#,
            px(x[k - 1]),
            py(y[k - 1]),
            px(x[k]),
            py(y[k])
        )?;
    }
    let fmax = fx.iter().fold(1e-9_f64, |m, v| m.max(v.abs()));
    let fy0 = 480.0;
    let tx = |s: f64| 10.0 + s / t.last().copied().unwrap_or(30.0).max(1e-9) * 380.0;
    let mut path = String::new();
    for (k, v) in fx.iter().enumerate() {
        write!(
            path,
            "{}{:.1},{:.1} ",
            if k == 0 { "M" } else { "L" },
            tx(t[k]),
            fy0 - v / fmax * 60.0
        )?;
    }
    writeln!(
        svg,
        r#"<path d="{path}" fill="none" stroke="black" stroke-width="0.8"/>"#
    )?;
    writeln!(
        svg,
        r#"<text x="10" y="16">{} {f0} Hz, {} — score {}; blue: scored samples (lifted, ball not green)</text>"#,
        TaskKind::BallInBowl.name(),
        if fma.is_some() {
            format!("{} arm", ArmRole::Paretic.name())
        } else {
            Group::AbleBodied.name().to_string()
        },
        rec.summary.score
    )?;
    writeln!(
        svg,
        r#"<text x="10" y="412">fx over 30 s (peak {fmax:.1} N)</text>"#
    )?;
    writeln!(svg, "</svg>")?;
    std::fs::write(&out, svg)?;
    println!("wrote {out}");
    Ok(())
}
