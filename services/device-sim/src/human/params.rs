//! The parameters of the simulated operator: a person's traits, drawn once per person, and
//! the parameters of one arm derived from them, the stroke's severity and the loading.

use dyad_proto::study::MAX_UE_FMA;
use serde::Serialize;

use crate::domain::{ArmRole, Group};
use crate::human::population::{Population, PopulationParams};
use crate::rng::{Rng, Stream};

/// Soft rate limit of the rhythm generator: `d / (1 + (d / cap)^4)^(1/4)` (rad/s or Hz alike).
/// Close to `d` well below the cap, tends to `cap` as `d` grows; never above either.
pub fn soft_cap(desired: f64, cap: f64) -> f64 {
    if desired <= 0.0 || cap <= 0.0 {
        return 0.0;
    }
    let r = desired / cap;
    let r2 = r * r;
    // Fourth root by two square roots: this runs twice per physics step.
    desired / (1.0 + r2 * r2).sqrt().sqrt()
}

/// What differs from person to person, independent of stroke; drawn once per person.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PersonTraits {
    /// Open-loop ceiling of an unaffected arm, Hz (thesis Fig. 2.4: 3-5 Hz; drawn 3.3-4.5).
    pub open_loop_ceiling_hz: f64,
    /// Multiplier on the feedback delays (0.9-1.1).
    pub delay_scale: f64,
    /// Multiplier on the timing noise (0.8-1.2).
    pub timing_noise_scale: f64,
    /// Hammering stroke rhythm the person prefers when the arm allows it, Hz (thesis §3.5.1:
    /// the median frequency is "around 2 Hz" for nonparetic arms; drawn 1.85-2.15).
    pub hammer_rhythm_hz: f64,
    /// Reach radius of an unaffected arm on the table, m (0.18-0.22).
    pub reach_radius_m: f64,
    /// Maximum shoulder abduction force of an unaffected arm, N (35-45).
    pub max_abduction_force_n: f64,
    /// Weight of the arm on the robot, N (20-30).
    pub arm_weight_n: f64,
    /// The person's strength, a standard-normal draw: their settling drive is the
    /// population's times `exp(strength_spread strength_z)` (0 for the typical person; with
    /// the population's spread 0, as in v6, it changes nothing). Drawn after every other
    /// trait, so the others are v6's draws exactly.
    pub strength_z: f64,
}

impl PersonTraits {
    /// The population's typical person (the middle of every drawn range, except the open-loop
    /// ceiling: 4 Hz, the middle of the thesis's 3-5 Hz): used when no person seed is given,
    /// e.g. by `RunTrial`, whose participant message carries a trial seed only.
    pub fn typical() -> Self {
        PersonTraits {
            open_loop_ceiling_hz: 4.0,
            delay_scale: 1.0,
            timing_noise_scale: 1.0,
            hammer_rhythm_hz: 2.0,
            reach_radius_m: 0.2,
            max_abduction_force_n: 40.0,
            arm_weight_n: 25.0,
            strength_z: 0.0,
        }
    }

    /// A person drawn from the population with `person_seed`.
    pub fn drawn(person_seed: u64) -> Self {
        let mut rng = Rng::new(person_seed, Stream::Person);
        PersonTraits {
            open_loop_ceiling_hz: rng.range(3.3, 4.5),
            delay_scale: rng.range(0.9, 1.1),
            timing_noise_scale: rng.range(0.8, 1.2),
            hammer_rhythm_hz: rng.range(1.85, 2.15),
            reach_radius_m: rng.range(0.18, 0.22),
            max_abduction_force_n: rng.range(35.0, 45.0),
            arm_weight_n: rng.range(20.0, 30.0),
            strength_z: rng.normal(),
        }
    }
}

/// Who performs the trial with which arm, under which loading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Profile {
    pub group: Group,
    /// UE-FMA total 0-66; used for the paretic arm only.
    pub ue_fma: u32,
    pub arm_role: ArmRole,
    pub loading_fraction: f64,
    pub traits: PersonTraits,
}

/// Parameters of one arm of the simulated operator, derived by [`ArmParams::derive`] and
/// recorded in full in every recording's `config_json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ArmParams {
    /// The person's traits the parameters were derived from.
    pub traits: PersonTraits,
    /// 0 (none) to 1: `1 - UE-FMA / 66` for a paretic arm, the population's
    /// `nonparetic_share` of it for the nonparetic arm, 0 for able-bodied people.
    pub impairment: f64,
    /// Rate limit of the rhythm generator, Hz (see the module docs): the open-loop ceiling,
    /// lowered by `1 - cap_loss impairment^exponent` and by
    /// `1 - loading (load_base + load_impaired impairment)`, never below the population's
    /// minimum (the hand-tuned population: 1.2, 1.5, 0.05, 1.4 and 1.15 Hz).
    pub rhythm_cap_hz: f64,
    /// First-order low-pass of the motor output, Hz: the population's `motor_cutoff_ratio`
    /// times the rhythm cap (1.5 in the hand-tuned model: it shapes but does not set the
    /// bandwidth).
    pub motor_cutoff_hz: f64,
    /// Visual delay, s (SPEC §1: about 0.2 s).
    pub visual_delay_s: f64,
    /// Haptic delay, s (SPEC §1: shorter than the visual one).
    pub haptic_delay_s: f64,
    /// Haptic tracking bandwidth, Hz: the corner of the roll-off of the felt cue's timing
    /// precision with the ball's rhythm (see `PopulationParams::haptic_bandwidth_hz`).
    pub haptic_bandwidth_hz: f64,
    /// Order of that roll-off.
    pub haptic_rolloff_order: f64,
    /// Fraction of the feedback delay the internal model predicts away.
    pub prediction_fraction: f64,
    /// How far the settling oscillator's own rate sits below the bowl's resonance, as a
    /// fraction of it (see `PopulationParams::tempo_bias`).
    pub tempo_bias: f64,
    /// Phase diffusion of the rhythm generator with visual timing, rad^2/s per Hz of the
    /// rhythm: timing variability grows with the pace (a constant phase error per cycle).
    pub phase_diffusion_visual: f64,
    /// Phase diffusion with haptic timing, rad^2/s per Hz of the rhythm.
    pub phase_diffusion_haptic: f64,
    /// Adler coupling of the oscillator to the predicted ball phase, rad/s per rad.
    pub lock_gain_per_s: f64,
    /// Fraction of the ball's energy removed per ball cycle when locked (the linear limit of
    /// `u = k h theta_dot`, `k = this f0`): the population's, times the person's strength
    /// `exp(strength_spread strength_z)`.
    pub ball_damping_per_cycle: f64,
    /// Third harmonic of the settling push at slow ball rhythms, relative to the fundamental
    /// (see `PopulationParams::push_harmonic`; 0: a sinusoidal push).
    pub push_harmonic: f64,
    /// Ball rhythm at which that harmonic has fallen to half, Hz.
    pub push_harmonic_corner_hz: f64,
    /// How long, in ball periods, the ball must look green before the participant turns to
    /// the targets (the lab's energy formula flickers near the threshold when both axes swing).
    pub settle_dwell_cycles: f64,
    /// The participant's estimate of the robot's inertia, kg.
    pub inertia_estimate_kg: f64,
    /// Arm viscosity while settling the ball, N s/m: keeps the bowl from drifting.
    pub hold_damping_n_s_per_m: f64,
    /// Natural frequency of target reaching, Hz (SPEC §1: a rhythm near 1 Hz).
    pub reach_frequency_hz: f64,
    /// Time constant of the reach plan's lag toward a new target, s (0: a step).
    pub reach_smoothing_s: f64,
    /// Damping ratio of target reaching.
    pub reach_damping_ratio: f64,
    /// Height the arm is held at, m, with a PD of the next two fields.
    pub lift_height_m: f64,
    pub lift_stiffness_n_per_m: f64,
    pub lift_damping_n_s_per_m: f64,
    /// Largest planar force, N (thesis ch. 2: forces rarely exceed 10 N), less the
    /// population's `planar_force_loss` times impairment.
    pub max_planar_force_n: f64,
    /// Maximum shoulder abduction force, N (what calibration measures); `1 - 0.5 impairment`.
    pub max_abduction_force_n: f64,
    /// Weight of the arm on the robot, N.
    pub arm_weight_n: f64,
    /// Reach radius on the table, m (thesis Fig. 3.4: smaller for more severe impairment);
    /// `1 - 0.5 impairment`.
    pub reach_radius_m: f64,
    /// Preferred hammering rhythm, Hz (before the soft cap).
    pub hammer_rhythm_hz: f64,
    /// How far past the nail's head the hammer swing is aimed, m (1.5 cm: a strike through
    /// the nail, stopped by the rendered head).
    pub hammer_follow_through_m: f64,
    /// Motor noise floor after the low-pass, N per axis.
    pub noise_floor_n: f64,
    /// Signal-dependent noise: standard deviation as a fraction of the command.
    pub noise_signal_fraction: f64,
}

impl ArmParams {
    /// The parameters of an arm with `profile` in the default population.
    pub fn derive(profile: &Profile) -> Self {
        Self::derive_with(profile, &Population::default().params)
    }

    /// The parameters of an arm with `profile` in a population with `pop` (every scaling is
    /// documented on [`PopulationParams`]'s fields).
    pub fn derive_with(profile: &Profile, pop: &PopulationParams) -> Self {
        let t = profile.traits;
        let stroke = 1.0 - f64::from(profile.ue_fma.min(MAX_UE_FMA)) / f64::from(MAX_UE_FMA);
        let impairment = match (profile.group, profile.arm_role) {
            (Group::Stroke, ArmRole::Paretic) => stroke,
            (Group::Stroke, ArmRole::Nonparetic) => pop.nonparetic_share * stroke,
            _ => 0.0,
        };
        let loading = profile.loading_fraction.clamp(0.0, 1.0);
        // Mild stroke (impairment < 0.32) is nearly unaffected for exponents above 1 (thesis
        // §3.5.2); loading costs impaired arms the most (thesis Fig. 3.11: "a secondary peak
        // below resonance" under loading at 1.5 Hz).
        let rhythm_cap_hz = (t.open_loop_ceiling_hz
            * (1.0 - pop.cap_loss_at_full_impairment * impairment.powf(pop.cap_loss_exponent))
            * (1.0 - loading * (pop.load_base + pop.load_impaired * impairment)))
            .max(pop.min_rhythm_cap_hz);
        ArmParams {
            traits: t,
            impairment,
            rhythm_cap_hz,
            motor_cutoff_hz: pop.motor_cutoff_ratio * rhythm_cap_hz,
            reach_smoothing_s: pop.reach_smoothing_s,
            visual_delay_s: pop.visual_delay_s * t.delay_scale,
            haptic_delay_s: pop.haptic_delay_s * t.delay_scale,
            haptic_bandwidth_hz: pop.haptic_bandwidth_hz,
            haptic_rolloff_order: pop.haptic_rolloff_order,
            prediction_fraction: pop.prediction_fraction,
            tempo_bias: pop.tempo_bias,
            phase_diffusion_visual: pop.phase_diffusion_visual * t.timing_noise_scale,
            phase_diffusion_haptic: pop.phase_diffusion_haptic * t.timing_noise_scale,
            lock_gain_per_s: std::f64::consts::TAU * pop.lock_gain_hz,
            ball_damping_per_cycle: pop.ball_damping_per_cycle
                * (pop.strength_spread * t.strength_z).exp(),
            push_harmonic: pop.push_harmonic,
            push_harmonic_corner_hz: pop.push_harmonic_corner_hz,
            settle_dwell_cycles: pop.settle_dwell_cycles,
            inertia_estimate_kg: 4.0,
            hold_damping_n_s_per_m: 15.0,
            reach_frequency_hz: pop.reach_frequency_hz * (1.0 - pop.reach_slowing * impairment),
            reach_damping_ratio: 1.0,
            lift_height_m: 0.05,
            lift_stiffness_n_per_m: 300.0,
            lift_damping_n_s_per_m: 50.0,
            max_planar_force_n: pop.max_planar_force_n * (1.0 - pop.planar_force_loss * impairment),
            max_abduction_force_n: t.max_abduction_force_n * (1.0 - 0.5 * impairment),
            arm_weight_n: t.arm_weight_n,
            reach_radius_m: t.reach_radius_m * (1.0 - 0.5 * impairment),
            hammer_rhythm_hz: t.hammer_rhythm_hz,
            hammer_follow_through_m: 0.015,
            noise_floor_n: pop.noise_floor_n,
            noise_signal_fraction: pop.noise_signal_fraction
                * (1.0 + pop.noise_impairment_gain * impairment),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn profile(group: Group, ue_fma: u32, arm_role: ArmRole, loading: f64) -> Profile {
        Profile {
            group,
            ue_fma,
            arm_role,
            loading_fraction: loading,
            traits: PersonTraits::typical(),
        }
    }

    /// The hand-tuned population, whose constants these tests were written for.
    fn tuned(p: &Profile) -> ArmParams {
        ArmParams::derive_with(p, &PopulationParams::thesis_tuned())
    }

    #[test]
    fn the_nonparetic_arm_shares_the_populations_fraction_of_the_impairment() {
        let mut pop = PopulationParams::thesis_tuned();
        pop.nonparetic_share = 0.25;
        let np =
            ArmParams::derive_with(&profile(Group::Stroke, 33, ArmRole::Nonparetic, 0.0), &pop);
        assert!((np.impairment - 0.125).abs() < 1e-12);
        let able = ArmParams::derive_with(
            &profile(Group::AbleBodied, 33, ArmRole::Unaffected, 0.0),
            &pop,
        );
        assert_eq!(able.impairment, 0.0);
        assert!(np.rhythm_cap_hz < able.rhythm_cap_hz);
    }

    #[test]
    fn paretic_arm_is_slower_and_weaker_with_severity_and_loading() {
        let able = tuned(&profile(Group::AbleBodied, 0, ArmRole::Unaffected, 0.0));
        let nonparetic = tuned(&profile(Group::Stroke, 20, ArmRole::Nonparetic, 0.0));
        let mild = tuned(&profile(Group::Stroke, 60, ArmRole::Paretic, 0.0));
        let severe = tuned(&profile(Group::Stroke, 20, ArmRole::Paretic, 0.0));
        let severe_loaded = tuned(&profile(Group::Stroke, 20, ArmRole::Paretic, 0.35));
        assert_eq!(able.rhythm_cap_hz, 4.0);
        assert_eq!(
            nonparetic, able,
            "the nonparetic arm is modelled as unaffected"
        );
        assert!(mild.rhythm_cap_hz > 3.7, "mild stroke nearly unaffected");
        assert!(severe.rhythm_cap_hz < mild.rhythm_cap_hz);
        assert!(severe_loaded.rhythm_cap_hz < severe.rhythm_cap_hz);
        assert!(severe.max_planar_force_n < able.max_planar_force_n);
        let able_fma = tuned(&profile(Group::AbleBodied, 10, ArmRole::Unaffected, 0.0));
        assert_eq!(
            able_fma, able,
            "UE-FMA is ignored for able-bodied participants"
        );
    }

    #[test]
    fn soft_cap_follows_slow_rhythms_and_never_exceeds_the_cap() {
        assert!((soft_cap(1.0, 4.0) - 1.0).abs() < 0.01);
        assert!(soft_cap(4.0, 4.0) < 4.0 && soft_cap(4.0, 4.0) > 3.3);
        assert!((soft_cap(1e6, 4.0) - 4.0).abs() < 1e-6);
        assert_eq!(soft_cap(-1.0, 4.0), 0.0);
    }

    #[test]
    fn person_traits_are_seeded_and_in_range() {
        let a = PersonTraits::drawn(3);
        assert_eq!(a, PersonTraits::drawn(3));
        assert_ne!(a, PersonTraits::drawn(4));
        // Each trait against the range `drawn` draws it from: every draw inside, and the
        // draws reaching both ends (within 1 % of the width), so a test range wider or
        // narrower than the code's would fail.
        type Get = fn(&PersonTraits) -> f64;
        let ranges: [(&str, Get, f64, f64); 7] = [
            ("open_loop_ceiling_hz", |t| t.open_loop_ceiling_hz, 3.3, 4.5),
            ("delay_scale", |t| t.delay_scale, 0.9, 1.1),
            ("timing_noise_scale", |t| t.timing_noise_scale, 0.8, 1.2),
            ("hammer_rhythm_hz", |t| t.hammer_rhythm_hz, 1.85, 2.15),
            ("reach_radius_m", |t| t.reach_radius_m, 0.18, 0.22),
            (
                "max_abduction_force_n",
                |t| t.max_abduction_force_n,
                35.0,
                45.0,
            ),
            ("arm_weight_n", |t| t.arm_weight_n, 20.0, 30.0),
        ];
        let people: Vec<PersonTraits> = (0..2000).map(PersonTraits::drawn).collect();
        for (name, get, lo, hi) in ranges {
            let v: Vec<f64> = people.iter().map(get).collect();
            let (min, max) = v
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
                    (a.min(*x), b.max(*x))
                });
            assert!(
                min >= lo && max < hi,
                "{name}: drawn {min}..{max}, range {lo}..{hi}"
            );
            let slack = 0.01 * (hi - lo);
            assert!(
                min < lo + slack && max > hi - slack,
                "{name}: drawn {min}..{max}"
            );
            // The typical person sits inside every range too.
            let typical = get(&PersonTraits::typical());
            assert!((lo..hi).contains(&typical), "{name}: typical {typical}");
        }
    }
}
