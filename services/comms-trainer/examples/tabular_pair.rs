//! Diagnostic: a tabular speaker and a tabular listener trained jointly by the same
//! episode-wise Q(lambda) as the tabular sanity agent, on the same environment and regimes,
//! to separate the joint learning dynamics from the networks.
//!
//! `cargo run --release -p dyad-comms-trainer --example tabular_pair -- REGIME EPISODES GAMMA EPS_START DECAY_EPISODES ALPHA SEED TIMEOUT_BOOTSTRAP`
//! REGIME: situated | cheap-talk; TIMEOUT_BOOTSTRAP: 0 (a timeout is terminal) or 1.
use dyad_comms_trainer::env::{Env, EnvKind, LISTENER_VIEW, Layout, N_ACTIONS, STAY};
use dyad_comms_trainer::qlambda::lambda_returns;
use dyad_comms_trainer::rng::Rng;
use std::sync::Arc;

const SYMBOLS: usize = 5;

fn argmax(q: &[f32]) -> usize {
    (0..q.len()).fold(0, |b, a| if q[a] > q[b] { a } else { b })
}

fn pick(q: &[f32], eps: f32, rng: &mut Rng) -> usize {
    if rng.uniform() < eps {
        rng.below(q.len())
    } else {
        argmax(q)
    }
}

fn speaker_state(e: &Env, asked: bool) -> usize {
    (((e.goal_index * 4 + e.heading.index()) * 81 + e.pos.0 * 9 + e.pos.1) * 2) + usize::from(asked)
}

fn listener_state(e: &Env, msg: Option<usize>) -> usize {
    let mut v = [0.0; LISTENER_VIEW];
    e.listener_view(&mut v);
    let code = v
        .iter()
        .enumerate()
        .fold(0, |acc, (k, &x)| acc | (usize::from(x > 0.5) << k));
    code * (SYMBOLS + 1) + msg.map_or(0, |m| m + 1)
}

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let situated = a[1] == "situated";
    let episodes: usize = a[2].parse().unwrap();
    let gamma: f32 = a[3].parse().unwrap();
    let eps0: f32 = a[4].parse().unwrap();
    let decay: usize = a[5].parse().unwrap();
    let alpha: f32 = a[6].parse().unwrap();
    let seed: u64 = a[7].parse().unwrap();
    let timeout_bootstrap = a[8] == "1";
    let lambda = 0.9;
    let layout = Arc::new(Layout::new(EnvKind::TMaze));
    let mut env = Env::new(layout.clone(), seed);
    let mut rng = Rng::new(seed + 100);
    let mut qs = vec![[0.0f32; SYMBOLS]; 4 * 4 * 81 * 2];
    let mut ql = vec![[0.0f32; N_ACTIONS]; 512 * (SYMBOLS + 1)];
    let mut window = std::collections::VecDeque::new();
    for ep in 0..=episodes {
        let greedy = ep == episodes;
        let eps = if greedy {
            0.0
        } else if ep < decay {
            eps0 + (0.01 - eps0) * ep as f32 / decay as f32
        } else {
            0.01
        };
        let (mut ss, mut sa, mut ls, mut la, mut r, mut d) =
            (vec![], vec![], vec![], vec![], vec![], vec![]);
        let mut asked = false;
        let mut msgs = 0;
        let outcome = loop {
            let s = speaker_state(&env, asked);
            let m = pick(&qs[s], eps, &mut rng);
            let delivered = (!situated || asked).then_some(m);
            msgs += usize::from(delivered.is_some_and(|m| m > 0));
            let l = listener_state(&env, delivered);
            let act = pick(&ql[l], eps, &mut rng);
            let o = env.step(act);
            asked = act == STAY;
            ss.push(s);
            sa.push(m);
            ls.push(l);
            la.push(act);
            r.push(if o.reached { 1.0 } else { 0.0 });
            d.push(o.reached || (o.done && !timeout_bootstrap));
            if o.done {
                break o;
            }
        };
        let steps = env.steps;
        // The states after each step (for the bootstrap): the next step's states, and for
        // the last step the state the episode ended in.
        let last_s = speaker_state(&env, asked);
        let m_last = argmax(&qs[last_s]);
        let last_l = listener_state(&env, (!situated || asked).then_some(m_last));
        if !greedy {
            let n = r.len();
            let nm_s: Vec<f32> = (0..n)
                .map(|t| {
                    let s = if t + 1 < n { ss[t + 1] } else { last_s };
                    qs[s].iter().copied().fold(f32::MIN, f32::max)
                })
                .collect();
            let nm_l: Vec<f32> = (0..n)
                .map(|t| {
                    let s = if t + 1 < n { ls[t + 1] } else { last_l };
                    ql[s].iter().copied().fold(f32::MIN, f32::max)
                })
                .collect();
            let disc = vec![gamma; n];
            let gs = lambda_returns(&r, &d, &nm_s, &disc, lambda);
            let gl = lambda_returns(&r, &d, &nm_l, &disc, lambda);
            for t in 0..n {
                let q = &mut qs[ss[t]][sa[t]];
                *q += alpha * (gs[t] - *q);
                let q = &mut ql[ls[t]][la[t]];
                *q += alpha * (gl[t] - *q);
            }
        }
        window.push_back((outcome.reached, steps, msgs));
        if window.len() > 1000 {
            window.pop_front();
        }
        env.reset();
        if ep % (episodes / 10).max(1) == 0 || greedy {
            let k = window.len() as f32;
            let succ = window.iter().filter(|w| w.0).count() as f32 / k;
            let m = window.iter().map(|w| w.2).sum::<usize>() as f32 / k;
            println!("episode {ep}: success {succ:.3} msgs {m:.2} eps {eps:.3} last steps {steps}");
        }
    }
    // Greedy check over every goal.
    let mut ok = 0;
    let mut total_steps = 0;
    for g in 0..layout.goals.len() {
        env.reset();
        env.goal_index = g;
        let mut asked = false;
        loop {
            let m = argmax(&qs[speaker_state(&env, asked)]);
            let act = argmax(&ql[listener_state(&env, (!situated || asked).then_some(m))]);
            let o = env.step(act);
            asked = act == STAY;
            if o.done {
                ok += usize::from(o.reached);
                total_steps += env.steps;
                break;
            }
        }
    }
    println!("greedy: {ok} of 4 goals, {total_steps} steps in all");
}
