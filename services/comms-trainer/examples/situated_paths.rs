//! Diagnostic: loads a situated run's checkpoint and plays one greedy episode per goal
//! (both agents greedy, so each goal's episode is determined), printing its first steps as
//! `cell heading action [message]` (cell as row and column, heading N/E/S/W, action
//! u/d/r/l/s; the message the listener received after a stay), so a failed seed shows
//! where its pair loops or which junction's message is the same for every goal; then one
//! line with the goals reached and the mean episode length (a timeout counts 100 steps).
//!
//! `cargo run --release -p dyad-comms-trainer --example situated_paths -- DIR/checkpoint.json [PRINTED_STEPS]`
use dyad_comms_trainer::env::{ACTION_NAMES, Env, Layout, STAY};
use dyad_comms_trainer::train::Trainer;
use std::sync::Arc;

/// Plays goal `g` greedily to its end; returns the printed steps, whether the goal was
/// reached and the episode's length.
fn play(t: &mut Trainer, layout: &Arc<Layout>, g: usize, printed: u32) -> (String, bool, u32) {
    let mut env = Env::new(layout.clone(), 0);
    env.goal_index = g;
    let mut asked = false;
    let mut line = String::new();
    loop {
        let m = asked.then(|| t.greedy_message(&env, true));
        let act = t.greedy_action(&env, m);
        if env.steps < printed {
            let heading = format!("{:?}", env.heading);
            line.push_str(&format!(
                " {}{}{}{}{}",
                env.pos.0,
                env.pos.1,
                heading.chars().next().unwrap_or('?'),
                ACTION_NAMES[act].chars().next().unwrap_or('?'),
                m.map_or(String::new(), |m| format!("[{m}]"))
            ));
        }
        let out = env.step(act);
        asked = act == STAY;
        if out.done {
            line.push_str(if out.reached {
                " REACHED"
            } else {
                " ... timeout"
            });
            return (line, out.reached, env.steps);
        }
    }
}

fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().collect();
    let Some(path) = a.get(1) else {
        anyhow::bail!("usage: situated_paths CHECKPOINT [PRINTED_STEPS]");
    };
    let printed: u32 = match a.get(2) {
        Some(s) => s.parse()?,
        None => 30,
    };
    let mut t = Trainer::load_checkpoint(std::path::Path::new(path))?;
    let layout = t.venv_layout();
    let (mut reached, mut steps) = (0, 0);
    for g in 0..layout.goals.len() {
        let (line, ok, n) = play(&mut t, &layout, g, printed);
        println!("goal {:?}:{line}", layout.goals[g]);
        reached += usize::from(ok);
        steps += n;
    }
    let n = layout.goals.len();
    println!(
        "greedy: {reached} of {n} goals reached, mean steps {:.2} (a timeout counts 100)",
        f64::from(steps) / n as f64
    );
    Ok(())
}
