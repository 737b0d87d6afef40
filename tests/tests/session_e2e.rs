//! Clinic sessions end to end through the gateway (issue 12): the shipped protocols of thesis
//! chapters 2 and 3 for simulated participants (trial counts, conditions, breaks, the report),
//! a device in the loop played by a scripted client, and bad input refused by name.

use std::collections::{BTreeMap, BTreeSet};

use dyad_proto::clinic::v1 as pb;
use dyad_proto::common::v1::{BallMotion, Group, Side, Task};
use dyad_proto::device::v1 as dpb;
use dyad_proto::records::v1 as rpb;
use dyad_tests::{Harness, ball_in_bowl_block, clinician};
use tonic::Code;

fn enrol(id: &str, group: Group) -> pb::EnrolParticipantRequest {
    let stroke = group == Group::Stroke;
    pb::EnrolParticipantRequest {
        participant_id: id.into(),
        code: format!("C-{id}"),
        group: group as i32,
        age: 60,
        sex: String::new(),
        dominant_hand: Side::Right as i32,
        affected_side: if stroke { Side::Left as i32 } else { 0 },
        years_since_stroke: if stroke { 2.0 } else { 0.0 },
        ue_fma_total: if stroke { 35 } else { 0 },
    }
}

fn protocol_run(
    session: &str,
    participant: &str,
    protocol: &str,
    visit: u32,
) -> pb::RunSessionRequest {
    pb::RunSessionRequest {
        session_id: session.into(),
        participant_id: participant.into(),
        seed: 7,
        protocol: protocol.into(),
        visit,
        ..Default::default()
    }
}

/// A short user-written protocol: 4 ball-in-bowl trials of one arm, no calibration.
fn short() -> String {
    ball_in_bowl_block("short-block", Some("Four ball-in-bowl trials (tests)"), 1)
}

/// What a RunSession stream showed: the stored rows in order, the other steps, the states.
#[derive(Default, Debug)]
struct Seen {
    rows: Vec<pb::TrialRow>,
    steps: Vec<pb::PlanStep>,
    states: Vec<String>,
}

async fn run(h: &Harness, req: pb::RunSessionRequest) -> (pb::SessionSummary, Seen) {
    let mut clinic = h.clinic().await.unwrap();
    let mut stream = clinic
        .run_session(clinician().request(req))
        .await
        .unwrap()
        .into_inner();
    let mut seen = Seen::default();
    while let Some(ev) = stream.message().await.unwrap() {
        match ev.event.expect("an event") {
            pb::session_event::Event::TrialStored(t) => {
                assert_eq!(
                    ev.done as usize,
                    seen.rows.len() + 1,
                    "progress counts trials"
                );
                seen.rows.push(t);
            }
            pb::session_event::Event::StepDone(s) => seen.steps.push(s.step.unwrap()),
            pb::session_event::Event::StateChanged(c) => seen.states.push(c.state),
            pb::session_event::Event::Summary(s) => return (s, seen),
        }
    }
    panic!("the stream ended without a summary");
}

async fn summary_with_plan(h: &Harness, id: &str) -> pb::SessionSummary {
    h.clinic()
        .await
        .unwrap()
        .get_session_summary(clinician().request(pb::GetSessionSummaryRequest {
            session_id: id.into(),
            include_plan: true,
        }))
        .await
        .unwrap()
        .into_inner()
}

/// Records' trials of a session with the number of scores of each.
async fn stored(h: &Harness, session: &str) -> Vec<(rpb::Trial, usize)> {
    let mut rec = h.records().await.unwrap();
    let trials = rec
        .list_trials(clinician().request(rpb::ListTrialsRequest {
            session_id: session.into(),
        }))
        .await
        .unwrap()
        .into_inner()
        .trials;
    let mut out = Vec::new();
    for t in trials {
        let scores = rec
            .list_scores(clinician().request(rpb::ListScoresRequest {
                trial_id: t.trial_id.clone(),
                session_id: String::new(),
            }))
            .await
            .unwrap()
            .into_inner()
            .scores;
        out.push((t, scores.len()));
    }
    out
}

/// The session report's JSON, written at the session's end.
fn report_json(h: &Harness, session: &str) -> serde_json::Value {
    let html = dyad_gateway::report::report_path(h.dir.path(), session);
    assert!(html.exists(), "no report at {}", html.display());
    let page = std::fs::read_to_string(&html).unwrap();
    assert!(page.contains("<svg"), "the report has its plots");
    let json = std::fs::read_to_string(html.with_extension("json")).unwrap();
    serde_json::from_str(&json).unwrap()
}

/// Report conditions' trial counts, keyed by (task, resonance, haptics, ball, loading, side).
fn report_conditions(report: &serde_json::Value) -> BTreeMap<String, u64> {
    report["conditions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            let k = &c["condition"];
            (
                format!(
                    "{} {} {} {} {} {}",
                    k["task"],
                    k["resonance_hz"],
                    k["haptics"],
                    k["ball"],
                    k["loading_fraction"],
                    k["side"]
                ),
                c["trials"].as_u64().unwrap(),
            )
        })
        .collect()
}

/// Every stored trial once, with its one standard score, as the summary says.
async fn assert_stored_once(h: &Harness, s: &pb::SessionSummary) {
    let st = stored(h, &s.session_id).await;
    assert_eq!(
        st.len(),
        s.planned as usize,
        "{}: records holds every planned trial",
        s.session_id
    );
    let ordinals: BTreeSet<u32> = st.iter().map(|(t, _)| t.ordinal).collect();
    assert_eq!(ordinals.len(), st.len(), "no ordinal twice");
    assert!(st.iter().all(|(_, n)| *n == 1), "one score per trial");
}

fn breaks(plan: &[pb::PlanStep]) -> Vec<u32> {
    plan.iter()
        .filter(|p| p.kind == "break")
        .map(|p| {
            assert!(p.done, "break after {} recorded", p.after_trials);
            p.after_trials
        })
        .collect()
}

#[tokio::test]
async fn chapter_2_protocol_for_a_simulated_able_bodied_participant() {
    let h = Harness::start().await.unwrap();
    let mut clinic = h.clinic().await.unwrap();
    clinic
        .enrol_participant(clinician().request(enrol("AB01", Group::AbleBodied)))
        .await
        .unwrap();
    let (s, seen) = run(
        &h,
        protocol_run("S-AB01", "AB01", "able-bodied-validation", 1),
    )
    .await;
    // 4 resonances x 3 conditions x 6 repetitions, the still ball without haptics 6 times
    // (no resonance): 78 attempts; then 3 open-loop trials.
    assert_eq!((s.planned, s.stored), (81, 81));
    assert_eq!(s.state, "finished");
    assert_eq!(s.status, "completed");
    assert_eq!(seen.rows.len(), 81);
    let bib: Vec<_> = s
        .trials
        .iter()
        .filter(|t| t.task == Task::BallInBowl as i32)
        .collect();
    assert_eq!(bib.len(), 78);
    let open = s
        .trials
        .iter()
        .filter(|t| t.task == Task::OpenLoop as i32)
        .count();
    assert_eq!(open, 3);
    // One arm for the whole session.
    let sides: BTreeSet<i32> = s.trials.iter().map(|t| t.side).collect();
    assert_eq!(sides.len(), 1);
    let moving = BallMotion::Moving as i32;
    let still = BallMotion::Still as i32;
    for f in [0.5, 1.0, 1.5, 2.5] {
        for (ball, haptics) in [(moving, true), (moving, false), (still, true)] {
            let n = bib
                .iter()
                .filter(|t| {
                    t.resonance_hz == f && t.ball == ball && t.haptics == haptics && !t.no_resonance
                })
                .count();
            assert_eq!(n, 6, "{f} Hz ball {ball} haptics {haptics}");
        }
    }
    let no_task = bib
        .iter()
        .filter(|t| t.no_resonance && t.ball == still && !t.haptics)
        .count();
    assert_eq!(no_task, 6);
    // Random order, in sets of 3: the trial order is not the condition order.
    let order: Vec<f64> = bib.iter().map(|t| t.resonance_hz).collect();
    assert!(
        !order.windows(2).all(|w| w[0] <= w[1]),
        "shuffled, not by resonance"
    );
    // Breaks after 27 and 54 attempts; calibration and training before the trials.
    let plan = summary_with_plan(&h, "S-AB01").await.plan;
    assert_eq!(breaks(&plan), [27, 54]);
    assert!(plan.iter().all(|p| p.done));
    let trials_before = |kind: &str| {
        let i = plan.iter().position(|p| p.kind == kind).unwrap();
        plan[..i].iter().filter(|p| p.kind == "trial").count()
    };
    assert_eq!(trials_before("calibration"), 0);
    assert_eq!(trials_before("training"), 0);
    assert_eq!(plan.iter().filter(|p| p.kind == "training").count(), 10);
    let br: Vec<usize> = plan
        .iter()
        .enumerate()
        .filter(|(_, p)| p.kind == "break")
        .map(|(i, _)| plan[..i].iter().filter(|p| p.kind == "trial").count())
        .collect();
    assert_eq!(br, [27, 54], "each break sits after its attempts");
    assert!(seen.steps.iter().any(|p| p.kind == "break"));
    assert!(seen.states.iter().any(|s| s == "running"));
    assert_stored_once(&h, &s).await;
    // The report: every trial, its conditions.
    let report = report_json(&h, "S-AB01");
    assert_eq!(report["counts"]["trials"], 81);
    assert_eq!(report["trials"].as_array().unwrap().len(), 81);
    let conds = report_conditions(&report);
    assert_eq!(conds.values().sum::<u64>(), 81);
    assert_eq!(
        conds.len(),
        14,
        "13 ball-in-bowl cells and open-loop: {conds:?}"
    );
    // The order is reproducible from the seed: the same plan again.
    clinic
        .enrol_participant(clinician().request(enrol("AB02", Group::AbleBodied)))
        .await
        .unwrap();
    let again = clinic
        .start_session(clinician().request(pb::RunSessionRequest {
            schedule_only: true,
            ..protocol_run("S-AB02", "AB02", "able-bodied-validation", 1)
        }))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(again.state, "scheduled");
    let plan2 = summary_with_plan(&h, "S-AB02").await.plan;
    let conds_of = |p: &[pb::PlanStep]| {
        p.iter()
            .map(|s| (s.kind.clone(), s.conditions))
            .collect::<Vec<_>>()
    };
    assert_eq!(conds_of(&plan), conds_of(&plan2));
    h.stop().await.unwrap();
}

#[tokio::test]
async fn chapter_3_protocol_both_visits_for_a_simulated_stroke_participant() {
    let h = Harness::start().await.unwrap();
    let mut clinic = h.clinic().await.unwrap();
    clinic
        .enrol_participant(clinician().request(enrol("ST01", Group::Stroke)))
        .await
        .unwrap();
    // Visit 1: 4 resonances x 2 loadings x 2 arms x 5 repetitions.
    let (v1, _) = run(&h, protocol_run("S-ST01-1", "ST01", "stroke-assessment", 1)).await;
    assert_eq!((v1.planned, v1.stored, v1.visit), (80, 80, 1));
    // Visit 2: 4 repetitions of each, then nail-and-hammer 6 x 2 loadings x 2 arms.
    let (v2, _) = run(&h, protocol_run("S-ST01-2", "ST01", "stroke-assessment", 2)).await;
    assert_eq!((v2.planned, v2.stored, v2.visit), (88, 88, 2));
    for (s, reps) in [(&v1, 5), (&v2, 4)] {
        assert_eq!(s.state, "finished");
        for side in [Side::Left as i32, Side::Right as i32] {
            for f in [0.5, 1.0, 1.5, 2.5] {
                for load in [0.0, 0.35] {
                    let n = s
                        .trials
                        .iter()
                        .filter(|t| {
                            t.task == Task::BallInBowl as i32
                                && t.side == side
                                && t.resonance_hz == f
                                && t.loading_fraction == load
                        })
                        .count();
                    assert_eq!(n, reps, "{} {side} {f} Hz load {load}", s.session_id);
                }
            }
        }
        // Each arm's trials are one run: the arms are tested one after the other.
        let sides: Vec<i32> = s
            .trials
            .iter()
            .filter(|t| t.task == Task::BallInBowl as i32)
            .map(|t| t.side)
            .collect();
        assert_eq!(
            sides.windows(2).filter(|w| w[0] != w[1]).count(),
            1,
            "one change of arm"
        );
        assert_stored_once(&h, s).await;
    }
    let nah: Vec<_> = v2
        .trials
        .iter()
        .filter(|t| t.task == Task::NailAndHammer as i32)
        .collect();
    assert_eq!(nah.len(), 24);
    assert!(nah.iter().all(|t| t.no_resonance));
    // Nail-and-hammer at the end of the second visit.
    let last_bib = v2
        .trials
        .iter()
        .filter(|t| t.task == Task::BallInBowl as i32)
        .map(|t| t.ordinal)
        .max()
        .unwrap();
    assert!(nah.iter().all(|t| t.ordinal > last_bib));
    assert!(v1.trials.iter().all(|t| t.task == Task::BallInBowl as i32));
    // Paretic and nonparetic arms are labelled from the affected side (left).
    assert!(v1.trials.iter().all(|t| (t.side == Side::Left as i32)
        == (t.arm_role == dyad_proto::common::v1::ArmRole::Paretic as i32)));
    let p1 = summary_with_plan(&h, "S-ST01-1").await.plan;
    let p2 = summary_with_plan(&h, "S-ST01-2").await.plan;
    assert_eq!(breaks(&p1), [27, 54]);
    assert_eq!(breaks(&p2), [32, 64]);
    // Calibration of both arms in each visit, stored with what it measured.
    for p in [&p1, &p2] {
        let cal: Vec<_> = p.iter().filter(|s| s.kind == "calibration").collect();
        assert_eq!(cal.len(), 2);
        for c in cal {
            let m: serde_json::Value = serde_json::from_str(&c.result_json).unwrap();
            assert!(m["arm_weight_n"].as_f64().unwrap() > 0.0, "{m}");
            assert!(m["max_abduction_force_n"].as_f64().unwrap() > 0.0, "{m}");
        }
    }
    for (id, n) in [("S-ST01-1", 80), ("S-ST01-2", 88)] {
        let report = report_json(&h, id);
        assert_eq!(report["counts"]["trials"], n);
        let conds = report_conditions(&report);
        assert_eq!(conds.values().sum::<u64>(), n);
        // 16 ball-in-bowl cells (4 x 2 x 2 arms); visit 2 adds 4 nail-and-hammer cells.
        assert_eq!(conds.len(), if n == 80 { 16 } else { 20 }, "{conds:?}");
    }
    h.stop().await.unwrap();
}

/// Plays the robot: for each trial start, replays the forces of `script` (trial id of a
/// simulated session's trial with the same ordinal) in lockstep and reads the frames back.
async fn play_robot(
    mut clinic: pb::clinic_client::ClinicClient<tonic::transport::Channel>,
    scripts: BTreeMap<u32, Vec<[f64; 3]>>,
    trials: usize,
) -> Vec<pb::DeviceTrialEnd> {
    let (tx, rx) = tokio::sync::mpsc::channel::<pb::DeviceMessage>(1024);
    tx.send(pb::DeviceMessage {
        message: Some(pb::device_message::Message::Hello(pb::DeviceHello {
            device_id: "robot-1".into(),
            clock: dpb::Clock::Lockstep as i32,
            left: None,
            right: None,
        })),
    })
    .await
    .unwrap();
    let mut out = clinic
        .attach_device(clinician().request(tokio_stream::wrappers::ReceiverStream::new(rx)))
        .await
        .unwrap()
        .into_inner();
    let mut ends = Vec::new();
    let mut frames = 0usize;
    while let Some(m) = out.message().await.unwrap() {
        match m.message.unwrap() {
            pb::gateway_message::Message::Start(s) => {
                let ordinal: u32 = s
                    .trial_id
                    .rsplit('-')
                    .next()
                    .unwrap()
                    .trim_start_matches('t')
                    .parse()
                    .unwrap();
                let forces = &scripts[&ordinal];
                assert_eq!(
                    s.periods as usize,
                    forces.len(),
                    "a period per recorded sample"
                );
                for (i, f) in forces.iter().enumerate() {
                    tx.send(pb::DeviceMessage {
                        message: Some(pb::device_message::Message::Input(dpb::InteractInput {
                            fx: f[0],
                            fy: f[1],
                            fz: f[2],
                            frame: Some(i as u64),
                            ..Default::default()
                        })),
                    })
                    .await
                    .unwrap();
                }
            }
            pb::gateway_message::Message::Output(o) => {
                if o.frame.is_some() {
                    frames += 1;
                }
            }
            pb::gateway_message::Message::End(e) => {
                ends.push(e);
                if ends.len() == trials {
                    break;
                }
            }
        }
    }
    assert!(frames > 0, "the robot received the simulator's frames");
    ends
}

#[tokio::test]
async fn a_scripted_robot_plays_a_block_and_its_trials_are_stored_and_scored_like_simulated_ones() {
    let h = Harness::start().await.unwrap();
    let mut clinic = h.clinic().await.unwrap();
    clinic
        .enrol_participant(clinician().request(enrol("DV01", Group::AbleBodied)))
        .await
        .unwrap();
    let sim_req = pb::RunSessionRequest {
        session_id: "S-SIM".into(),
        participant_id: "DV01".into(),
        seed: 21,
        protocol_toml: short(),
        ..Default::default()
    };
    let (sim, _) = run(&h, sim_req.clone()).await;
    assert_eq!(sim.stored, 4);
    // The robot's script: the forces the simulated participant produced in each trial.
    let mut rec = h.records().await.unwrap();
    let mut scripts = BTreeMap::new();
    for t in &sim.trials {
        let tr = rec
            .get_trial(clinician().request(rpb::GetTrialRequest {
                trial_id: t.trial_id.clone(),
            }))
            .await
            .unwrap()
            .into_inner();
        let series = tr.series.unwrap();
        let col = |n: &str| {
            series
                .channels
                .iter()
                .find(|c| c.name == n)
                .unwrap()
                .values
                .clone()
        };
        let (fx, fy, fz) = (col("fx"), col("fy"), col("fz"));
        scripts.insert(
            t.ordinal,
            (0..fx.len())
                .map(|i| [fx[i], fy[i], fz[i]])
                .collect::<Vec<_>>(),
        );
    }
    let robot = tokio::spawn(play_robot(h.clinic().await.unwrap(), scripts.clone(), 4));
    // Wait for the device to attach, then run the same block on it.
    let dev_req = pb::RunSessionRequest {
        session_id: "S-DEV".into(),
        device_id: "robot-1".into(),
        ..sim_req
    };
    let (dev, _) = run(&h, dev_req).await;
    let ends = robot.await.unwrap();
    assert!(ends.iter().all(|e| e.complete), "{ends:?}");
    assert_eq!((dev.planned, dev.stored), (4, 4));
    assert_eq!(dev.device_id, "robot-1");
    assert_stored_once(&h, &dev).await;
    // The reference for each robot trial: the device simulator's RunReplay of the same forces
    // with the trial's stored seed and conditions, scored by assessment directly.
    let mut device = h.device().await.unwrap();
    let mut assessment = h.assessment().await.unwrap();
    for (d, s) in dev.trials.iter().zip(&sim.trials) {
        assert_eq!(
            (d.ordinal, d.resonance_hz, d.side),
            (s.ordinal, s.resonance_hz, s.side)
        );
        let stored = rec
            .get_trial(clinician().request(rpb::GetTrialRequest {
                trial_id: d.trial_id.clone(),
            }))
            .await
            .unwrap()
            .into_inner();
        assert_eq!(stored.status, "completed");
        let forces = &scripts[&d.ordinal];
        let mut replay = device
            .run_replay(clinician().request(dpb::RunReplayRequest {
                conditions: stored.conditions,
                forces: Some(dpb::ReplayForces {
                    fx: forces.iter().map(|f| f[0]).collect(),
                    fy: forces.iter().map(|f| f[1]).collect(),
                    fz: forces.iter().map(|f| f[2]).collect(),
                    ..Default::default()
                }),
                seed: stored.seed,
                calibration: None,
                chunk_samples: 0,
            }))
            .await
            .unwrap()
            .into_inner();
        let mut channels: Vec<dyad_proto::common::v1::Channel> = Vec::new();
        while let Some(c) = replay.message().await.unwrap() {
            if let Some(ts) = c.samples {
                if channels.is_empty() {
                    channels = ts.channels;
                } else {
                    for (x, y) in channels.iter_mut().zip(ts.channels) {
                        x.values.extend(y.values);
                    }
                }
            }
        }
        let series = stored.series.unwrap();
        assert_eq!(series.sample_rate_hz, 20.0);
        for name in ["fx", "fy", "lifted", "green", "x", "y"] {
            let got = &series
                .channels
                .iter()
                .find(|c| c.name == name)
                .unwrap()
                .values;
            let want = &channels.iter().find(|c| c.name == name).unwrap().values;
            assert_eq!(got.len(), 600, "{name}");
            let worst = got
                .iter()
                .zip(want)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(worst <= 1e-9, "{name} differs from the replay by {worst}");
        }
        let pick: Vec<_> = channels
            .iter()
            .filter(|c| ["fx", "fy", "lifted", "green"].contains(&c.name.as_str()))
            .cloned()
            .collect();
        let score = assessment
            .score_trial(
                clinician().request(dyad_proto::assessment::v1::ScoreTrialRequest {
                    source: Some(
                        dyad_proto::assessment::v1::score_trial_request::Source::Series(
                            dyad_proto::common::v1::TimeSeries {
                                sample_rate_hz: 20.0,
                                start_time_s: 0.0,
                                channels: pick,
                            },
                        ),
                    ),
                    task_frequency_hz: d.resonance_hz,
                    window_hz: 0.4,
                    omit_spectrum: true,
                    ..Default::default()
                }),
            )
            .await
            .unwrap()
            .into_inner();
        assert!(
            (d.energy_at_resonance - score.energy_at_resonance).abs() < 1e-12,
            "stored {} vs reference {}",
            d.energy_at_resonance,
            score.energy_at_resonance
        );
        assert_eq!(d.excluded, score.excluded);
    }
    report_json(&h, "S-DEV");
    h.stop().await.unwrap();
}

#[tokio::test]
async fn bad_input_is_refused_clearly() {
    let h = Harness::start().await.unwrap();
    let mut clinic = h.clinic().await.unwrap();
    clinic
        .enrol_participant(clinician().request(enrol("BI01", Group::AbleBodied)))
        .await
        .unwrap();
    let start = |req: pb::RunSessionRequest| {
        let mut c = clinic.clone();
        async move { c.start_session(clinician().request(req)).await }
    };
    // An invalid protocol file: refused with its line and reason, nothing stored.
    let bad = short().replace("window_hz = 0.4", "window_hz = 9");
    let e = start(pb::RunSessionRequest {
        session_id: "S-BAD".into(),
        participant_id: "BI01".into(),
        protocol_toml: bad,
        ..Default::default()
    })
    .await
    .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument, "{e:?}");
    assert!(
        e.message().contains("line 3") && e.message().contains("window_hz = 9"),
        "{}",
        e.message()
    );
    let e = h
        .clinic()
        .await
        .unwrap()
        .get_session_summary(clinician().request(pb::GetSessionSummaryRequest {
            session_id: "S-BAD".into(),
            include_plan: false,
        }))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound, "{e:?}");
    // Unknown protocol name, unknown visit.
    let e = start(protocol_run("S-X", "BI01", "no-such-protocol", 1))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().contains("no-such-protocol"), "{}", e.message());
    let e = start(protocol_run("S-X", "BI01", "able-bodied-validation", 3))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().contains("visit"), "{}", e.message());
    // Unknown participant.
    let e = start(protocol_run("S-X", "NOBODY", "able-bodied-validation", 1))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound, "{e:?}");
    // A protocol for another group.
    let e = start(protocol_run("S-X", "BI01", "stroke-assessment", 1))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");
    // Unknown session ids.
    for id in ["S-NONE"] {
        let mut c = clinic.clone();
        let e = c
            .watch_session(clinician().request(pb::WatchSessionRequest {
                session_id: id.into(),
            }))
            .await
            .map(drop)
            .unwrap_err();
        assert_eq!(e.code(), Code::NotFound);
        let e = c
            .pause_session(clinician().request(pb::SessionControlRequest {
                session_id: id.into(),
                reason: String::new(),
            }))
            .await
            .unwrap_err();
        assert_eq!(e.code(), Code::NotFound);
        let e = c
            .resume_session(clinician().request(pb::SessionControlRequest {
                session_id: id.into(),
                reason: String::new(),
            }))
            .await
            .unwrap_err();
        assert_eq!(e.code(), Code::NotFound);
    }
    let e = clinic
        .clone()
        .get_session_summary(clinician().request(pb::GetSessionSummaryRequest {
            session_id: "bad id!".into(),
            include_plan: false,
        }))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().contains("session_id"), "{}", e.message());
    // Resuming a finished session.
    let short = pb::RunSessionRequest {
        session_id: "S-DONE".into(),
        participant_id: "BI01".into(),
        protocol_toml: short(),
        ..Default::default()
    };
    let (done, _) = run(&h, short.clone()).await;
    assert_eq!(done.state, "finished");
    let e = start(short.clone()).await.unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");
    assert!(e.message().contains("finished"), "{}", e.message());
    let e = clinic
        .clone()
        .resume_session(clinician().request(pb::SessionControlRequest {
            session_id: "S-DONE".into(),
            reason: String::new(),
        }))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition);
    assert_eq!(stored(&h, "S-DONE").await.len(), 4, "nothing run twice");
    // Two running sessions on one device: the first waits for its robot, the second is
    // refused.
    let on_robot = |id: &str| pb::RunSessionRequest {
        session_id: id.into(),
        device_id: "robot-9".into(),
        deadline_s: 600.0,
        ..short.clone()
    };
    let first = start(on_robot("S-R1")).await.unwrap().into_inner();
    assert_ne!(first.state, "finished");
    let e = start(on_robot("S-R2")).await.unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");
    assert!(
        e.message().contains("robot-9") && e.message().contains("S-R1"),
        "{}",
        e.message()
    );
    // Once the first is aborted the device is free.
    clinic
        .clone()
        .abort_session(clinician().request(pb::SessionControlRequest {
            session_id: "S-R1".into(),
            reason: "test over".into(),
        }))
        .await
        .unwrap();
    let mut aborted = String::new();
    for _ in 0..100 {
        aborted = summary_with_plan(&h, "S-R1").await.state;
        if aborted == "aborted" {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    }
    assert_eq!(aborted, "aborted");
    let second = start(pb::RunSessionRequest {
        schedule_only: true,
        ..on_robot("S-R2")
    })
    .await
    .unwrap()
    .into_inner();
    assert_eq!(second.state, "scheduled");
    h.stop().await.unwrap();
}
