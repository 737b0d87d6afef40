//! CSV export, checked by an independent parser: Python's csv module
//! (`scripts/csv_to_json.py`) reads what the stream produced, and every field is compared with
//! what ListTrials / ListScores return (floats bit for bit).

use std::path::Path;

use serde_json::Value;
use tokio_stream::StreamExt as _;

use super::*;

/// Everything the export of `req` streams, as `caller`, and how many chunks it came in.
async fn export(
    svc: &RecordsService,
    caller: &Caller,
    req: pb::ExportCsvRequest,
) -> std::result::Result<(Vec<u8>, usize), tonic::Status> {
    let mut stream = svc.export_csv(caller.request(req)).await?.into_inner();
    let (mut bytes, mut chunks) = (Vec::new(), 0);
    while let Some(chunk) = stream.next().await {
        bytes.extend(chunk?.data);
        chunks += 1;
    }
    Ok((bytes, chunks))
}

fn request(session: &str, participant: &str, what: &str) -> pb::ExportCsvRequest {
    pb::ExportCsvRequest {
        session_id: session.into(),
        participant_id: participant.into(),
        what: what.into(),
    }
}

/// The CSV parsed by Python's csv module: (header, rows as JSON objects).
fn python_parse(dir: &Path, csv: &[u8]) -> (Vec<String>, Vec<serde_json::Map<String, Value>>) {
    let path = dir.join("export.csv");
    std::fs::write(&path, csv).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/csv_to_json.py");
    let out = std::process::Command::new("python3")
        .arg(&script)
        .arg(&path)
        .output()
        .expect("python3 runs (the independent CSV check needs it)");
    assert!(
        out.status.success(),
        "python csv check failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let parsed: Value = serde_json::from_slice(&out.stdout).unwrap();
    let header = parsed["header"]
        .as_array()
        .unwrap()
        .iter()
        .map(|h| h.as_str().unwrap().to_string())
        .collect();
    let rows = parsed["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r.as_object().unwrap().clone())
        .collect();
    (header, rows)
}

fn f64_of(v: &Value) -> u64 {
    v.as_f64().unwrap().to_bits()
}

fn json_of(text: &str) -> Value {
    serde_json::from_str(text).unwrap()
}

/// P1 with sessions S1 (T1, T2 excluded with an awkward free-text reason) and S2 (T3), P2 with
/// S3 (T4); scores of T1, T2 (two methods) and T4.
async fn seed(svc: &RecordsService) {
    seed_p1_s1_t1(svc).await;
    let mut t2 = trial("T2", "S1", 1);
    t2.excluded = true;
    t2.exclusion_reason = "tired, said \"stop\"\r\nthen rested".into();
    t2.conditions.as_mut().unwrap().resonance_hz = 0.1 + 0.2;
    t2.config_json = r#"{"note": "a, b", "q": "\"x\""}"#.into();
    svc.store_trial(clinician().request(t2)).await.unwrap();
    svc.create_session(clinician().request(session("S2", "P1")))
        .await
        .unwrap();
    svc.store_trial(clinician().request(trial("T3", "S2", 0)))
        .await
        .unwrap();
    svc.create_participant(clinician().request(participant("P2", "S08")))
        .await
        .unwrap();
    svc.create_session(clinician().request(session("S3", "P2")))
        .await
        .unwrap();
    svc.store_trial(clinician().request(trial("T4", "S3", 0)))
        .await
        .unwrap();
    for (id, t, method) in [
        ("C1", "T1", "standard"),
        ("C2", "T2", "standard"),
        ("C3", "T2", "dynamictasks"),
        ("C4", "T4", "standard"),
    ] {
        let mut s = score(id, t);
        s.method = method.into();
        s.energy_at_resonance = 1.0 / 3.0;
        if t == "T2" {
            s.excluded = true;
            s.exclusion_reason = "under 1.25 s of valid time".into();
        }
        svc.store_score(admin().request(s)).await.unwrap();
    }
}

#[tokio::test]
async fn trials_export_matches_the_stored_trials_through_pythons_csv_module() {
    let f = fixture().await;
    let svc = &f.svc;
    seed(svc).await;
    let dir = tempfile::tempdir().unwrap();

    let (csv, _) = export(svc, &clinician(), request("", "P1", "trials"))
        .await
        .unwrap();
    let (header, rows) = python_parse(dir.path(), &csv);
    assert_eq!(header, crate::store::export::TRIAL_HEADER);
    let mut expected = Vec::new();
    for sid in ["S1", "S2"] {
        let listed = svc
            .list_trials(clinician().request(pb::ListTrialsRequest {
                session_id: sid.into(),
            }))
            .await
            .unwrap()
            .into_inner()
            .trials;
        expected.extend(listed);
    }
    assert_eq!(rows.len(), 3, "P1's trials only, one row each");
    for (row, t) in rows.iter().zip(&expected) {
        let c = t.conditions.as_ref().unwrap();
        assert_eq!(row["participant_id"], "P1");
        assert_eq!(row["session_id"], t.session_id.as_str());
        assert_eq!(row["trial_id"], t.trial_id.as_str());
        assert_eq!(row["ordinal"], t.ordinal);
        assert_eq!(row["task"], "ball-in-bowl");
        assert_eq!(row["ball"], "moving");
        assert_eq!(row["side"], "left");
        assert_eq!(row["arm_role"], "paretic");
        assert_eq!(f64_of(&row["resonance_hz"]), c.resonance_hz.to_bits());
        assert_eq!(
            f64_of(&row["loading_fraction"]),
            c.loading_fraction.to_bits()
        );
        assert_eq!(f64_of(&row["duration_s"]), c.duration_s.to_bits());
        assert_eq!(row["haptics"], u8::from(c.haptics));
        assert_eq!(f64_of(&row["sample_rate_hz"]), 20f64.to_bits());
        assert_eq!(f64_of(&row["start_time_s"]), 0.05f64.to_bits());
        assert_eq!(row["n_samples"], 600);
        assert_eq!(row["status"], t.status.as_str());
        assert_eq!(row["excluded"], u8::from(t.excluded));
        assert_eq!(row["exclusion_reason"], t.exclusion_reason.as_str());
        assert_eq!(row["task_score"], t.task_score);
        assert_eq!(row["seed"], t.seed.to_string().as_str());
        assert_eq!(row["config_json"], json_of(&t.config_json));
        assert_eq!(row["created_at"], t.created_at.as_str());
    }
    // The awkward reason survived quoting: comma, quotes and a CRLF inside the field.
    assert_eq!(
        rows[1]["exclusion_reason"],
        "tired, said \"stop\"\r\nthen rested"
    );

    // Per session: that session's trials only.
    let (csv, _) = export(svc, &clinician(), request("S2", "", "trials"))
        .await
        .unwrap();
    let (_, rows) = python_parse(dir.path(), &csv);
    let ids: Vec<_> = rows.iter().map(|r| r["trial_id"].clone()).collect();
    assert_eq!(ids, ["T3"]);

    // Researchers get the pseudonymous view: the clinician's free text is blank, the flag stays.
    let (csv, _) = export(svc, &researcher(), request("S1", "", "trials"))
        .await
        .unwrap();
    let (_, rows) = python_parse(dir.path(), &csv);
    assert_eq!(rows[1]["excluded"], 1);
    assert_eq!(rows[1]["exclusion_reason"], "");
}

#[tokio::test]
async fn scores_export_matches_the_stored_scores_through_pythons_csv_module() {
    let f = fixture().await;
    let svc = &f.svc;
    seed(svc).await;
    let dir = tempfile::tempdir().unwrap();

    let (csv, _) = export(svc, &researcher(), request("S1", "", "scores"))
        .await
        .unwrap();
    let (header, rows) = python_parse(dir.path(), &csv);
    assert_eq!(header, crate::store::export::SCORE_HEADER);
    let listed = svc
        .list_scores(clinician().request(pb::ListScoresRequest {
            trial_id: String::new(),
            session_id: "S1".into(),
        }))
        .await
        .unwrap()
        .into_inner()
        .scores;
    assert_eq!(rows.len(), 3);
    assert_eq!(listed.len(), 3);
    for (row, s) in rows.iter().zip(&listed) {
        assert_eq!(row["participant_id"], "P1");
        assert_eq!(row["session_id"], "S1");
        assert_eq!(row["trial_id"], s.trial_id.as_str());
        assert_eq!(row["score_id"], s.score_id.as_str());
        assert_eq!(row["method"], s.method.as_str());
        assert_eq!(row["code_version"], s.code_version.as_str());
        assert_eq!(
            f64_of(&row["energy_at_resonance"]),
            s.energy_at_resonance.to_bits()
        );
        assert_eq!(f64_of(&row["valid_seconds"]), s.valid_seconds.to_bits());
        assert_eq!(row["excluded"], u8::from(s.excluded));
        // The scorer's reason is not free text: researchers see it.
        assert_eq!(row["exclusion_reason"], s.exclusion_reason.as_str());
        assert_eq!(row["parameters_json"], json_of(&s.parameters_json));
        assert_eq!(row["metrics_json"], json_of(&s.metrics_json));
        assert_eq!(row["created_at"], s.created_at.as_str());
    }
    let ordinals: Vec<_> = rows.iter().map(|r| r["ordinal"].clone()).collect();
    assert_eq!(ordinals, [0, 1, 1]);

    // Per participant: P2's one score.
    let (csv, _) = export(svc, &clinician(), request("", "P2", "scores"))
        .await
        .unwrap();
    let (_, rows) = python_parse(dir.path(), &csv);
    assert_eq!(rows.len(), 1);
    assert_eq!(rows[0]["score_id"], "C4");

    // A participant with no trials: the header row alone.
    svc.create_participant(clinician().request(participant("P3", "S09")))
        .await
        .unwrap();
    let (csv, _) = export(svc, &clinician(), request("", "P3", "scores"))
        .await
        .unwrap();
    let text = String::from_utf8(csv).unwrap();
    assert_eq!(
        text,
        format!("{}\r\n", crate::store::export::SCORE_HEADER.join(","))
    );
}

#[tokio::test]
async fn a_large_export_streams_in_chunks() {
    let f = fixture().await;
    let svc = &f.svc;
    seed_p1_s1_t1(svc).await;
    // 120 trials with 1 KB of configuration each: well over one 64 KiB chunk.
    let config = format!(r#"{{"pad": "{}"}}"#, "x".repeat(1000));
    for i in 1..120 {
        let mut t = trial(&format!("T{i:03}"), "S1", i);
        t.config_json.clone_from(&config);
        t.series = Some(series(40));
        svc.store_trial(clinician().request(t)).await.unwrap();
    }
    let (csv, chunks) = export(svc, &clinician(), request("S1", "", "trials"))
        .await
        .unwrap();
    assert!(chunks >= 2, "{chunks} chunk(s) for {} bytes", csv.len());
    let dir = tempfile::tempdir().unwrap();
    let (_, rows) = python_parse(dir.path(), &csv);
    assert_eq!(rows.len(), 120);
    let ordinals: Vec<u64> = rows
        .iter()
        .map(|r| r["ordinal"].as_u64().unwrap())
        .collect();
    assert_eq!(ordinals, (0..120).collect::<Vec<_>>());
}

#[tokio::test]
async fn bad_export_requests_are_refused_clearly() {
    let f = fixture().await;
    let svc = &f.svc;
    seed_p1_s1_t1(svc).await;
    let cases = [
        (request("S1", "", "samples"), Code::InvalidArgument, "what"),
        (request("S1", "", ""), Code::InvalidArgument, "what"),
        (
            request("", "", "trials"),
            Code::InvalidArgument,
            "session_id",
        ),
        (
            request("S1", "P1", "trials"),
            Code::InvalidArgument,
            "session_id",
        ),
        (
            request("S 1", "", "trials"),
            Code::InvalidArgument,
            "session_id",
        ),
        (request("S9", "", "trials"), Code::NotFound, "S9"),
        (request("", "P9", "scores"), Code::NotFound, "P9"),
    ];
    for (req, code, names) in cases {
        let e = export(svc, &clinician(), req.clone()).await.unwrap_err();
        assert_eq!(e.code(), code, "{req:?}: {e:?}");
        assert!(e.message().contains(names), "{req:?}: {}", e.message());
    }
    let anonymous = svc
        .export_csv(Request::new(request("S1", "", "trials")))
        .await
        .unwrap_err();
    assert_eq!(anonymous.code(), Code::Unauthenticated);
}
