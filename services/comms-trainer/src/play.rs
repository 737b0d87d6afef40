//! A person (or a script) in one agent's seat against a trained partner: one episode,
//! step by step. The gRPC `PlayEpisode` stream and `dyad comms play` both drive this.
//!
//! Listener seat: each observation carries the listener's view and the message the trained
//! speaker delivers on this step (in the situated regime only after the listener stayed);
//! the player answers with an action 0-4. Speaker seat: each observation carries the
//! speaker's view; the player answers with a symbol, and the trained listener acts on it.

use std::sync::Arc;

use crate::env::{Env, Heading, LISTENER_VIEW, Layout, N_ACTIONS, SIZE, SPEAKER_VIEW, STAY};
use crate::train::{N_SYMBOLS, Regime, Trainer, Visibility};

/// Which agent the player replaces.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Seat {
    Listener,
    Speaker,
}

impl Seat {
    pub fn from_name(s: &str) -> Option<Seat> {
        match s {
            "listener" => Some(Seat::Listener),
            "speaker" => Some(Seat::Speaker),
            _ => None,
        }
    }
}

/// What the player sees after the start and after each action.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    pub step: u32,
    pub done: bool,
    pub reached: bool,
    /// The 3 cells ahead as RGB (empty with no visibility).
    pub listener_view: Vec<f32>,
    /// The message delivered to the listener on this step (listener seat), or the one the
    /// player sent last (speaker seat).
    pub message: Option<usize>,
    /// The speaker's 9x9x3 view (speaker seat only).
    pub speaker_view: Vec<f32>,
    pub board: String,
    /// The listener's last action (the trained listener's, in the speaker seat).
    pub listener_action: Option<usize>,
    /// The listener stayed on the last step (situated: a message is delivered now).
    pub asked: bool,
}

/// One episode in progress.
pub struct Play {
    trainer: Trainer,
    seat: Seat,
    pub env: Env,
    asked: bool,
    /// Upfront: the episode's one message, fixed at the first step.
    upfront: Option<usize>,
    /// Listener seat: the message delivered on the current step.
    current: Option<usize>,
    last_message: Option<usize>,
    last_action: Option<usize>,
    done: bool,
    reached: bool,
}

impl Play {
    /// A new episode in `trainer`'s world, its goal drawn from `seed`.
    pub fn new(trainer: Trainer, seat: Seat, seed: u64) -> Play {
        let layout = Arc::new(Layout::new(trainer.cfg.env));
        let env = Env::new(layout, seed);
        let mut p = Play {
            trainer,
            seat,
            env,
            asked: false,
            upfront: None,
            current: None,
            last_message: None,
            last_action: None,
            done: false,
            reached: false,
        };
        if seat == Seat::Listener {
            p.current = p.speaker_turn(None);
        }
        p
    }

    pub fn regime(&self) -> Regime {
        self.trainer.cfg.regime
    }

    /// How many choices the player has: listener actions, or the speaker's symbols.
    pub fn choices(&self) -> usize {
        match self.seat {
            Seat::Listener => N_ACTIONS,
            Seat::Speaker if self.regime() == Regime::Upfront => {
                N_SYMBOLS.pow(self.trainer.cfg.upfront_tokens as u32)
            }
            Seat::Speaker => N_SYMBOLS,
        }
    }

    /// The message delivered this step given the speaker's choice (`chosen`, or the trained
    /// speaker's when None).
    fn speaker_turn(&mut self, chosen: Option<usize>) -> Option<usize> {
        let m = match chosen {
            Some(m) => m,
            None => self.trainer.greedy_message(&self.env, self.asked),
        };
        match self.regime() {
            Regime::Situated => self.asked.then_some(m),
            Regime::Upfront => Some(*self.upfront.get_or_insert(m)),
            _ => Some(m),
        }
    }

    pub fn observe(&self) -> Observation {
        let mut listener_view = Vec::new();
        if self.trainer.cfg.visibility == Visibility::Partial {
            listener_view = vec![0.0; LISTENER_VIEW];
            self.env.listener_view(&mut listener_view);
        }
        let mut speaker_view = Vec::new();
        if self.seat == Seat::Speaker {
            speaker_view = vec![0.0; SPEAKER_VIEW];
            self.env.speaker_view(&mut speaker_view);
        }
        Observation {
            step: self.env.steps,
            done: self.done,
            reached: self.reached,
            listener_view,
            message: match self.seat {
                Seat::Listener => self.current,
                Seat::Speaker => self.last_message,
            },
            speaker_view,
            board: draw_board(&self.env),
            listener_action: self.last_action,
            asked: self.asked,
        }
    }

    /// Takes the player's action (listener seat) or symbol (speaker seat).
    pub fn act(&mut self, choice: usize) -> Result<Observation, String> {
        if self.done {
            return Err("the episode is over".into());
        }
        if choice >= self.choices() {
            return Err(match self.seat {
                Seat::Listener => format!(
                    "action = {choice}: the listener's actions are 0 up, 1 down, 2 right, 3 left, 4 stay"
                ),
                Seat::Speaker => format!(
                    "action = {choice}: the speaker's symbols are 0 (null) to {}",
                    self.choices() - 1
                ),
            });
        }
        let action = match self.seat {
            Seat::Listener => choice,
            Seat::Speaker => {
                let delivered = self.speaker_turn(Some(choice));
                self.last_message = delivered;
                self.trainer.greedy_action(&self.env, delivered)
            }
        };
        let out = self.env.step(action);
        self.last_action = Some(action);
        self.asked = action == STAY;
        self.done = out.done;
        self.reached = out.reached;
        if self.seat == Seat::Listener && !self.done {
            self.current = self.speaker_turn(None);
        }
        Ok(self.observe())
    }
}

/// The board as text, one row per line: '#' wall, '.' maze, 'G' the goal, and the listener
/// as an arrow of its heading.
pub fn draw_board(env: &Env) -> String {
    let mut s = String::with_capacity(SIZE * (SIZE + 1));
    for r in 0..SIZE {
        for c in 0..SIZE {
            s.push(if (r, c) == env.pos {
                match env.heading {
                    Heading::North => '^',
                    Heading::East => '>',
                    Heading::South => 'v',
                    Heading::West => '<',
                }
            } else if (r, c) == env.goal() {
                'G'
            } else if env.layout.wall[r][c] {
                '#'
            } else {
                '.'
            });
        }
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::EnvKind;
    use crate::train::Config;

    fn untrained(regime: Regime) -> Trainer {
        let mut c = Config::new(EnvKind::TMaze, regime, Visibility::Partial, 3);
        c.n_envs = 2;
        Trainer::new(c).unwrap()
    }

    #[test]
    fn the_listener_seat_follows_a_plan_to_the_goal() {
        let mut p = Play::new(untrained(Regime::Situated), Seat::Listener, 1);
        p.env.goal_index = p
            .env
            .layout
            .goals
            .iter()
            .position(|&g| g == (1, 1))
            .unwrap();
        let first = p.observe();
        assert_eq!(first.message, None, "situated: nothing before asking");
        assert_eq!(
            first.listener_view,
            vec![1., 1., 1., 0., 0., 0., 1., 1., 1.]
        );
        assert!(first.board.contains('^'));
        let mut last = first;
        for (k, a) in [0, 0, 0, 4, 3, 0, 0, 4, 2, 0, 0].into_iter().enumerate() {
            last = p.act(a).unwrap();
            // A message arrives exactly after a stay.
            assert_eq!(last.message.is_some(), a == STAY && !last.done, "step {k}");
        }
        assert!(last.done && last.reached && last.step == 11);
        assert!(p.act(0).unwrap_err().contains("over"));
    }

    #[test]
    fn actions_outside_the_set_are_refused() {
        let mut p = Play::new(untrained(Regime::CheapTalk), Seat::Listener, 1);
        assert!(p.act(5).unwrap_err().contains("action = 5"));
        assert_eq!(p.observe().step, 0, "nothing happened");
        let mut s = Play::new(untrained(Regime::CheapTalk), Seat::Speaker, 1);
        assert!(s.act(9).unwrap_err().contains("symbols are 0 (null) to 4"));
        let o = s.act(2).unwrap();
        assert_eq!(o.message, Some(2));
        assert_eq!(o.speaker_view.len(), SPEAKER_VIEW);
        assert!(o.listener_action.is_some());
    }
}
