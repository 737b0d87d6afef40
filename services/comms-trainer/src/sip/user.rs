//! A synthetic pressure-signal user model. Each simulated user has their own 4 symbols for
//! forward, left, right and stop, each a sequence of 1-3 sips (negative pressure) and puffs
//! (positive) that are short or long and soft or hard, and their own strength, ramp time,
//! trial-to-trial variability (tempo, durations, amplitudes, onset), sensor noise, sensor
//! offset, slow drift and breathing at rest. Pressures are in kPa.

use super::{COMMANDS, SAMPLE_RATE_HZ, SipError, WINDOW, bail};
use crate::rng::Rng;

/// The longest symbol a user makes (s), before the trial's tempo stretches it; the window
/// of [`WINDOW`] samples (2 s) holds it with rest at both ends.
pub const MAX_SYMBOL_S: f32 = 1.0;

/// One sip or puff of a symbol.
#[derive(Debug, Clone, PartialEq)]
pub struct Pulse {
    /// +1 for a puff, -1 for a sip.
    pub sign: f32,
    /// Plateau-to-plateau duration in s.
    pub dur_s: f32,
    /// Level as a share of the user's strength (soft about 0.5, hard about 0.9).
    pub level: f32,
    /// Rest after this pulse before the next one (s); unused on the last pulse.
    pub gap_s: f32,
}

/// A user's symbol: its pulses in order.
#[derive(Debug, Clone, PartialEq)]
pub struct Symbol {
    pub pulses: Vec<Pulse>,
}

impl Symbol {
    /// Nominal duration in s.
    pub fn duration_s(&self) -> f32 {
        let n = self.pulses.len();
        self.pulses
            .iter()
            .enumerate()
            .map(|(i, p)| p.dur_s + if i + 1 < n { p.gap_s } else { 0.0 })
            .sum()
    }
    /// The symbol's shape as a code: one letter per pulse, P/S for puff/sip, upper case
    /// when long ("Ps" is a long puff then a short sip).
    pub fn code(&self) -> String {
        self.pulses
            .iter()
            .map(|p| match (p.sign > 0.0, p.dur_s >= LONG_MIN_S) {
                (true, true) => 'P',
                (true, false) => 'p',
                (false, true) => 'S',
                (false, false) => 's',
            })
            .collect()
    }
}

const SHORT_S: (f32, f32) = (0.14, 0.24);
const LONG_MIN_S: f32 = 0.4;
const LONG_S: (f32, f32) = (LONG_MIN_S, 0.55);
const GAP_S: (f32, f32) = (0.12, 0.22);

/// A simulated user.
#[derive(Debug, Clone, PartialEq)]
pub struct User {
    /// Pseudonymous code (`sim-NN`).
    pub code: String,
    /// Symbols for forward, left, right, stop.
    pub symbols: Vec<Symbol>,
    /// Peak pressure of a hard puff (kPa).
    pub strength: f32,
    /// Rise and fall time of a pulse (s).
    pub ramp_s: f32,
    /// Standard deviation of the trial's tempo factor.
    pub tempo_sd: f32,
    /// Relative standard deviation of a trial's amplitude.
    pub amp_sd: f32,
    /// Relative jitter of each pulse's duration and gap within a trial.
    pub dur_jitter: f32,
    /// Standard deviation of the symbol's onset relative to the prompt (s).
    pub onset_sd_s: f32,
    /// Sensor noise (kPa, white).
    pub noise_sd: f32,
    /// Sensor offset (kPa).
    pub offset: f32,
    /// Amplitude of the breathing at rest (kPa) and its rate (Hz).
    pub breath_amp: f32,
    pub breath_hz: f32,
    /// Amplitude of the slow drift (kPa, a 0.03 Hz sine).
    pub drift_amp: f32,
    /// The factor [`User::with_variability`] applied (1 as drawn).
    pub variability: f32,
}

fn uniform(rng: &mut Rng, (lo, hi): (f32, f32)) -> f32 {
    lo + (hi - lo) * rng.uniform()
}

fn random_symbol(rng: &mut Rng) -> Symbol {
    loop {
        let n = 1 + rng.below(3);
        let pulses: Vec<Pulse> = (0..n)
            .map(|_| {
                let long = rng.below(3) == 0;
                Pulse {
                    sign: if rng.below(2) == 0 { 1.0 } else { -1.0 },
                    dur_s: uniform(rng, if long { LONG_S } else { SHORT_S }),
                    level: if rng.below(3) == 0 {
                        uniform(rng, (0.45, 0.6))
                    } else {
                        uniform(rng, (0.8, 1.0))
                    },
                    gap_s: uniform(rng, GAP_S),
                }
            })
            .collect();
        let s = Symbol { pulses };
        if s.duration_s() <= MAX_SYMBOL_S {
            return s;
        }
    }
}

impl User {
    /// The user of pseudonymous number `index` in the population of `seed`: their own
    /// symbols (four different codes) and their own timing, strength and noise.
    pub fn new(seed: u64, index: usize) -> Self {
        let mut rng = Rng::new(seed ^ (0x51D0_0000 + index as u64).wrapping_mul(0x9E37_79B9));
        let mut symbols: Vec<Symbol> = Vec::with_capacity(COMMANDS);
        while symbols.len() < COMMANDS {
            let s = random_symbol(&mut rng);
            if symbols.iter().all(|t| t.code() != s.code()) {
                symbols.push(s);
            }
        }
        let strength = uniform(&mut rng, (0.8, 2.5));
        User {
            code: format!("sim-{:02}", index + 1),
            symbols,
            strength,
            ramp_s: uniform(&mut rng, (0.03, 0.07)),
            tempo_sd: uniform(&mut rng, (0.05, 0.1)),
            amp_sd: uniform(&mut rng, (0.06, 0.12)),
            dur_jitter: uniform(&mut rng, (0.04, 0.08)),
            onset_sd_s: uniform(&mut rng, (0.05, 0.12)),
            noise_sd: strength * uniform(&mut rng, (0.01, 0.03)),
            offset: uniform(&mut rng, (-0.1, 0.1)),
            breath_amp: strength * uniform(&mut rng, (0.02, 0.06)),
            breath_hz: uniform(&mut rng, (0.2, 0.35)),
            drift_amp: strength * uniform(&mut rng, (0.01, 0.04)),
            variability: 1.0,
        }
    }

    /// The same user with `k` times their trial-to-trial variability (tempo, amplitude,
    /// durations, onset) and sensor noise, breathing and drift: a less practised or less
    /// steady user (k in [0, 3]; the symbols themselves are unchanged).
    pub fn with_variability(mut self, k: f32) -> Result<Self, SipError> {
        if !(k.is_finite() && (0.0..=3.0).contains(&k)) {
            bail!("variability = {k}: must be in [0, 3]");
        }
        self.tempo_sd *= k;
        self.amp_sd *= k;
        self.dur_jitter *= k;
        self.onset_sd_s *= k;
        self.noise_sd *= k;
        self.breath_amp *= k;
        self.drift_amp *= k;
        self.variability = k;
        Ok(self)
    }

    /// The range a draw `1 + sd * normal` is clamped to, `base` either way at variability 1
    /// and widening with it.
    fn bounds(&self, base: f32) -> (f32, f32) {
        let w = base * self.variability.max(1.0);
        ((1.0 - w).max(0.4), (1.0 + w).min(1.6))
    }

    /// One performance of symbol `cmd` as (start sample, end sample, sign, peak kPa) pulses
    /// relative to its onset, with this trial's tempo, durations and amplitudes.
    fn perform(&self, cmd: usize, rng: &mut Rng) -> Vec<(f32, f32, f32, f32)> {
        let (tl, th) = self.bounds(0.2);
        // At most 1.45 times as slow: the longest symbol still leaves rest in the window.
        let tempo = (1.0 + self.tempo_sd * rng.normal()).clamp(tl, th.min(1.45));
        let (al, ah) = self.bounds(0.3);
        let amp = (1.0 + self.amp_sd * rng.normal()).clamp(al, ah);
        let (dl, dh) = self.bounds(0.2);
        let mut t = 0.0;
        let sym = &self.symbols[cmd];
        let mut out = Vec::with_capacity(sym.pulses.len());
        for p in &sym.pulses {
            let d = p.dur_s * tempo * (1.0 + self.dur_jitter * rng.normal()).clamp(dl, dh);
            let level = p.level * amp * (1.0 + 0.5 * self.amp_sd * rng.normal()).clamp(dl, dh);
            out.push((
                t * SAMPLE_RATE_HZ,
                (t + d) * SAMPLE_RATE_HZ,
                p.sign,
                level * self.strength,
            ));
            let (gl, gh) = self.bounds(0.4);
            t += d + p.gap_s * tempo * (1.0 + 2.0 * self.dur_jitter * rng.normal()).clamp(gl, gh);
        }
        out
    }

    /// The rest signal of `n` samples starting at sample `t0` of a recording: offset, drift,
    /// breathing and sensor noise.
    fn rest(&self, n: usize, t0: usize, phase: (f32, f32), rng: &mut Rng) -> Vec<f32> {
        use std::f32::consts::TAU;
        (0..n)
            .map(|i| {
                let t = (t0 + i) as f32 / SAMPLE_RATE_HZ;
                self.offset
                    + self.drift_amp * (TAU * 0.03 * t + phase.0).sin()
                    + self.breath_amp * (TAU * self.breath_hz * t + phase.1).sin()
                    + self.noise_sd * rng.normal()
            })
            .collect()
    }

    /// Adds pulses (from [`Self::perform`]) starting at sample `at` to `x`, each with raised
    /// cosine ramps of the user's ramp time.
    fn add_pulses(&self, x: &mut [f32], at: f32, pulses: &[(f32, f32, f32, f32)]) {
        let ramp = (self.ramp_s * SAMPLE_RATE_HZ).max(1.0);
        for &(s, e, sign, peak) in pulses {
            let (s, e) = (at + s, at + e);
            let lo = (s - ramp).floor().max(0.0) as usize;
            let hi = ((e + ramp).ceil() as usize).min(x.len());
            for (i, v) in x.iter_mut().enumerate().take(hi).skip(lo) {
                let t = i as f32;
                let w = if t < s {
                    0.5 - 0.5 * (std::f32::consts::PI * (t - (s - ramp)) / ramp).cos()
                } else if t > e {
                    0.5 + 0.5 * (std::f32::consts::PI * (t - e) / ramp).cos()
                } else {
                    1.0
                };
                *v += sign * peak * w.clamp(0.0, 1.0);
            }
        }
    }

    /// A trial of `WINDOW` samples: symbol `cmd` (0-3) prompted at the window's centre, made
    /// with this trial's variability, or rest (`cmd` = [`super::REJECT`]) with now and then
    /// a small swallow or cough bump.
    pub fn trial(&self, cmd: usize, rng: &mut Rng) -> Vec<f32> {
        let phase = (
            rng.uniform() * std::f32::consts::TAU,
            rng.uniform() * std::f32::consts::TAU,
        );
        let t0 = rng.below(100_000);
        let mut x = self.rest(WINDOW, t0, phase, rng);
        if cmd < COMMANDS {
            let p = self.perform(cmd, rng);
            let len = p.last().map_or(0.0, |q| q.1);
            let centre = WINDOW as f32 / 2.0 + self.onset_sd_s * SAMPLE_RATE_HZ * rng.normal();
            // A late or early onset stays inside the window with 0.2 s to spare.
            let edge = 0.2 * SAMPLE_RATE_HZ;
            let free = WINDOW as f32 - len;
            let at = if free > 2.0 * edge {
                (centre - len / 2.0).clamp(edge, free - edge)
            } else {
                free / 2.0
            };
            self.add_pulses(&mut x, at, &p);
        } else if rng.below(3) == 0 {
            let c = rng.uniform() * WINDOW as f32;
            let sign = if rng.below(2) == 0 { 1.0 } else { -1.0 };
            let peak = self.strength * (0.06 + 0.08 * rng.uniform());
            self.add_pulses(&mut x, c, &[(0.0, 5.0 + 10.0 * rng.uniform(), sign, peak)]);
        }
        x
    }

    /// A continuous recording of `n_commands` random commands among rests of 1.5-3.5 s,
    /// with the true commands (label, first and last sample of the symbol).
    pub fn stream(
        &self,
        n_commands: usize,
        rng: &mut Rng,
    ) -> Result<(Vec<f32>, Vec<TrueCommand>), SipError> {
        if n_commands == 0 {
            bail!("n_commands = 0: a stream needs at least one command");
        }
        let mut events = Vec::new();
        let mut t = 0.0f32;
        for _ in 0..n_commands {
            t += uniform(rng, (1.5, 3.5)) * SAMPLE_RATE_HZ;
            let cmd = rng.below(COMMANDS);
            let p = self.perform(cmd, rng);
            let len = p.last().map_or(0.0, |q| q.1);
            events.push((cmd, t, p));
            t += len;
        }
        t += 2.5 * SAMPLE_RATE_HZ;
        let n = t.ceil() as usize;
        let phase = (
            rng.uniform() * std::f32::consts::TAU,
            rng.uniform() * std::f32::consts::TAU,
        );
        let mut x = self.rest(n, 0, phase, rng);
        let mut truth = Vec::with_capacity(events.len());
        for (cmd, at, p) in events {
            self.add_pulses(&mut x, at, &p);
            let len = p.last().map_or(0.0, |q| q.1);
            truth.push(TrueCommand {
                label: cmd,
                start: at.round() as usize,
                end: (at + len).round() as usize,
            });
        }
        Ok((x, truth))
    }
}

/// A command placed in a continuous recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TrueCommand {
    pub label: usize,
    /// First and last sample of the symbol's plateaus.
    pub start: usize,
    pub end: usize,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sip::{REJECT, check_signal};

    #[test]
    fn users_have_their_own_four_different_symbols() {
        let users: Vec<User> = (0..5).map(|i| User::new(7, i)).collect();
        for u in &users {
            let codes: Vec<String> = u.symbols.iter().map(Symbol::code).collect();
            for i in 0..4 {
                assert!(u.symbols[i].duration_s() <= MAX_SYMBOL_S);
                for j in 0..i {
                    assert_ne!(codes[i], codes[j], "{}: {codes:?}", u.code);
                }
            }
        }
        // No two users share their whole vocabulary, nor their strength.
        for i in 0..users.len() {
            for j in 0..i {
                assert_ne!(users[i].symbols, users[j].symbols);
                assert_ne!(users[i].strength, users[j].strength);
            }
        }
        // The same seed gives the same user.
        assert_eq!(User::new(7, 2), users[2]);
        let shaky = User::new(7, 2).with_variability(2.0).unwrap();
        assert_eq!(shaky.symbols, users[2].symbols);
        assert_eq!(shaky.noise_sd, 2.0 * users[2].noise_sd);
        for k in [-1.0, 3.5, f32::NAN] {
            let e = User::new(7, 2).with_variability(k).unwrap_err();
            assert!(e.0.contains("variability"), "{e}");
        }
    }

    #[test]
    fn trials_hold_the_symbol_and_vary() {
        let u = User::new(3, 0);
        let mut rng = Rng::new(1);
        for cmd in 0..=REJECT {
            let a = u.trial(cmd, &mut rng);
            let b = u.trial(cmd, &mut rng);
            assert_eq!(a.len(), WINDOW);
            check_signal("trial", &a).unwrap();
            assert_ne!(a, b);
            let peak = a.iter().map(|v| (v - u.offset).abs()).fold(0.0, f32::max);
            if cmd < REJECT {
                assert!(peak > 0.3 * u.strength, "cmd {cmd}: peak {peak}");
                // Rest at both ends of the window: the first and last 0.15 s stay small.
                for &v in a[..15].iter().chain(&a[WINDOW - 15..]) {
                    assert!((v - u.offset).abs() < 0.25 * u.strength, "{v}");
                }
            } else {
                assert!(peak < 0.3 * u.strength, "rest: peak {peak}");
            }
        }
    }

    #[test]
    fn streams_place_commands_among_rests() {
        let u = User::new(3, 1);
        let mut rng = Rng::new(2);
        let (x, truth) = u.stream(6, &mut rng).unwrap();
        assert_eq!(truth.len(), 6);
        check_signal("stream", &x).unwrap();
        for w in truth.windows(2) {
            assert!(w[1].start > w[0].end + 140, "{w:?}");
        }
        assert!(truth.last().unwrap().end < x.len());
        assert!(u.stream(0, &mut rng).is_err());
    }
}
