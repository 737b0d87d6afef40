//! Diagnostic: can the speaker's network fit the shortest-path action from its view?
//! Trains Q(view, a) towards 1 for the optimal action and 0 otherwise over every T-maze state.
use dyad_comms_trainer::agent::{HandNet, QNetwork};
use dyad_comms_trainer::env::{Env, EnvKind, Heading, Layout, SIZE, SPEAKER_VIEW};
use dyad_comms_trainer::rng::Rng;
use std::sync::Arc;

fn main() {
    let layout = Arc::new(Layout::new(EnvKind::TMaze));
    let mut states = Vec::new();
    for g in 0..layout.goals.len() {
        for r in 0..SIZE {
            for c in 0..SIZE {
                if layout.wall[r][c] || layout.goals[g] == (r, c) {
                    continue;
                }
                for h in 0..4 {
                    let mut e = Env::new(layout.clone(), 0);
                    e.goal_index = g;
                    e.pos = (r, c);
                    e.heading = Heading::from_index(h);
                    states.push(e);
                }
            }
        }
    }
    let n = states.len();
    let mut obs = vec![0.0; n * SPEAKER_VIEW];
    let mut best = vec![0usize; n];
    for (i, e) in states.iter().enumerate() {
        e.speaker_view(&mut obs[i * SPEAKER_VIEW..(i + 1) * SPEAKER_VIEW]);
        best[i] = e.optimal_action();
    }
    let lr: f32 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(1e-3);
    let mut net = HandNet::speaker(16, 32, 0, 5, &mut Rng::new(1));
    let mut rng = Rng::new(2);
    for epoch in 0..=400 {
        // one minibatch of 64 random (state, action) pairs
        for _ in 0..8 {
            let idx: Vec<usize> = (0..64).map(|_| rng.below(n)).collect();
            let mut o = Vec::new();
            let mut a = Vec::new();
            let mut t = Vec::new();
            for &i in &idx {
                o.extend_from_slice(&obs[i * SPEAKER_VIEW..(i + 1) * SPEAKER_VIEW]);
                let act = rng.below(5);
                a.push(act);
                t.push(if act == best[i] { 1.0 } else { 0.0 });
            }
            net.train_batch(&o, &[], 64, &a, &t, lr);
        }
        if epoch % 50 == 0 {
            let q = net.q_values(&obs, &[], n);
            let acc = (0..n)
                .filter(|&i| {
                    let row = &q[i * 5..(i + 1) * 5];
                    (0..5).fold(0, |b, k| if row[k] > row[b] { k } else { b }) == best[i]
                })
                .count() as f64
                / n as f64;
            println!("epoch {epoch} states {n} accuracy {acc:.3}");
        }
    }
}
