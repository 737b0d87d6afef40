//! The clinic HTTP JSON API over a real platform: enrol, start a session, watch its progress
//! as server-sent events, read its summary and report (HTML and JSON); every refusal is the
//! gRPC status's HTTP code with a JSON body naming the problem; bearer tokens are checked as
//! the gRPC gate checks them.

mod http_platform;

use http_platform::{bearer, http, sse, staff, start};

const ENROL: &str = r#"{"participant_id":"P-web-1","code":"W01","group":"able-bodied"}"#;

#[tokio::test]
async fn a_session_runs_end_to_end_over_http() {
    let p = start(false).await;
    let who = staff("clinician");

    // The page and its script come from the binary.
    let page = http(p.http, "GET", "/", &[], None).await;
    assert_eq!(page.status, 200);
    assert!(page.body.contains("<title>Dyad clinic</title>"));
    let js = http(p.http, "GET", "/app.js", &[], None).await;
    assert_eq!(js.status, 200);
    assert!(
        js.header("content-type")
            .unwrap()
            .starts_with("text/javascript")
    );

    let r = http(p.http, "POST", "/api/v1/participants", &who, Some(ENROL)).await;
    assert_eq!(r.status, 201, "{}", r.body);
    assert_eq!(r.json()["created"], true);
    let again = http(p.http, "POST", "/api/v1/participants", &who, Some(ENROL)).await;
    assert_eq!(
        (again.status, again.json()["created"].clone()),
        (200, false.into())
    );

    let protocols = http(p.http, "GET", "/api/v1/protocols", &who, None).await;
    assert_eq!(protocols.status, 200, "{}", protocols.body);
    let names: Vec<String> = protocols.json()["protocols"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap().to_string())
        .collect();
    assert!(
        names.contains(&"able-bodied-validation".to_string()),
        "{names:?}"
    );
    assert!(
        names.contains(&"stroke-assessment".to_string()),
        "{names:?}"
    );

    // A demo block: 2 resonances x both arms x 1 repetition.
    let body = r#"{"participant_id":"P-web-1","session_id":"S-web-1","repetitions":1,"resonances_hz":[1.0,2.5],"seed":7}"#;
    let started = http(p.http, "POST", "/api/v1/sessions", &who, Some(body)).await;
    assert_eq!(started.status, 202, "{}", started.body);
    assert_eq!(started.json()["session_id"], "S-web-1");

    // Progress until the session ends: one trial_stored per planned trial, then the summary.
    let events = http(p.http, "GET", "/api/v1/sessions/S-web-1/events", &who, None).await;
    assert_eq!(events.status, 200);
    assert!(
        events
            .header("content-type")
            .unwrap()
            .starts_with("text/event-stream")
    );
    let ev = sse(&events.body);
    assert!(ev.iter().all(|(name, _)| name == "progress"), "{ev:?}");
    let stored: Vec<&serde_json::Value> = ev
        .iter()
        .filter(|(_, v)| v["kind"] == "trial_stored")
        .map(|(_, v)| v)
        .collect();
    assert_eq!(stored.len(), 4, "{ev:?}");
    let last = &ev.last().unwrap().1;
    assert_eq!(last["kind"], "summary", "{last}");
    assert_eq!(last["summary"]["state"], "finished");
    assert_eq!(
        (last["done"].as_u64(), last["total"].as_u64()),
        (Some(4), Some(4))
    );

    let s = http(p.http, "GET", "/api/v1/sessions/S-web-1", &who, None).await;
    assert_eq!(s.status, 200, "{}", s.body);
    let s = s.json();
    assert_eq!(
        (s["state"].as_str(), s["stored"].as_u64()),
        (Some("finished"), Some(4))
    );
    assert_eq!(s["trials"].as_array().unwrap().len(), 4);

    let report = http(
        p.http,
        "GET",
        "/api/v1/sessions/S-web-1/report.json",
        &who,
        None,
    )
    .await;
    assert_eq!(report.status, 200, "{}", report.body);
    let report = report.json();
    assert_eq!(report["scope"], "session");
    assert_eq!(report["counts"]["trials"], 4);
    assert_eq!(report["participant"]["code"], "W01");
    let mut resonances: Vec<f64> = report["conditions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["condition"]["resonance_hz"].as_f64().unwrap())
        .collect();
    resonances.dedup();
    assert_eq!(resonances, vec![1.0, 2.5]);
    let page = http(p.http, "GET", "/api/v1/sessions/S-web-1/report", &who, None).await;
    assert_eq!(page.status, 200);
    assert!(
        page.header("content-type")
            .unwrap()
            .starts_with("text/html")
    );
    assert!(page.body.contains("<svg") && page.body.contains("Session report S-web-1"));

    let people = http(p.http, "GET", "/api/v1/participants", &who, None).await;
    assert_eq!(people.status, 200, "{}", people.body);
    let people = people.json();
    assert_eq!(people["participants"][0]["participant_id"], "P-web-1");
    assert_eq!(people["participants"][0]["sessions"][0], "S-web-1");
    let pr = http(
        p.http,
        "GET",
        "/api/v1/participants/P-web-1/report.json",
        &who,
        None,
    )
    .await;
    assert_eq!(pr.status, 200, "{}", pr.body);
    assert_eq!(pr.json()["scope"], "participant");

    // The report file written at the session's end.
    let file = dyad_gateway::report::report_path(&p.data_dir(), "S-web-1");
    assert!(file.exists(), "{}", file.display());
    assert!(file.with_extension("json").exists());

    // A finished session cannot be resumed.
    let r = http(
        p.http,
        "POST",
        "/api/v1/sessions/S-web-1/resume",
        &who,
        None,
    )
    .await;
    assert_eq!(r.status, 409, "{}", r.body);
    assert_eq!(r.json()["error"]["code"], "FAILED_PRECONDITION");
}

#[tokio::test]
async fn refusals_are_http_codes_with_a_json_reason() {
    let p = start(false).await;
    let who = staff("clinician");
    // (method, path, body, HTTP status, gRPC code, a word the message must hold)
    type Case<'a> = (&'a str, &'a str, Option<&'a str>, u16, &'a str, &'a str);
    let cases: Vec<Case> = vec![
        (
            "GET",
            "/api/v1/sessions/S-nope",
            None,
            404,
            "NOT_FOUND",
            "S-nope",
        ),
        (
            "GET",
            "/api/v1/sessions/S-nope/events",
            None,
            404,
            "NOT_FOUND",
            "S-nope",
        ),
        (
            "GET",
            "/api/v1/sessions/S-nope/report",
            None,
            404,
            "NOT_FOUND",
            "S-nope",
        ),
        (
            "GET",
            "/api/v1/participants/P-nope/report.json",
            None,
            404,
            "NOT_FOUND",
            "P-nope",
        ),
        (
            "POST",
            "/api/v1/participants",
            Some("{"),
            400,
            "INVALID_ARGUMENT",
            "request body",
        ),
        (
            "POST",
            "/api/v1/participants",
            Some(r#"{"participant_id":"P1","code":"C1","group":"martian"}"#),
            400,
            "INVALID_ARGUMENT",
            "martian",
        ),
        (
            "POST",
            "/api/v1/sessions",
            Some(r#"{"participant_id":"P1","protocl":"x"}"#),
            400,
            "INVALID_ARGUMENT",
            "protocl",
        ),
        (
            "POST",
            "/api/v1/sessions",
            Some(r#"{"participant_id":"P-unknown","protocol":"stroke-assessment"}"#),
            404,
            "NOT_FOUND",
            "P-unknown",
        ),
        (
            "GET",
            "/api/v1/sessions/bad%20id",
            None,
            400,
            "INVALID_ARGUMENT",
            "session_id",
        ),
        (
            "GET",
            "/api/v1/nothing-here",
            None,
            404,
            "NOT_FOUND",
            "no such route",
        ),
    ];
    for (method, path, body, status, code, needle) in cases {
        let r = http(p.http, method, path, &who, body).await;
        assert_eq!(r.status, status, "{method} {path}: {}", r.body);
        let v = r.json();
        assert_eq!(v["error"]["code"], code, "{method} {path}: {v}");
        let msg = v["error"]["message"].as_str().unwrap();
        assert!(msg.contains(needle), "{method} {path}: {msg}");
    }
    // No identity at all: 401 with the scheme to use.
    let r = http(p.http, "GET", "/api/v1/sessions", &[], None).await;
    assert_eq!(r.status, 401, "{}", r.body);
    assert_eq!(r.header("www-authenticate"), Some("Bearer"));
}

#[tokio::test]
async fn tokens_are_checked_like_the_grpc_gate() {
    let p = start(true).await;
    let (clinician, _) =
        dyad_kit::tokens::create(p.dir.path(), dyad_kit::auth::Role::Clinician, "web-clin")
            .unwrap();
    let (researcher, _) =
        dyad_kit::tokens::create(p.dir.path(), dyad_kit::auth::Role::Researcher, "web-res")
            .unwrap();

    // No token, a made-up one, or only a claimed role: 401.
    for headers in [vec![], bearer("not-a-token"), staff("admin")] {
        let r = http(
            p.http,
            "POST",
            "/api/v1/participants",
            &headers,
            Some(ENROL),
        )
        .await;
        assert_eq!(r.status, 401, "{headers:?}: {}", r.body);
        assert_eq!(r.json()["error"]["code"], "UNAUTHENTICATED");
    }
    // A researcher may read but not enrol: 403 from the clinic's own role check.
    let r = http(
        p.http,
        "POST",
        "/api/v1/participants",
        &bearer(researcher.expose()),
        Some(ENROL),
    )
    .await;
    assert_eq!(r.status, 403, "{}", r.body);
    assert_eq!(r.json()["error"]["code"], "PERMISSION_DENIED");
    // A clinician's token enrols; a claimed admin role beside it is ignored (the token's role
    // and label are what the services see).
    let mut h = bearer(clinician.expose());
    h.extend(staff("admin"));
    let r = http(p.http, "POST", "/api/v1/participants", &h, Some(ENROL)).await;
    assert_eq!(r.status, 201, "{}", r.body);
    let res = bearer(researcher.expose());
    let clin = bearer(clinician.expose());
    // Nor start, pause or abort a session: 403, the same as gRPC's PERMISSION_DENIED.
    for (path, body) in [
        (
            "/api/v1/sessions",
            Some(r#"{"participant_id":"P-web-1","repetitions":1,"resonances_hz":[1.0]}"#),
        ),
        ("/api/v1/sessions/S-any/pause", None),
        ("/api/v1/sessions/S-any/abort", None),
    ] {
        let r = http(p.http, "POST", path, &res, body).await;
        assert_eq!(r.status, 403, "{path}: {}", r.body);
        assert_eq!(r.json()["error"]["code"], "PERMISSION_DENIED", "{path}");
    }
    // Every route wants a token, reads included.
    for path in [
        "/api/v1/protocols",
        "/api/v1/participants",
        "/api/v1/sessions",
        "/api/v1/sessions/S-any",
        "/api/v1/sessions/S-any/events",
        "/api/v1/sessions/S-any/report",
        "/api/v1/participants/P-web-1/report.json",
    ] {
        let r = http(p.http, "GET", path, &[], None).await;
        assert_eq!(r.status, 401, "{path}: {}", r.body);
        assert_eq!(r.header("www-authenticate"), Some("Bearer"), "{path}");
    }

    // A short session by the clinician; the researcher reads it pseudonymously: the
    // participant's study code never reaches them, the clinician sees it.
    let body = r#"{"participant_id":"P-web-1","session_id":"S-web-tok","repetitions":1,"resonances_hz":[1.5],"seed":3}"#;
    let r = http(p.http, "POST", "/api/v1/sessions", &clin, Some(body)).await;
    assert_eq!(r.status, 202, "{}", r.body);
    let ev = http(
        p.http,
        "GET",
        "/api/v1/sessions/S-web-tok/events",
        &clin,
        None,
    )
    .await;
    let ev = sse(&ev.body);
    assert_eq!(
        ev.last().unwrap().1["summary"]["state"],
        "finished",
        "{ev:?}"
    );

    let people = http(p.http, "GET", "/api/v1/participants", &res, None).await;
    assert_eq!(people.status, 200, "{}", people.body);
    let row = &people.json()["participants"][0];
    assert_eq!(row["participant_id"], "P-web-1", "{row}");
    assert_eq!(row["code"], "", "a researcher saw the study code: {row}");
    let report = http(
        p.http,
        "GET",
        "/api/v1/sessions/S-web-tok/report.json",
        &res,
        None,
    )
    .await;
    assert_eq!(report.status, 200, "{}", report.body);
    assert_eq!(report.json()["participant"]["code"], "", "{}", report.body);
    assert!(!report.body.contains("W01"), "{}", report.body);
    let page = http(
        p.http,
        "GET",
        "/api/v1/sessions/S-web-tok/report",
        &res,
        None,
    )
    .await;
    assert_eq!(page.status, 200);
    assert!(!page.body.contains("W01"));
    let report = http(
        p.http,
        "GET",
        "/api/v1/sessions/S-web-tok/report.json",
        &clin,
        None,
    )
    .await;
    assert_eq!(
        report.json()["participant"]["code"],
        "W01",
        "{}",
        report.body
    );

    // Erasure over HTTP: an admin's alone; afterwards the session and its report are gone.
    for who in [&clin, &res] {
        let r = http(p.http, "DELETE", "/api/v1/participants/P-web-1", who, None).await;
        assert_eq!(r.status, 403, "{}", r.body);
    }
    let (admin, _) =
        dyad_kit::tokens::create(p.dir.path(), dyad_kit::auth::Role::Admin, "web-admin").unwrap();
    let adm = bearer(admin.expose());
    let r = http(p.http, "DELETE", "/api/v1/participants/P-web-1", &adm, None).await;
    assert_eq!(r.status, 200, "{}", r.body);
    let erased = r.json();
    assert_eq!(erased["participant_id"], "P-web-1", "{erased}");
    assert_eq!(erased["gateway_sessions"], 1, "{erased}");
    assert!(
        erased["records_rows_erased"]["trials"].as_u64() > Some(0),
        "{erased}"
    );
    for path in [
        "/api/v1/sessions/S-web-tok",
        "/api/v1/sessions/S-web-tok/report.json",
    ] {
        let r = http(p.http, "GET", path, &clin, None).await;
        assert_eq!(r.status, 404, "{path}: {}", r.body);
    }
    let r = http(p.http, "DELETE", "/api/v1/participants/P-web-1", &adm, None).await;
    assert_eq!(r.status, 404, "erased twice: {}", r.body);
}
