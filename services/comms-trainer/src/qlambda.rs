//! Q(lambda) targets (thesis section 4.5) and a tabular sanity agent.
//!
//! The thesis's bootstrapped target is Q_t(lambda) = (1 - lambda) sum_n lambda^(n-1) Q_t^(n),
//! the lambda-weighted mix of n-step returns that bootstrap on max_a Q. Over a finite
//! rollout it is computed backwards by
//!   G_t = r_t + gamma_t (1 - d_t) [(1 - lambda) max_a Q(s_{t+1}, a) + lambda G_{t+1}],
//! with the last step of the rollout bootstrapping fully on max_a Q(s_T, a) (the tail of the
//! sum folded into its first term), and d_t = 1 where the episode ended at step t.

use crate::env::{Env, Layout, N_ACTIONS};
use crate::rng::Rng;

/// Lambda-returns of one environment's rollout of `rewards.len()` steps.
///
/// `next_max_q[t]` is max_a Q(s_{t+1}, a), the value of the state after step t (ignored
/// where `dones[t]`); `discounts[t]` is the discount over step t (gamma for one step, or
/// gamma^k for a decision that spans k steps).
pub fn lambda_returns(
    rewards: &[f32],
    dones: &[bool],
    next_max_q: &[f32],
    discounts: &[f32],
    lambda: f32,
) -> Vec<f32> {
    lambda_returns_cut(rewards, dones, next_max_q, discounts, lambda, None)
}

/// Watkins's Q(lambda): as [`lambda_returns`], but the trace is cut after step t when the
/// action at step t + 1 was exploratory (`next_greedy[t]` false), i.e. G_t bootstraps fully
/// on max_a Q(s_{t+1}, a) there. The targets are then returns of the greedy policy, not of
/// the exploring one; `None` cuts nowhere (Peng's Q(lambda), [`lambda_returns`]).
pub fn lambda_returns_cut(
    rewards: &[f32],
    dones: &[bool],
    next_max_q: &[f32],
    discounts: &[f32],
    lambda: f32,
    next_greedy: Option<&[bool]>,
) -> Vec<f32> {
    let n = rewards.len();
    let mut g = vec![0.0; n];
    let mut next: Option<f32> = None;
    for t in (0..n).rev() {
        let cut = next_greedy.is_some_and(|ng| !ng[t]);
        let boot = match next {
            Some(g_next) if !cut => (1.0 - lambda) * next_max_q[t] + lambda * g_next,
            _ => next_max_q[t],
        };
        let cont = if dones[t] { 0.0 } else { discounts[t] };
        g[t] = rewards[t] + cont * boot;
        next = Some(g[t]);
    }
    g
}

/// A tabular listener for the sanity check: it sees its cell, heading and the goal (the
/// speaker's knowledge, perfectly communicated), and learns by the same lambda-returns as
/// the networks, applied to whole episodes.
#[derive(Debug, Clone)]
pub struct TabularAgent {
    pub q: Vec<[f32; N_ACTIONS]>,
    pub alpha: f32,
    pub gamma: f32,
    pub lambda: f32,
    pub epsilon: f32,
}

impl TabularAgent {
    pub fn new(layout: &Layout) -> Self {
        TabularAgent {
            q: vec![[0.0; N_ACTIONS]; 81 * 4 * layout.goals.len()],
            alpha: 0.5,
            gamma: 0.99,
            lambda: 0.9,
            epsilon: 0.1,
        }
    }

    fn state(env: &Env) -> usize {
        ((env.goal_index * 4 + env.heading.index()) * 9 + env.pos.0) * 9 + env.pos.1
    }

    fn greedy(&self, s: usize) -> usize {
        let q = &self.q[s];
        (0..N_ACTIONS).fold(0, |b, a| if q[a] > q[b] { a } else { b })
    }

    fn max_q(&self, s: usize) -> f32 {
        self.q[s].iter().copied().fold(f32::MIN, f32::max)
    }

    /// Plays one episode (epsilon-greedy when `learn`) and returns its step count and
    /// whether it reached the goal.
    pub fn episode(&mut self, env: &mut Env, rng: &mut Rng, learn: bool) -> (u32, bool) {
        let mut states = Vec::new();
        let mut actions = Vec::new();
        let mut rewards = Vec::new();
        let mut dones = Vec::new();
        let mut next_states = Vec::new();
        loop {
            let s = Self::state(env);
            let a = if learn && rng.uniform() < self.epsilon {
                rng.below(N_ACTIONS)
            } else {
                self.greedy(s)
            };
            let o = env.step(a);
            states.push(s);
            actions.push(a);
            rewards.push(if o.reached { 1.0 } else { 0.0 });
            dones.push(o.reached);
            next_states.push(Self::state(env));
            if o.done {
                break;
            }
        }
        let steps = env.steps;
        let reached = *dones.last().unwrap_or(&false);
        if learn {
            let next_max: Vec<f32> = next_states.iter().map(|&s| self.max_q(s)).collect();
            let disc = vec![self.gamma; rewards.len()];
            let g = lambda_returns(&rewards, &dones, &next_max, &disc, self.lambda);
            for (t, &s) in states.iter().enumerate() {
                let q = &mut self.q[s][actions[t]];
                *q += self.alpha * (g[t] - *q);
            }
        }
        env.reset();
        (steps, reached)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::EnvKind;
    use std::sync::Arc;

    #[test]
    fn targets_match_a_hand_computed_episode() {
        // Three steps, the goal reached at the last: r = (0, 0, 1), lambda 0.9, gamma 0.99,
        // with max Q of the states after steps 0 and 1 equal to 0.5 and 0.8.
        let (l, g) = (0.9f32, 0.99f32);
        let got = lambda_returns(
            &[0.0, 0.0, 1.0],
            &[false, false, true],
            &[0.5, 0.8, 123.0],
            &[g; 3],
            l,
        );
        let g2 = 1.0;
        let g1 = 0.0 + g * ((1.0 - l) * 0.8 + l * g2); // 0.99 (0.08 + 0.9) = 0.9702
        let g0 = 0.0 + g * ((1.0 - l) * 0.5 + l * g1); // 0.99 (0.05 + 0.87318) = 0.91395
        assert!((got[2] - 1.0).abs() < 1e-6);
        assert!((got[1] - 0.9702).abs() < 1e-5, "{got:?}");
        assert!((got[0] - 0.913_948_2).abs() < 1e-5, "{got:?} {g0}");
        // The same from the definition: the lambda-weighted sum of n-step returns at t = 0:
        // Q^(1) = g * 0.5, Q^(2) = g^2 * 0.8, Q^(n>=3) = g^2 * 1 (the episode has ended).
        let n1 = g * 0.5;
        let n2 = g * g * 0.8;
        let n3 = g * g;
        let def = (1.0 - l) * n1 + (1.0 - l) * l * n2 + l * l * n3;
        assert!((got[0] - def).abs() < 1e-5, "{def} vs {}", got[0]);

        // An episode cut by the rollout's end bootstraps fully on the last max Q; one cut by
        // termination ignores it; a penalty reward and a multi-step discount pass through.
        let cut = lambda_returns(&[-0.05], &[false], &[0.7], &[g * g], l);
        assert!((cut[0] - (-0.05 + g * g * 0.7)).abs() < 1e-6);
        let ended = lambda_returns(
            &[0.0, 1.0, 0.0],
            &[false, true, false],
            &[0.3, 9.0, 0.4],
            &[g; 3],
            l,
        );
        assert!((ended[2] - g * 0.4).abs() < 1e-6);
        assert!((ended[1] - 1.0).abs() < 1e-6);
        assert!((ended[0] - g * ((1.0 - l) * 0.3 + l * 1.0)).abs() < 1e-6);
    }

    #[test]
    fn watkins_targets_cut_the_trace_after_an_exploratory_action() {
        // The episode of the test above; the action at step 1 was exploratory, so G_0
        // bootstraps fully on max Q after step 0 (0.5) and G_1 is as before.
        let (l, g) = (0.9f32, 0.99f32);
        let r = [0.0, 0.0, 1.0];
        let d = [false, false, true];
        let nm = [0.5, 0.8, 123.0];
        let got = lambda_returns_cut(&r, &d, &nm, &[g; 3], l, Some(&[false, true, true]));
        assert!((got[2] - 1.0).abs() < 1e-6);
        assert!((got[1] - 0.9702).abs() < 1e-5, "{got:?}");
        assert!((got[0] - g * 0.5).abs() < 1e-6, "{got:?}");
        // All greedy: Peng's targets exactly.
        let all = lambda_returns_cut(&r, &d, &nm, &[g; 3], l, Some(&[true; 3]));
        assert_eq!(all, lambda_returns(&r, &d, &nm, &[g; 3], l));
        // A cut where the episode ended changes nothing (no bootstrap there).
        let end = lambda_returns_cut(&r, &d, &nm, &[g; 3], l, Some(&[true, true, false]));
        assert_eq!(end, all);
    }

    #[test]
    fn tabular_agent_reaches_the_tmaze_optimum() {
        let layout = Arc::new(Layout::new(EnvKind::TMaze));
        let mut agent = TabularAgent::new(&layout);
        let mut env = Env::new(layout.clone(), 1);
        let mut rng = Rng::new(2);
        for _ in 0..3000 {
            agent.episode(&mut env, &mut rng, true);
        }
        for goal in 0..layout.goals.len() {
            env.goal_index = goal;
            let (steps, reached) = agent.episode(&mut env, &mut rng, false);
            assert!(reached, "goal {goal}");
            assert_eq!(steps, 9, "goal {goal}");
        }
    }
}
