//! The store on SQLite and, in the same tests, on PostgreSQL: the server at
//! `DYAD_TEST_PG_URL` (`scripts/pg-test.sh`), or else a throwaway cluster started once per
//! test process by `scripts/pg-test.sh --watch` (skipped, saying why, only where PostgreSQL's
//! binaries are missing). Each PostgreSQL store is a fresh database.

use std::collections::BTreeSet;
use std::time::Duration;

use super::leases::CancelOutcome;
use super::*;

#[path = "../../../records/tests/support/pg.rs"]
mod pg;

/// One engine's store, and how to open it again (a second process's view).
struct Db {
    name: &'static str,
    url: String,
    store: Store,
    _dir: Option<tempfile::TempDir>,
}

/// A fresh store on each engine there is.
async fn stores(what: &str) -> Vec<Db> {
    let dir = tempfile::tempdir().unwrap();
    let url = dir.path().join("comms.db").to_str().unwrap().to_string();
    let mut out = vec![Db {
        name: "sqlite",
        store: Store::connect(&url).await.unwrap(),
        url,
        _dir: Some(dir),
    }];
    if let Some(url) = pg::fresh_database(what).await {
        out.push(Db {
            name: "postgres",
            store: Store::connect(&url).await.unwrap(),
            url,
            _dir: None,
        });
    }
    out
}

fn run(id: &str, sweep: Option<&str>, executor: Executor) -> RunRow {
    RunRow::queued(id, sweep, "{}".into(), "{}".into(), 100, executor)
}

fn progress(state: &str, steps_done: u64) -> Progress<'_> {
    Progress {
        state,
        steps_done,
        seconds: 1.5,
        stage: 2,
        metrics: Some(format!("{{\"steps\":{steps_done}}}")),
        result: None,
        error: None,
    }
}

const LEASE: Duration = Duration::from_secs(60);

#[tokio::test]
async fn runs_and_sweeps_round_trip_and_interrupted_runs_are_marked() {
    for Db {
        name,
        store: s,
        url,
        ..
    } in stores("round trip").await
    {
        s.insert_run(&run("a", None, Executor::Service))
            .await
            .unwrap();
        let e = s
            .insert_run(&run("a", None, Executor::Service))
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::AlreadyExists, "{name}");
        s.insert_sweep(
            "sw",
            "{}",
            &[
                run("sw.0", Some("sw"), Executor::Service),
                run("sw.1", Some("sw"), Executor::Service),
            ],
        )
        .await
        .unwrap();
        let e = s
            .insert_sweep("sw", "{}", &[run("sw.9", Some("sw"), Executor::Service)])
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::AlreadyExists, "{name}");
        // A sweep whose run ids collide is refused whole.
        let e = s
            .insert_sweep(
                "sw2",
                "{}",
                &[
                    run("sw2.0", Some("sw2"), Executor::Service),
                    run("a", Some("sw2"), Executor::Service),
                ],
            )
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::AlreadyExists, "{name}");
        assert!(s.get_run("sw2.0").await.unwrap().is_none(), "{name}");
        // A run for workers, not touched when a service starts.
        s.insert_run(&run("w", None, Executor::Workers))
            .await
            .unwrap();
        let ids: Vec<String> = s
            .list_runs(Some("sw"))
            .await
            .unwrap()
            .into_iter()
            .map(|r| r.run_id)
            .collect();
        assert_eq!(ids, ["sw.0", "sw.1"], "{name}");
        assert_eq!(s.list_runs(None).await.unwrap().len(), 4, "{name}");
        s.update("sw.0", &progress("running", 40)).await.unwrap();
        s.set_state("a", "completed").await.unwrap();
        s.close().await;
        // Reopened: the running and queued service runs of the dead process are interrupted.
        let s = Store::connect(&url).await.unwrap();
        assert_eq!(s.interrupt_service_runs().await.unwrap(), 2, "{name}");
        let r = s.get_run("sw.0").await.unwrap().unwrap();
        assert_eq!(
            (
                r.state.as_str(),
                r.steps_done,
                r.stage,
                r.seconds,
                r.metrics.as_deref()
            ),
            ("interrupted", 40, 2, 1.5, Some("{\"steps\":40}")),
            "{name}"
        );
        assert_eq!(
            s.get_run("sw.1").await.unwrap().unwrap().state,
            "interrupted"
        );
        assert_eq!(s.get_run("a").await.unwrap().unwrap().state, "completed");
        let w = s.get_run("w").await.unwrap().unwrap();
        assert_eq!(
            (w.state.as_str(), w.executor.as_str()),
            ("queued", "workers")
        );
    }
}

#[tokio::test]
async fn a_reclaimed_run_is_finished_once_and_the_late_owner_is_refused() {
    for Db { name, store: s, .. } in stores("leases").await {
        // The service's own runs are never claimed by workers.
        s.insert_run(&run("svc", None, Executor::Service))
            .await
            .unwrap();
        s.insert_run(&run("r1", None, Executor::Workers))
            .await
            .unwrap();
        s.insert_run(&run("r2", None, Executor::Workers))
            .await
            .unwrap();
        let a = s.claim("A", LEASE).await.unwrap().unwrap();
        let b = s.claim("B", LEASE).await.unwrap().unwrap();
        assert_eq!(
            (a.run_id.as_str(), b.run_id.as_str()),
            ("r1", "r2"),
            "{name}"
        );
        assert_eq!(
            (a.state.as_str(), a.owner.as_deref(), a.attempts),
            ("running", Some("A"), 1),
            "{name}"
        );
        assert!(s.claim("C", LEASE).await.unwrap().is_none(), "{name}");
        assert_eq!(
            s.heartbeat("r1", "A", LEASE, &progress("running", 30))
                .await
                .unwrap(),
            Lease::Held { cancel: false },
            "{name}"
        );
        // A's lease runs out (A is presumed dead): C takes r1 over.
        s.expire_lease("r1").await.unwrap();
        let c = s.claim("C", LEASE).await.unwrap().unwrap();
        assert_eq!(
            (
                c.run_id.as_str(),
                c.owner.as_deref(),
                c.attempts,
                c.steps_done
            ),
            ("r1", Some("C"), 2, 30),
            "{name}"
        );
        // A wakes up: its heartbeat and its end are refused and change nothing.
        assert_eq!(
            s.heartbeat("r1", "A", LEASE, &progress("running", 99))
                .await
                .unwrap(),
            Lease::Lost,
            "{name}"
        );
        assert!(
            !s.finish("r1", "A", &progress("completed", 100))
                .await
                .unwrap(),
            "{name}"
        );
        let r = s.get_run("r1").await.unwrap().unwrap();
        assert_eq!((r.state.as_str(), r.steps_done), ("running", 30), "{name}");
        // C finishes it, once.
        let mut end = progress("completed", 100);
        end.result = Some("{\"curve\":[]}".into());
        assert!(s.finish("r1", "C", &end).await.unwrap(), "{name}");
        assert!(!s.finish("r1", "C", &end).await.unwrap(), "{name}");
        let r = s.get_run("r1").await.unwrap().unwrap();
        assert_eq!(
            (
                r.state.as_str(),
                r.owner.as_deref(),
                r.steps_done,
                r.result.as_deref()
            ),
            ("completed", Some("C"), 100, Some("{\"curve\":[]}")),
            "{name}"
        );
        // A finished run is never claimed again, even with its lease gone.
        s.expire_lease("r1").await.unwrap();
        assert!(s.claim("D", LEASE).await.unwrap().is_none(), "{name}");
        // A worker shutting down gives its run back; the next claim resumes it.
        assert!(s.release("r2", "B").await.unwrap(), "{name}");
        let d = s.claim("D", LEASE).await.unwrap().unwrap();
        assert_eq!((d.run_id.as_str(), d.attempts), ("r2", 2), "{name}");
        assert_eq!(s.get_run("svc").await.unwrap().unwrap().state, "queued");
    }
}

#[tokio::test]
async fn concurrent_claims_from_two_processes_take_each_run_once() {
    for Db { name, url, .. } in stores("concurrent claims").await {
        let first = Store::connect(&url).await.unwrap();
        let second = Store::connect(&url).await.unwrap();
        let runs: Vec<RunRow> = (0..24)
            .map(|i| run(&format!("c.{i:02}"), Some("c"), Executor::Workers))
            .collect();
        first.insert_sweep("c", "{}", &runs).await.unwrap();
        let mut tasks = Vec::new();
        for w in 0..6 {
            let s = if w % 2 == 0 {
                first.clone()
            } else {
                second.clone()
            };
            tasks.push(tokio::spawn(async move {
                let me = format!("w{w}");
                let mut got = Vec::new();
                while let Some(r) = s.claim(&me, LEASE).await.unwrap() {
                    assert!(
                        s.finish(&r.run_id, &me, &progress("completed", 100))
                            .await
                            .unwrap()
                    );
                    got.push(r.run_id);
                }
                got
            }));
        }
        let mut all = Vec::new();
        for t in tasks {
            all.extend(t.await.unwrap());
        }
        let unique: BTreeSet<&String> = all.iter().collect();
        assert_eq!((all.len(), unique.len()), (24, 24), "{name}: {all:?}");
        for r in first.list_runs(Some("c")).await.unwrap() {
            assert_eq!((r.state.as_str(), r.attempts), ("completed", 1), "{name}");
        }
    }
}

#[tokio::test]
async fn cancel_stops_queued_and_held_runs_and_resume_requeues_them() {
    for Db { name, store: s, .. } in stores("cancel").await {
        for id in ["q", "h", "x"] {
            s.insert_run(&run(id, None, Executor::Workers))
                .await
                .unwrap();
        }
        let h = s.claim("A", LEASE).await.unwrap().unwrap();
        assert_eq!(h.run_id, "q", "{name}");
        let x = s.claim("B", LEASE).await.unwrap().unwrap();
        assert_eq!(x.run_id, "h", "{name}");
        // "x" is still queued: cancelled at once.
        assert_eq!(
            s.cancel_for_workers("x").await.unwrap(),
            CancelOutcome::Cancelled
        );
        assert_eq!(s.get_run("x").await.unwrap().unwrap().state, "cancelled");
        assert_eq!(
            s.cancel_for_workers("x").await.unwrap(),
            CancelOutcome::NotActive
        );
        // "q" is held by A: A is asked, sees it at its heartbeat, and records the end.
        assert_eq!(
            s.cancel_for_workers("q").await.unwrap(),
            CancelOutcome::Asked
        );
        assert_eq!(
            s.heartbeat("q", "A", LEASE, &progress("running", 10))
                .await
                .unwrap(),
            Lease::Held { cancel: true },
            "{name}"
        );
        assert!(
            s.finish("q", "A", &progress("cancelled", 10))
                .await
                .unwrap()
        );
        // "h" is asked to stop, then its worker dies: reaped, never claimed again.
        assert_eq!(
            s.cancel_for_workers("h").await.unwrap(),
            CancelOutcome::Asked
        );
        s.expire_lease("h").await.unwrap();
        assert!(s.claim("C", LEASE).await.unwrap().is_none(), "{name}");
        assert_eq!(s.reap_cancelled().await.unwrap(), 1, "{name}");
        assert_eq!(s.get_run("h").await.unwrap().unwrap().state, "cancelled");
        // Resumed: queued again, claimable, the cancel flag cleared.
        assert!(s.requeue("h", Executor::Workers).await.unwrap());
        assert!(!s.requeue("h", Executor::Workers).await.unwrap());
        let again = s.claim("C", LEASE).await.unwrap().unwrap();
        assert_eq!(
            (again.run_id.as_str(), again.attempts, again.cancel),
            ("h", 2, false),
            "{name}"
        );
    }
}

#[test]
fn urls_choose_the_engine() {
    assert_eq!(
        parse_url("/data/comms.db").unwrap(),
        Target::Sqlite("/data/comms.db".into())
    );
    assert_eq!(
        parse_url("sqlite:///data/comms.db").unwrap(),
        Target::Sqlite("/data/comms.db".into())
    );
    assert_eq!(
        parse_url("postgresql://u:p@h:5432/db").unwrap(),
        Target::Postgres("postgresql://u:p@h:5432/db".into())
    );
    let e = parse_url("mysql://u:secret@h/db").unwrap_err().to_string();
    assert!(e.contains("\"mysql\"") && !e.contains("secret"), "{e}");
    assert!(parse_url("sqlite://x.db?mode=ro").is_err());
}

#[test]
fn the_url_file_wins_and_an_empty_one_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("url");
    std::fs::write(&f, "postgres://dyad@127.0.0.1/comms\nignored\n").unwrap();
    let default = dir.path().join("comms.db");
    assert_eq!(
        database_url(Some(&f), &default).unwrap(),
        "postgres://dyad@127.0.0.1/comms"
    );
    std::fs::write(&f, "\n").unwrap();
    assert!(database_url(Some(&f), &default).is_err());
    assert!(database_url(Some(&dir.path().join("missing")), &default).is_err());
}
