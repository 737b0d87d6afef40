//! Whole-trial tests: the recording's shape, determinism, `config_json`, validation, and that
//! the simulated participant plays the task.

use dyad_kit::Error;

use dyad_proto::study::RESONANCES_HZ;

use crate::domain::*;
use crate::trial::*;

fn able_bodied(resonance_hz: f64, haptics: bool, seed: u64) -> TrialSpec {
    TrialSpec::new(
        Conditions {
            task: TaskKind::BallInBowl,
            resonance_hz,
            haptics,
            ball: BallMotion::Moving,
            side: Side::Right,
            arm_role: ArmRole::Unaffected,
            loading_fraction: 0.0,
            duration_s: 0.0,
        },
        ParticipantSpec {
            group: Group::AbleBodied,
            ue_fma: 0,
            seed,
            person_seed: None,
        },
    )
}

fn paretic(resonance_hz: f64, ue_fma: u32, loading_fraction: f64, seed: u64) -> TrialSpec {
    let mut spec = able_bodied(resonance_hz, true, seed);
    spec.participant.group = Group::Stroke;
    spec.participant.ue_fma = ue_fma;
    spec.conditions.arm_role = ArmRole::Paretic;
    spec.conditions.side = Side::Left;
    spec.conditions.loading_fraction = loading_fraction;
    spec
}

fn channel<'a>(rec: &'a Recording, name: &str) -> &'a [f64] {
    rec.channel(name)
        .unwrap_or_else(|| panic!("no channel {name}"))
}

/// Valid seconds and energy@frequency at the study's four resonances (window +-0.3 Hz,
/// the stroke study's), by SPEC §3's standard method as the assessment library computes it.
fn valid_time_and_energy_at(rec: &Recording, resonance_hz: f64) -> (f64, [f64; 4]) {
    let input = dyad_assessment::Input {
        sample_rate_hz: rec.sample_rate_hz,
        fx: channel(rec, "fx"),
        fy: channel(rec, "fy"),
        lifted: rec.channel("lifted"),
        green: rec.channel("green"),
    };
    let params = dyad_assessment::Params::resonant(resonance_hz, 0.6);
    let score = dyad_assessment::score(&input, &params, dyad_assessment::Method::Standard)
        .unwrap_or_else(|e| panic!("score: {e}"));
    assert_eq!(score.excluded, None, "{:?}", rec.summary);
    let at = score.energy_at_frequency;
    for ((f, e), want) in at.iter().zip(RESONANCES_HZ) {
        assert_eq!(*f, want);
        assert!(
            e.is_finite() && (0.0..=1.0 + 1e-12).contains(e),
            "{f} Hz: {e}"
        );
    }
    (score.valid_seconds, at.map(|(_, e)| e))
}

#[test]
fn recording_has_the_documented_shape() {
    let rec = run_trial(&able_bodied(1.0, true, 1)).unwrap();
    assert_eq!(rec.sample_rate_hz, 20.0);
    assert_eq!(rec.physics_rate_hz, 1000.0);
    assert_eq!(rec.spec.conditions.duration_s, 30.0, "default filled in");
    assert_eq!(rec.len(), 600);
    let names: Vec<&str> = rec.channels.iter().map(|c| c.name).collect();
    let expected: Vec<&str> = CHANNELS.iter().map(|(n, _)| *n).collect();
    assert_eq!(names, expected);
    for c in &rec.channels {
        assert_eq!(c.values.len(), 600, "{}", c.name);
        assert!(c.values.iter().all(|v| v.is_finite()), "{}", c.name);
    }
    for mask in ["lifted", "green"] {
        assert!(
            channel(&rec, mask).iter().all(|v| *v == 0.0 || *v == 1.0),
            "{mask}"
        );
    }
    for (k, t) in channel(&rec, "t").iter().enumerate() {
        assert_eq!(*t, k as f64 / 20.0);
    }
    let score = channel(&rec, "score");
    assert!(score.windows(2).all(|w| w[1] == w[0] || w[1] == w[0] + 1.0));
    assert_eq!(score.last().copied(), Some(f64::from(rec.summary.score)));
    let lifted_s = channel(&rec, "lifted").iter().sum::<f64>() / 20.0;
    assert_eq!(rec.summary.lifted_s, lifted_s);
    // Haptics on: 0.5 N whenever the ball is off the bottom.
    let (hx, hy) = (channel(&rec, "haptic_fx"), channel(&rec, "haptic_fy"));
    assert!(
        hx.iter()
            .zip(hy)
            .all(|(x, y)| (x.hypot(*y) - 0.5).abs() < 1e-9)
    );
    // The energy channel is the ball's energy from the recorded angles (SPEC §1).
    let h = crate::ball_in_bowl::length_for_resonance(1.0);
    let (tx, ty) = (channel(&rec, "ball_theta_x"), channel(&rec, "ball_theta_y"));
    let (wx, wy) = (channel(&rec, "ball_omega_x"), channel(&rec, "ball_omega_y"));
    for i in (0..600).step_by(37) {
        let e = 9.81 * h * (1.0 - tx[i].cos() * ty[i].cos())
            + 0.5 * h * h * (wx[i].powi(2) + wy[i].powi(2));
        assert!((channel(&rec, "ball_energy")[i] - e).abs() < 1e-12);
        assert_eq!(
            channel(&rec, "green")[i],
            if e < 0.3 * 9.81 * h { 1.0 } else { 0.0 }
        );
    }
}

#[test]
fn durations_and_physics_rates_set_the_length() {
    let mut spec = able_bodied(1.5, false, 2);
    spec.conditions.duration_s = 2.5;
    spec.physics_rate_hz = 2000.0;
    let rec = run_trial(&spec).unwrap();
    assert_eq!(rec.len(), 50);
    assert_eq!(rec.physics_rate_hz, 2000.0);
    // Haptics off: nothing rendered.
    assert!(channel(&rec, "haptic_fx").iter().all(|v| *v == 0.0));
}

#[test]
fn same_seed_same_recording_other_seed_differs() {
    let a = run_trial(&able_bodied(1.0, true, 7)).unwrap();
    let b = run_trial(&able_bodied(1.0, true, 7)).unwrap();
    let c = run_trial(&able_bodied(1.0, true, 8)).unwrap();
    assert_eq!(a, b);
    assert_ne!(channel(&a, "fx"), channel(&c, "fx"));
    assert_ne!(channel(&a, "target_x"), channel(&c, "target_x"));
    assert_ne!(
        a.config_json, c.config_json,
        "the seed is in the configuration"
    );
}

#[test]
fn config_json_records_seed_and_every_model_parameter() {
    let rec = run_trial(&paretic(1.5, 30, 0.35, 99)).unwrap();
    let v: serde_json::Value = serde_json::from_str(&rec.config_json).unwrap();
    assert_eq!(v["seed"], 99);
    assert_eq!(v["simulator_version"], crate::SIMULATOR_VERSION);
    assert_eq!(v["spec"]["conditions"]["arm_role"], "paretic");
    assert_eq!(v["task_config"]["robot"]["mass_kg"], 4.0);
    assert_eq!(v["task_config"]["ball"]["resonance_hz"], 1.5);
    let params = &v["participant_model"]["params"];
    let expected = serde_json::to_value(rec.spec.participant_params()).unwrap();
    // serde_json's default float parsing may differ in the last bit: compare closely.
    let (got, want) = (params.as_object().unwrap(), expected.as_object().unwrap());
    assert_eq!(got.len(), want.len());
    for (k, w) in want {
        match (got[k].as_f64(), w.as_f64()) {
            (Some(g), Some(w)) => assert!((g - w).abs() <= 1e-12 * w.abs().max(1.0), "{k}"),
            _ => assert_eq!(&got[k].to_string(), &w.to_string(), "{k}"),
        }
    }
    assert!(params["rhythm_cap_hz"].as_f64().is_some_and(|f| f < 4.0));
    // Loading: 35 % of the participant's own measured maximum abduction force.
    let max_abd = v["setup"]["calibration"]["max_abduction_force_n"]
        .as_f64()
        .unwrap();
    let load = v["task_config"]["loading_force_n"].as_f64().unwrap();
    assert!((load - 0.35 * max_abd).abs() < 1e-12);
    assert_eq!(v["setup"]["loading_force_n"].as_f64(), Some(load));
}

#[test]
fn still_ball_starts_at_rest_and_moving_ball_starts_kicked() {
    let mut spec = able_bodied(1.0, false, 3);
    spec.conditions.ball = BallMotion::Still;
    let still = run_trial(&spec).unwrap();
    assert!(
        still.summary.score >= 5,
        "targets collected with a still ball: {:?}",
        still.summary
    );
    // The still ball rests for the whole trial (thesis §2.2) and is never in play, so
    // the green mask is 0 throughout and the standard method keeps every lifted sample.
    assert!(channel(&still, "ball_energy").iter().all(|e| *e == 0.0));
    assert!(channel(&still, "green").iter().all(|g| *g == 0.0));
    let moving = run_trial(&able_bodied(1.0, false, 3)).unwrap();
    assert_eq!(channel(&moving, "green")[0], 0.0);
    assert!(
        (channel(&moving, "ball_theta_x")[0].hypot(channel(&moving, "ball_theta_y")[0])
            - std::f64::consts::PI / 3.5)
            .abs()
            < 1e-12
    );
}

#[test]
fn simulated_participant_plays_the_task_at_every_resonance() {
    // SPEC §1 first-cut goals: the arm stays lifted, targets are collected at 0.5-1.5 Hz,
    // there is enough valid time to score (SPEC §3: 1.25 s), and the force spectrum
    // peaks at the task's resonance (thesis H1).
    for haptics in [true, false] {
        for (i, f0) in RESONANCES_HZ.into_iter().enumerate() {
            let rec = run_trial(&able_bodied(f0, haptics, 21)).unwrap();
            let what = format!("f0 {f0} haptics {haptics}: {:?}", rec.summary);
            let (valid_s, energy) = valid_time_and_energy_at(&rec, f0);
            assert!(valid_s > 1.25, "{what}: valid {valid_s} s");
            assert!(rec.summary.lifted_s > 0.8 * 30.0, "{what}");
            if haptics && f0 <= 1.5 {
                assert!(rec.summary.score >= 1, "{what}");
            }
            // The spectral trends are checked through the assessment library by
            // tests/calibration.rs; here only that the resonance stands out at all.
            assert!(energy[i] > 0.1, "{what}: energy@resonance {energy:?}");
        }
    }
}

#[test]
fn paretic_arm_under_loading_still_plays() {
    for f0 in [1.0, 2.5] {
        let rec = run_trial(&paretic(f0, 25, 0.35, 5)).unwrap();
        let what = format!("f0 {f0}: {:?}", rec.summary);
        assert!(rec.summary.lifted_s > 0.8 * 30.0, "{what}");
        assert!(rec.summary.score >= 1, "{what}");
        let (valid_s, _) = valid_time_and_energy_at(&rec, f0);
        assert!(valid_s > 1.25, "{what}");
        // The participant carries the load: mean fz while lifted is about the load.
        let load = 0.35 * rec.spec.participant_params().max_abduction_force_n;
        let fz = channel(&rec, "fz");
        let lifted = channel(&rec, "lifted");
        let (sum, n) = fz
            .iter()
            .zip(lifted)
            .filter(|(_, l)| **l == 1.0)
            .fold((0.0, 0.0), |(s, n), (f, _)| (s + f, n + 1.0));
        assert!(
            (sum / n - load).abs() < 1.0,
            "{what}: mean fz {} vs load {load}",
            sum / n
        );
    }
}

fn assert_invalid(spec: &TrialSpec, field: &str) {
    match run_trial(spec) {
        Err(Error::InvalidArgument(msg)) => {
            assert!(msg.starts_with(&format!("{field} = ")), "{msg}");
        }
        other => panic!("{field}: expected InvalidArgument, got {other:?}"),
    }
}

#[test]
fn validation_errors_name_the_field() {
    let ok = able_bodied(1.0, false, 0);
    for f0 in [0.0, -1.0, 5.0, f64::NAN, f64::INFINITY] {
        let mut s = ok.clone();
        s.conditions.resonance_hz = f0;
        assert_invalid(&s, "conditions.resonance_hz");
    }
    let mut s = ok.clone();
    s.conditions.resonance_hz = 5.0;
    assert_eq!(
        run_trial(&s).err().map(|e| e.to_string()),
        Some("conditions.resonance_hz = 5: must be in (0, 4] Hz".to_string())
    );
    for d in [-1.0, 600.5, f64::NAN, 0.01] {
        let mut s = ok.clone();
        s.conditions.duration_s = d;
        assert_invalid(&s, "conditions.duration_s");
    }
    for l in [-0.1, 1.0, 2.0, f64::NAN] {
        let mut s = ok.clone();
        s.conditions.loading_fraction = l;
        assert_invalid(&s, "conditions.loading_fraction");
    }
    let mut s = paretic(1.0, 67, 0.0, 0);
    assert_invalid(&s, "participant.ue_fma");
    s.participant.ue_fma = 66;
    assert!(run_trial(&s).is_ok(), "66 is the maximum");
    let mut s = ok.clone();
    s.conditions.arm_role = ArmRole::Paretic;
    assert_invalid(&s, "conditions.arm_role");
    let mut s = paretic(1.0, 30, 0.0, 0);
    s.conditions.arm_role = ArmRole::Unaffected;
    assert_invalid(&s, "conditions.arm_role");
    for r in [999.0, 1010.0, 1e9, f64::NAN] {
        let mut s = ok.clone();
        s.physics_rate_hz = r;
        assert_invalid(&s, "physics_rate_hz");
    }
    // Edges that are accepted.
    let mut s = ok.clone();
    s.conditions.resonance_hz = 4.0;
    s.conditions.duration_s = 1.0;
    s.conditions.loading_fraction = 0.35;
    assert!(run_trial(&s).is_ok());
}
