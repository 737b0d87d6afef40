use super::plan::{Step, expand, trial_count};
use super::*;
use dyad_proto::common::v1::{ArmRole, Side};

const AB: [(Side, ArmRole); 2] = [
    (Side::Left, ArmRole::Unaffected),
    (Side::Right, ArmRole::Unaffected),
];
const STROKE: [(Side, ArmRole); 2] = [
    (Side::Left, ArmRole::Paretic),
    (Side::Right, ArmRole::Nonparetic),
];

fn shipped(name: &str) -> Protocol {
    Protocol::shipped(name).unwrap().unwrap()
}

fn trials(steps: &[Step]) -> Vec<(u32, plan::Conditions, bool)> {
    steps
        .iter()
        .filter_map(|s| match s {
            Step::Trial {
                ordinal,
                conditions,
                no_resonance,
                ..
            } => Some((*ordinal, *conditions, *no_resonance)),
            _ => None,
        })
        .collect()
}

#[test]
fn chapter_2_is_78_attempts_with_breaks_after_27_and_54_and_the_open_loop_test_last() {
    let p = shipped("able-bodied-validation");
    assert_eq!(p.group, Some(Group::AbleBodied));
    assert_eq!(p.visits.len(), 1);
    let steps = expand(&p, 1, 7, AB).unwrap();
    let t = trials(&steps);
    // 78 ball-in-bowl attempts, then the three open-loop efforts.
    assert_eq!(t.len(), 81);
    let bib: Vec<_> = t
        .iter()
        .filter(|x| x.1.task == Task::BallInBowl as i32)
        .collect();
    assert_eq!(bib.len(), 78);
    assert!(
        t[78..]
            .iter()
            .all(|x| x.1.task == Task::OpenLoop as i32 && x.1.duration_s == 10.0)
    );
    // One arm for the whole visit.
    let sides: std::collections::HashSet<i32> = t.iter().map(|x| x.1.side).collect();
    assert_eq!(sides.len(), 1);
    // 6 of each (condition, frequency); the still ball without haptics 6 times, unscored at
    // a resonance.
    for (ball, haptics) in [
        (BallMotion::Moving, true),
        (BallMotion::Moving, false),
        (BallMotion::Still, true),
    ] {
        for f in [0.5, 1.0, 1.5, 2.5] {
            let n = bib
                .iter()
                .filter(|x| {
                    x.1.ball == ball as i32
                        && x.1.haptics == haptics
                        && x.1.resonance_hz == f
                        && !x.2
                })
                .count();
            assert_eq!(n, 6, "{ball:?} haptics={haptics} {f} Hz");
        }
    }
    let free: Vec<_> = bib.iter().filter(|x| x.2).collect();
    assert_eq!(free.len(), 6);
    assert!(
        free.iter()
            .all(|x| x.1.ball == BallMotion::Still as i32 && !x.1.haptics)
    );
    // Two sets of 39: each set holds 3 of every cell.
    for set in [&bib[..39], &bib[39..]] {
        let n = set
            .iter()
            .filter(|x| {
                x.1.ball == BallMotion::Moving as i32 && x.1.haptics && x.1.resonance_hz == 2.5
            })
            .count();
        assert_eq!(n, 3);
    }
    let breaks: Vec<u32> = steps
        .iter()
        .filter_map(|s| match s {
            Step::Break {
                after_trials,
                minutes,
            } => {
                assert_eq!(*minutes, 5.0);
                Some(*after_trials)
            }
            _ => None,
        })
        .collect();
    assert_eq!(breaks, vec![27, 54]);
    // Calibration then 10 training attempts come first.
    assert!(matches!(steps[0], Step::Calibration { .. }));
    assert_eq!(
        steps
            .iter()
            .take_while(|s| !matches!(s, Step::Trial { .. }))
            .count(),
        11
    );
    // Ordinals run 0..81 in order.
    assert!(t.iter().enumerate().all(|(i, x)| x.0 == i as u32));
}

#[test]
fn chapter_3_splits_9_repetitions_5_then_4_and_ends_visit_2_with_nail_and_hammer() {
    let p = shipped("stroke-assessment");
    assert_eq!(p.visits.len(), 2);
    let v1 = trials(&expand(&p, 1, 11, STROKE).unwrap());
    let v2 = trials(&expand(&p, 2, 11, STROKE).unwrap());
    assert_eq!(v1.len(), 80);
    assert_eq!(v2.len(), 64 + 24);
    for (visit, reps) in [(&v1, 5), (&v2, 4)] {
        for side in [Side::Left, Side::Right] {
            for load in [0.0, 0.35] {
                for f in [0.5, 1.0, 1.5, 2.5] {
                    let n = visit
                        .iter()
                        .filter(|x| {
                            x.1.task == Task::BallInBowl as i32
                                && x.1.side == side as i32
                                && x.1.loading_fraction == load
                                && x.1.resonance_hz == f
                        })
                        .count();
                    assert_eq!(n, reps);
                }
            }
        }
    }
    let nh: Vec<_> = v2
        .iter()
        .filter(|x| x.1.task == Task::NailAndHammer as i32)
        .collect();
    assert_eq!(nh.len(), 24);
    assert!(
        v2[64..]
            .iter()
            .all(|x| x.1.task == Task::NailAndHammer as i32 && x.2)
    );
    for side in [Side::Left, Side::Right] {
        for load in [0.0, 0.35] {
            let n = nh
                .iter()
                .filter(|x| x.1.side == side as i32 && x.1.loading_fraction == load)
                .count();
            assert_eq!(n, 6);
        }
    }
    // Arms one after the other, the same starting arm on both visits.
    assert!(v1[..40].iter().all(|x| x.1.side == v1[0].1.side));
    assert!(v1[40..].iter().all(|x| x.1.side != v1[0].1.side));
    assert_eq!(v1[0].1.side, v2[0].1.side);
    // The starting arm is drawn from the seed: both arms start for some seed.
    let starts: std::collections::HashSet<i32> = (0..16)
        .map(|seed| trials(&expand(&p, 1, seed, STROKE).unwrap())[0].1.side)
        .collect();
    assert_eq!(starts.len(), 2);
    assert!(expand(&p, 3, 11, STROKE).is_none());
    assert!(expand(&p, 0, 11, STROKE).is_none());
}

#[test]
fn the_order_is_reproducible_from_the_seed() {
    let p = shipped("stroke-assessment");
    let a = expand(&p, 1, 5, STROKE).unwrap();
    assert_eq!(a, expand(&p, 1, 5, STROKE).unwrap());
    assert_ne!(a, expand(&p, 1, 6, STROKE).unwrap());
    assert_eq!(trial_count(&a), 80);
    // The plan survives its stored JSON form.
    let json = serde_json::to_string(&a).unwrap();
    let back: Vec<Step> = serde_json::from_str(&json).unwrap();
    assert_eq!(a, back);
}

fn problems(text: &str) -> Vec<(usize, String)> {
    Protocol::parse(text, "protocol file")
        .unwrap_err()
        .problems
        .into_iter()
        .map(|p| (p.line, p.reason))
        .collect()
}

const GOOD: &str = r#"name = "mine"
[[visit]]
arms = "both"
[[visit.step]]
kind = "trials"
task = "ball-in-bowl"
resonances_hz = [1.0, 2.0]
"#;

#[test]
fn a_user_protocol_loads_and_expands() {
    let p = Protocol::parse(GOOD, "protocol file").unwrap();
    assert_eq!(p.source, GOOD);
    let steps = expand(&p, 1, 1, AB).unwrap();
    assert_eq!(trial_count(&steps), 4);
}

#[test]
fn every_error_is_reported_with_its_line_and_reason() {
    let bad = r#"name = "bad one"
window_hz = 9
[[visit]]
arms = "three"
breaks_after = [3, 2, 400]
[[visit.step]]
kind = "trials"
task = "ball-in-bowl"
resonances_hz = [1.0, 4.5]
sets = 0
conditions = [ { ball = "rolling" }, { loading = 1.5 } ]
[[visit.step]]
kind = "nap"
[[visit.step]]
kind = "trials"
task = "nail-and-hammer"
resonances_hz = [1.0]
"#;
    let p = problems(bad);
    let at = |line: usize, needle: &str| {
        assert!(
            p.iter().any(|(l, r)| *l == line && r.contains(needle)),
            "no problem {needle:?} at line {line} in {p:?}"
        )
    };
    at(1, "name = \"bad one\"");
    at(2, "window_hz = 9: must be in (0, 4]");
    at(
        4,
        "arms = \"three\": must be one of one-random, both, both-random-start",
    );
    at(5, "breaks_after[1] = 2");
    at(5, "breaks_after[2] = 400");
    at(9, "resonances_hz[1] = 4.5: must be in (0, 4]");
    at(10, "sets = 0: must be 1-20");
    at(11, "ball = \"rolling\": must be one of moving, still");
    at(11, "loading = 1.5: must be in [0, 1)");
    at(13, "kind = \"nap\"");
    at(17, "only ball-in-bowl has a resonance");
    // Lines ascend, so a reader fixes the file top to bottom.
    assert!(p.windows(2).all(|w| w[0].0 <= w[1].0));
    let msg = Protocol::parse(bad, "protocol file")
        .unwrap_err()
        .to_string();
    assert!(
        msg.starts_with("protocol file is invalid: line 1: "),
        "{msg}"
    );
}

#[test]
fn syntax_unknown_keys_and_wrong_types_name_their_line() {
    let p = problems("name = \"x\"\n[[visit]]\narms = \"both\"\nspeed = 3\n");
    assert_eq!(p.len(), 1);
    assert_eq!(p[0].0, 4, "{p:?}");
    assert!(p[0].1.contains("speed"), "{p:?}");
    let p = problems(
        "name = \"x\"\n[[visit]]\narms = \"both\"\n[[visit.step]]\nkind = \"training\"\ntask = \"ball-in-bowl\"\nattempts = \"ten\"\n",
    );
    assert_eq!(p[0].0, 7, "{p:?}");
    let p = problems("name = \"x\"\n[[visit]\n");
    assert_eq!(p[0].0, 2, "{p:?}");
    let p = problems("name = \"x\"\n");
    assert!(p[0].1.contains("no [[visit]]"), "{p:?}");
    // A misplaced key is refused, not ignored.
    let p = problems(
        "name = \"x\"\n[[visit]]\narms = \"both\"\n[[visit.step]]\nkind = \"calibration\"\nmeasure = [\"arm-weight\"]\nattempts = 3\n",
    );
    assert!(
        p.iter()
            .any(|(l, r)| *l == 4 && r.contains("takes no attempts")),
        "{p:?}"
    );
}

#[test]
fn the_shipped_files_in_the_repo_are_the_embedded_ones() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../protocols");
    for (name, text) in SHIPPED {
        let on_disk = std::fs::read_to_string(dir.join(format!("{name}.toml"))).unwrap();
        assert_eq!(on_disk, text);
        assert_eq!(shipped(name).name, name);
    }
}

#[test]
fn a_block_with_assist_as_needed_passes_it_into_its_haptic_trials() {
    let text = r#"name = "assisted"
[[visit]]
arms = "one-random"
[[visit.step]]
kind = "trials"
task = "ball-in-bowl"
resonances_hz = [1.0, 2.5]
conditions = [ { haptics = true }, { haptics = false } ]
[visit.step.assist]
target = 0.6
window_hz = 0.6
min_level = 0.2
"#;
    let p = Protocol::parse(text, "protocol file").unwrap();
    let steps = expand(&p, 1, 3, AB).unwrap();
    let mut with = 0;
    for s in &steps {
        if let Step::Trial {
            conditions, assist, ..
        } = s
        {
            assert_eq!(assist.is_some(), conditions.haptics);
            if let Some(a) = assist {
                with += 1;
                let c = a.to_proto();
                assert_eq!((c.target, c.window_hz, c.min_level), (0.6, 0.6, Some(0.2)));
                assert_eq!(
                    (c.max_level, c.initial_level, c.window_s),
                    (None, None, 0.0)
                );
            }
        }
    }
    assert_eq!(with, 2);
    // Stored plans round-trip, and plans stored without the option still load.
    let json = serde_json::to_string(&steps).unwrap();
    assert_eq!(serde_json::from_str::<Vec<Step>>(&json).unwrap(), steps);
    let old = r#"[{"kind":"trial","ordinal":0,"conditions":{"task":1,"resonance_hz":1.0,"haptics":true,"ball":1,"side":1,"arm_role":1,"loading_fraction":0.0,"duration_s":30.0},"no_resonance":false}]"#;
    let old: Vec<Step> = serde_json::from_str(old).unwrap();
    assert!(matches!(old[0], Step::Trial { assist: None, .. }));
}

#[test]
fn bad_assist_settings_are_refused_with_their_line() {
    let text = r#"name = "assisted"
[[visit]]
arms = "one-random"
[[visit.step]]
kind = "trials"
task = "ball-in-bowl"
resonances_hz = [1.0]
[visit.step.assist]
target = 1.5
max_rate_per_s = -1
min_level = 0.8
max_level = 0.3
[[visit.step]]
kind = "trials"
task = "nail-and-hammer"
[visit.step.assist]
target = 0.5
"#;
    let p = problems(text);
    let at = |line: usize, needle: &str| {
        assert!(
            p.iter().any(|(l, r)| *l == line && r.contains(needle)),
            "no problem {needle:?} at line {line} in {p:?}"
        )
    };
    at(9, "assist.target = 1.5: must be in (0, 1)");
    at(10, "assist.max_rate_per_s = -1");
    at(12, "assist.max_level = 0.3: below min_level = 0.8");
    // The table's own problems name its header or its first line.
    assert!(
        p.iter()
            .any(|(l, r)| (15..=16).contains(l)
                && r.contains("only ball-in-bowl has haptics to assist")),
        "{p:?}"
    );
}
