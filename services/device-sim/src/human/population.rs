//! A population of simulated people: every constant of the operator model that is not a
//! person's own trait, with its meaning, and how each one scales with UE-FMA, arm and
//! loading. The default ships as `populations/default.toml` (the hand-tuned constants: the
//! fit to the lab's recorded ball-in-bowl data, `populations/dynamictasks-fit.toml`, breaks
//! the chapter 2 and 3 trend sweep, see docs/sim-fidelity.md); a fit is loaded with
//! `dyad simulate --population FILE`. The population's id is recorded with every simulated
//! trial (`config_json`'s `spec.population`, the trial header's `population_id`).
//!
//! The file is TOML: `model` (must be [`MODEL_VERSION`]), `name`, `source`, and a `[params]`
//! table with every field of [`PopulationParams`] (no unknown or missing field is accepted).

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

/// The operator model the parameters belong to. A population file written for another model
/// version is refused: its parameters would mean something else.
/// v5: the haptic timing benefit fades with the ball's rhythm (`haptic_bandwidth_hz` is the
/// corner of a roll-off of order `haptic_rolloff_order`, no longer a switch) and grows with the
/// rendered cue's strength; the two timing channels are combined by their precision.
/// v6: the hammering rhythm is timed by touch (`phase_diffusion_haptic`), not by vision;
/// every parameter means what it meant in v5.
/// v7: three parameters more, each of which reproduces v6 exactly at its neutral value: the
/// settling push's third harmonic (`push_harmonic`, fading with the ball's rhythm above
/// `push_harmonic_corner_hz`; 0 is v6's sinusoidal push) and the person-to-person spread of
/// strength (`strength_spread`; 0 is v6's one strength for everyone).
pub const MODEL_VERSION: &str = "human_operator_v7";

/// The shipped default population (hand-tuned; docs/sim-fidelity.md says why the fit is not).
const DEFAULT_TOML: &str = include_str!("../../populations/default.toml");

/// The parameters of the operator model shared by a population (module docs). Impairment is
/// `1 - UE-FMA / 66` on the paretic arm; loading is the abduction loading fraction.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PopulationParams {
    // Timing and lag.
    /// Visual feedback delay, s (SPEC §1: about 0.2 s); times the person's delay scale.
    pub visual_delay_s: f64,
    /// Haptic feedback delay, s (shorter than the visual one).
    pub haptic_delay_s: f64,
    /// Fraction of the feedback delay the internal model predicts away (0-1).
    pub prediction_fraction: f64,
    /// How far the settling oscillator's own rate sits below the bowl's resonance, as a
    /// fraction of it: with the noisy phase lock this puts the force's peak below resonance,
    /// as recorded people's is (1.35 Hz for a 1.5 Hz bowl).
    pub tempo_bias: f64,
    /// Adler coupling of the settling oscillator to the predicted ball phase, Hz
    /// (rad/s per rad over 2 pi): how tightly timing follows the ball.
    pub lock_gain_hz: f64,
    // Noise.
    /// Phase diffusion of the rhythm with visual timing, rad^2/s per Hz of the rhythm.
    pub phase_diffusion_visual: f64,
    /// Phase diffusion with haptic timing, rad^2/s per Hz of the rhythm.
    pub phase_diffusion_haptic: f64,
    /// Motor noise floor after the low-pass, N per axis.
    pub noise_floor_n: f64,
    /// Signal-dependent motor noise, fraction of the command (Harris & Wolpert 1998).
    pub noise_signal_fraction: f64,
    /// How much impairment adds to the signal-dependent noise: `x (1 + this impairment)`.
    pub noise_impairment_gain: f64,
    // Bandwidth.
    /// The person's haptic (proprioceptive) tracking bandwidth, Hz: the corner of the roll-off
    /// of the timing precision the felt cue carries, `1 / (1 + (f / this)^(2 n))` of its
    /// low-frequency value at ball rhythm f, with n = `haptic_rolloff_order` (thesis §2.3.3:
    /// the haptic benefit fades between 1.5 and 2.5 Hz). Half the benefit's precision at it.
    pub haptic_bandwidth_hz: f64,
    /// Order n of that roll-off (the precision falls as f^(-2n) above the corner; a large n
    /// is v4's switch at the bandwidth).
    pub haptic_rolloff_order: f64,
    /// Fraction of the rhythm cap stroke takes at full impairment, times
    /// `impairment ^ cap_loss_exponent`.
    pub cap_loss_at_full_impairment: f64,
    /// Exponent of impairment in the cap loss (above 1: mild stroke is nearly unaffected).
    pub cap_loss_exponent: f64,
    /// Loading's cost to the cap: `loading (load_base + load_impaired impairment)`.
    pub load_base: f64,
    pub load_impaired: f64,
    /// No arm's rhythm cap falls below this, Hz (thesis §3.5.4: everyone completes 1 Hz).
    pub min_rhythm_cap_hz: f64,
    /// Fraction of the paretic arm's impairment the nonparetic arm shares (0: unaffected).
    pub nonparetic_share: f64,
    // Strength and task behaviour.
    /// Fraction of the ball's energy the settling drive removes per ball cycle (the
    /// population's median person; see `strength_spread`).
    pub ball_damping_per_cycle: f64,
    /// Person-to-person spread of that strength: a person's settling drive is
    /// `ball_damping_per_cycle exp(strength_spread z)` with z the person's standard-normal
    /// strength trait (log-normal, median the population's; 0: one strength for everyone,
    /// as in v6).
    pub strength_spread: f64,
    /// Third harmonic of the settling push, relative to its fundamental, at slow ball
    /// rhythms: the push is `sin(psi) - a3 sin(3 psi)` of the oscillator's phase, a pulse
    /// concentrated around the ball's fastest moment rather than a sinusoid (the recorded
    /// 0.5 and 1 Hz spectra have a second peak at three times the first). It adds no net
    /// drain of the ball's energy per cycle. 0: the sinusoidal push of v6.
    pub push_harmonic: f64,
    /// Ball rhythm, Hz, at which that harmonic has fallen to half:
    /// `a3 = push_harmonic / (1 + (f0 / push_harmonic_corner_hz)^2)` (slow bowls get pulsed
    /// pushes, fast ones near-sinusoidal drives).
    pub push_harmonic_corner_hz: f64,
    /// Ball periods the ball must look green before the participant turns to the targets.
    pub settle_dwell_cycles: f64,
    /// Natural frequency of target reaching, Hz (SPEC §1: a rhythm near 1 Hz).
    pub reach_frequency_hz: f64,
    /// Fraction of the reaching rhythm lost at full impairment.
    pub reach_slowing: f64,
    /// Largest planar force of an unaffected arm, N (thesis ch. 2: rarely above 10 N).
    pub max_planar_force_n: f64,
    /// Fraction of the planar force lost at full impairment.
    pub planar_force_loss: f64,
    /// Cutoff of the motor output's low-pass over the arm's rhythm cap (the muscle's
    /// bandwidth follows the arm's: 1.5 in the hand-tuned model).
    pub motor_cutoff_ratio: f64,
    /// Time constant of the reach plan, s: the hand's goal moves to a new target through a
    /// first-order lag, so reaches are smooth rather than steps (0: a step, as in v3).
    pub reach_smoothing_s: f64,
}

impl PopulationParams {
    /// The hand-tuned constants of issues 3 and 8 (model v2, with every later addition off):
    /// tuned to the thesis's reported trends, not to recorded data. The fit starts here.
    pub const fn thesis_tuned() -> Self {
        PopulationParams {
            visual_delay_s: 0.2,
            haptic_delay_s: 0.1,
            prediction_fraction: 0.8,
            tempo_bias: 0.0,
            lock_gain_hz: 1.5,
            phase_diffusion_visual: 8.0,
            phase_diffusion_haptic: 0.8,
            noise_floor_n: 0.1,
            noise_signal_fraction: 0.05,
            noise_impairment_gain: 1.0,
            haptic_bandwidth_hz: 2.0,
            haptic_rolloff_order: 4.0,
            cap_loss_at_full_impairment: 1.2,
            cap_loss_exponent: 1.5,
            load_base: 0.05,
            load_impaired: 1.4,
            min_rhythm_cap_hz: 1.15,
            nonparetic_share: 0.0,
            ball_damping_per_cycle: 0.2,
            strength_spread: 0.0,
            push_harmonic: 0.0,
            push_harmonic_corner_hz: 1.0,
            settle_dwell_cycles: 0.6,
            reach_frequency_hz: 1.0,
            reach_slowing: 0.3,
            max_planar_force_n: 10.0,
            planar_force_loss: 0.4,
            motor_cutoff_ratio: 1.5,
            reach_smoothing_s: 0.0,
        }
    }

    /// Every parameter by name, in the file's order.
    pub fn fields(&self) -> Vec<(&'static str, f64)> {
        let p = self;
        vec![
            ("visual_delay_s", p.visual_delay_s),
            ("haptic_delay_s", p.haptic_delay_s),
            ("prediction_fraction", p.prediction_fraction),
            ("tempo_bias", p.tempo_bias),
            ("lock_gain_hz", p.lock_gain_hz),
            ("phase_diffusion_visual", p.phase_diffusion_visual),
            ("phase_diffusion_haptic", p.phase_diffusion_haptic),
            ("noise_floor_n", p.noise_floor_n),
            ("noise_signal_fraction", p.noise_signal_fraction),
            ("noise_impairment_gain", p.noise_impairment_gain),
            ("haptic_bandwidth_hz", p.haptic_bandwidth_hz),
            ("haptic_rolloff_order", p.haptic_rolloff_order),
            ("cap_loss_at_full_impairment", p.cap_loss_at_full_impairment),
            ("cap_loss_exponent", p.cap_loss_exponent),
            ("load_base", p.load_base),
            ("load_impaired", p.load_impaired),
            ("min_rhythm_cap_hz", p.min_rhythm_cap_hz),
            ("nonparetic_share", p.nonparetic_share),
            ("ball_damping_per_cycle", p.ball_damping_per_cycle),
            ("strength_spread", p.strength_spread),
            ("push_harmonic", p.push_harmonic),
            ("push_harmonic_corner_hz", p.push_harmonic_corner_hz),
            ("settle_dwell_cycles", p.settle_dwell_cycles),
            ("reach_frequency_hz", p.reach_frequency_hz),
            ("reach_slowing", p.reach_slowing),
            ("max_planar_force_n", p.max_planar_force_n),
            ("planar_force_loss", p.planar_force_loss),
            ("motor_cutoff_ratio", p.motor_cutoff_ratio),
            ("reach_smoothing_s", p.reach_smoothing_s),
        ]
    }

    /// The first field whose value is outside what the model can run, named.
    pub fn check(&self) -> Result<(), String> {
        use Range::{Closed, ClosedOpen, Positive};
        let rules: [(&str, f64, Range); 15] = [
            ("motor_cutoff_ratio", self.motor_cutoff_ratio, Positive),
            (
                "visual_delay_s",
                self.visual_delay_s,
                Closed(0.0, 1.0, " s"),
            ),
            (
                "haptic_delay_s",
                self.haptic_delay_s,
                Closed(0.0, 1.0, " s"),
            ),
            (
                "prediction_fraction",
                self.prediction_fraction,
                Closed(0.0, 1.0, ""),
            ),
            ("tempo_bias", self.tempo_bias, ClosedOpen(0.0, 0.9)),
            (
                "nonparetic_share",
                self.nonparetic_share,
                Closed(0.0, 1.0, ""),
            ),
            ("lock_gain_hz", self.lock_gain_hz, Positive),
            ("haptic_bandwidth_hz", self.haptic_bandwidth_hz, Positive),
            (
                "haptic_rolloff_order",
                self.haptic_rolloff_order,
                Closed(0.5, 100.0, ""),
            ),
            ("min_rhythm_cap_hz", self.min_rhythm_cap_hz, Positive),
            ("reach_frequency_hz", self.reach_frequency_hz, Positive),
            ("max_planar_force_n", self.max_planar_force_n, Positive),
            (
                "strength_spread",
                self.strength_spread,
                Closed(0.0, 1.0, ""),
            ),
            ("push_harmonic", self.push_harmonic, Closed(0.0, 2.0, "")),
            (
                "push_harmonic_corner_hz",
                self.push_harmonic_corner_hz,
                Positive,
            ),
        ];
        for (name, v) in self.fields() {
            if !v.is_finite() {
                return Err(format!("params.{name} = {v}: must be finite"));
            }
        }
        for (name, v, range) in rules {
            if !range.holds(v) {
                return Err(format!("params.{name} = {v}: must be {}", range.describe()));
            }
        }
        for (name, v) in self.fields() {
            if v < 0.0 {
                return Err(format!("params.{name} = {v}: must be >= 0"));
            }
        }
        if self.reach_slowing >= 1.0 || self.planar_force_loss >= 1.0 {
            return Err(format!(
                "params.reach_slowing = {}, params.planar_force_loss = {}: must be < 1",
                self.reach_slowing, self.planar_force_loss
            ));
        }
        Ok(())
    }
}

/// What a parameter may hold ([`PopulationParams::check`]).
#[derive(Debug, Clone, Copy)]
enum Range {
    /// > 0.
    Positive,
    /// In [lo, hi], with the unit the message names.
    Closed(f64, f64, &'static str),
    /// In [lo, hi).
    ClosedOpen(f64, f64),
}

impl Range {
    fn holds(self, v: f64) -> bool {
        match self {
            Range::Positive => v > 0.0,
            Range::Closed(lo, hi, _) => (lo..=hi).contains(&v),
            Range::ClosedOpen(lo, hi) => (lo..hi).contains(&v),
        }
    }

    fn describe(self) -> String {
        match self {
            Range::Positive => "> 0".into(),
            Range::Closed(lo, hi, unit) => format!("in [{lo}, {hi}]{unit}"),
            Range::ClosedOpen(lo, hi) => format!("in [{lo}, {hi})"),
        }
    }
}

/// A named population: the model version, where the parameters came from, and the parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Population {
    /// The operator model version ([`MODEL_VERSION`]).
    pub model: String,
    /// A short name, e.g. `dynamictasks-fit`.
    pub name: String,
    /// Where the parameters came from (data, command, seed), free text.
    pub source: String,
    pub params: PopulationParams,
}

impl Default for Population {
    /// The shipped default population (`populations/default.toml`).
    fn default() -> Self {
        static DEFAULT: std::sync::OnceLock<Population> = std::sync::OnceLock::new();
        DEFAULT
            .get_or_init(|| {
                // The file is checked by the unit test `the_shipped_default_parses`; should it
                // ever fail to parse, the hand-tuned constants are the documented fallback.
                Population::from_toml(DEFAULT_TOML).unwrap_or_else(|_| Population::thesis_tuned())
            })
            .clone()
    }
}

impl Population {
    /// The hand-tuned population of issues 3 and 8 ([`PopulationParams::thesis_tuned`]).
    pub fn thesis_tuned() -> Self {
        Population {
            model: MODEL_VERSION.into(),
            name: "thesis-tuned".into(),
            source: "hand-tuned to the thesis's trends (issues 3 and 8)".into(),
            params: PopulationParams::thesis_tuned(),
        }
    }

    /// The id recorded with every trial: the name and a 64-bit FNV-1a hash of the model
    /// version and every parameter's exact bits, so two files with the same name but other
    /// numbers never share an id.
    pub fn id(&self) -> String {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        let mut eat = |bytes: &[u8]| {
            for b in bytes {
                h ^= u64::from(*b);
                h = h.wrapping_mul(0x0100_0000_01b3);
            }
        };
        eat(self.model.as_bytes());
        for (name, v) in self.params.fields() {
            eat(name.as_bytes());
            eat(&v.to_bits().to_le_bytes());
        }
        format!("{}-{h:016x}", self.name)
    }

    /// Parses and checks a population file's text.
    pub fn from_toml(text: &str) -> Result<Self, String> {
        // The model version is read first, so a file of another model version is refused as
        // such (not as a list of unknown or missing parameters).
        #[derive(Deserialize)]
        struct Version {
            model: Option<String>,
        }
        let v: Version = toml::from_str(text).map_err(|e| format!("not a population file: {e}"))?;
        match v.model.as_deref() {
            Some(MODEL_VERSION) => {}
            Some(other) => {
                return Err(format!(
                    "model = {other:?}: this simulator runs {MODEL_VERSION:?}; refit with \
                     `dyad simulate fit` for this version"
                ));
            }
            None => return Err(format!("model: missing (want {MODEL_VERSION:?})")),
        }
        let p: Population = toml::from_str(text).map_err(|e| format!("population file: {e}"))?;
        p.params.check()?;
        Ok(p)
    }

    /// Reads a population file.
    pub fn load(path: &std::path::Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
        Population::from_toml(&text).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// The population as a TOML file, every parameter with its meaning as a comment.
    /// f64's `Debug` is the shortest text that reads back to the same bits and always a
    /// TOML float (`0.2`, `1.0`, `1e-5`).
    pub fn to_toml(&self) -> String {
        let mut s = String::new();
        let quote = |v: &str| serde_json::to_string(v).unwrap_or_else(|_| "\"\"".into());
        let _ = writeln!(
            s,
            "# A population of simulated participants (dyad-device-sim)."
        );
        let _ = writeln!(s, "# id: {}", self.id());
        let _ = writeln!(s, "model = {}", quote(&self.model));
        let _ = writeln!(s, "name = {}", quote(&self.name));
        let _ = writeln!(s, "source = {}", quote(&self.source));
        let _ = writeln!(s, "\n[params]");
        for (name, v) in self.params.fields() {
            let _ = writeln!(s, "{name} = {v:?}");
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_default_parses() {
        let p = Population::from_toml(DEFAULT_TOML).unwrap();
        assert_eq!(p.model, MODEL_VERSION);
        assert_eq!(Population::default(), p);
    }

    #[test]
    fn toml_round_trips_exactly_and_the_id_follows_the_numbers() {
        let mut p = Population::thesis_tuned();
        p.params.tempo_bias = 0.1 + 0.2; // not a short decimal
        p.params.noise_floor_n = 1e-5;
        let back = Population::from_toml(&p.to_toml()).unwrap();
        assert_eq!(back, p);
        assert_eq!(back.id(), p.id());
        let mut q = p.clone();
        q.params.lock_gain_hz = f64::from_bits(p.params.lock_gain_hz.to_bits() + 1);
        assert_ne!(q.id(), p.id(), "one ulp changes the id");
        assert!(p.id().starts_with("thesis-tuned-"));
    }

    #[test]
    fn bad_files_are_refused_with_the_reason() {
        let good = Population::thesis_tuned().to_toml();
        let other_version = good.replace(MODEL_VERSION, "human_operator_v2");
        let e = Population::from_toml(&other_version).unwrap_err();
        assert!(
            e.contains("human_operator_v2") && e.contains(MODEL_VERSION),
            "{e}"
        );
        // v6 had no push harmonic and no strength spread: a v6 file (without those fields) is
        // refused as another version, not as missing fields.
        let v6 = good
            .replace(MODEL_VERSION, "human_operator_v6")
            .lines()
            .filter(|l| !l.starts_with("strength_spread") && !l.starts_with("push_harmonic"))
            .map(|l| format!("{l}\n"))
            .collect::<String>();
        let e = Population::from_toml(&v6).unwrap_err();
        assert!(
            e.contains("human_operator_v6") && e.contains(MODEL_VERSION) && e.contains("refit"),
            "{e}"
        );
        // v7's fields: missing, not finite or out of range, each refused by name.
        for (line, bad, want) in [
            (
                "strength_spread = 0.0",
                ["-0.1", "1.5", "nan", "inf"],
                "strength_spread",
            ),
            (
                "push_harmonic = 0.0",
                ["-0.5", "2.5", "nan", "-inf"],
                "push_harmonic",
            ),
            (
                "push_harmonic_corner_hz = 1.0",
                ["0.0", "-1.0", "nan", "inf"],
                "push_harmonic_corner_hz",
            ),
        ] {
            assert!(good.contains(&format!("{line}\n")), "{line}");
            let e = Population::from_toml(&good.replace(&format!("{line}\n"), "")).unwrap_err();
            assert!(
                e.contains(want) && e.contains("missing"),
                "{want} missing: {e}"
            );
            for v in bad {
                let key = line.split(" = ").next().unwrap_or_default();
                let text = good.replace(line, &format!("{key} = {v}"));
                let e = Population::from_toml(&text).unwrap_err();
                assert!(e.contains(&format!("params.{want} =")), "{want} = {v}: {e}");
            }
        }
        // v5's hammer struck through the nail; a v5 file (same fields) is refused.
        let v5 = good.replace(MODEL_VERSION, "human_operator_v5");
        let e = Population::from_toml(&v5).unwrap_err();
        assert!(
            e.contains("human_operator_v5") && e.contains(MODEL_VERSION),
            "{e}"
        );
        // v4's haptic bandwidth was a switch; v5's is a roll-off's corner: a v4 file is refused.
        let v4 = good
            .replace(MODEL_VERSION, "human_operator_v4")
            .replace("haptic_rolloff_order = 4.0\n", "");
        let e = Population::from_toml(&v4).unwrap_err();
        assert!(
            e.contains("human_operator_v4") && e.contains(MODEL_VERSION),
            "{e}"
        );
        for bad in ["0.0", "0.4", "101.0"] {
            let text = good.replace(
                "haptic_rolloff_order = 4.0",
                &format!("haptic_rolloff_order = {bad}"),
            );
            let e = Population::from_toml(&text).unwrap_err();
            assert!(
                e.contains("haptic_rolloff_order") && e.contains("[0.5, 100]"),
                "{bad}: {e}"
            );
        }
        let e = Population::from_toml(&good.replace("model = ", "modell = ")).unwrap_err();
        assert!(e.contains("model"), "{e}");
        let e = Population::from_toml(&good.replace("tempo_bias = 0.0\n", "")).unwrap_err();
        assert!(e.contains("tempo_bias"), "missing field: {e}");
        let e = Population::from_toml(&format!("{good}extra = 1.0\n")).unwrap_err();
        assert!(e.contains("extra"), "unknown field: {e}");
        let e = Population::from_toml(&good.replace("lock_gain_hz = 1.5", "lock_gain_hz = -1.0"))
            .unwrap_err();
        assert!(e.contains("lock_gain_hz"), "{e}");
        let e = Population::from_toml(&good.replace("tempo_bias = 0.0", "tempo_bias = nan"))
            .unwrap_err();
        assert!(e.contains("tempo_bias"), "{e}");
        assert!(Population::from_toml("not toml at all [").is_err());
    }
}
