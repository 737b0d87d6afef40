//! The store on SQLite and, in the same tests, on PostgreSQL: the server at
//! `DYAD_TEST_PG_URL` (`scripts/pg-test.sh`), or else a throwaway cluster started once per
//! test process by `scripts/pg-test.sh --watch` (skipped, saying why, only where PostgreSQL's
//! binaries are missing). Each PostgreSQL store is a fresh database.

use super::*;

#[path = "../../../records/tests/support/pg.rs"]
mod pg;

/// One engine's store, and the URL to open it again (a second process's view).
struct Db {
    name: &'static str,
    url: String,
    store: Store,
    _dir: Option<tempfile::TempDir>,
}

/// A fresh store on each engine there is.
async fn stores(what: &str) -> Vec<Db> {
    let dir = tempfile::tempdir().unwrap();
    let url = dir.path().join("tasks.db").to_str().unwrap().to_string();
    let mut out = vec![Db {
        name: "sqlite",
        store: Store::connect(&url).await.unwrap(),
        url,
        _dir: Some(dir),
    }];
    if let Some(url) = pg::fresh_database(what).await {
        let store = Store::connect(&url).await.unwrap();
        assert_eq!(store.backend(), Backend::Postgres);
        out.push(Db {
            name: "postgres",
            store,
            url,
            _dir: None,
        });
    }
    out
}

fn task(id: &str, order: usize) -> Task {
    Task {
        task_id: id.into(),
        name: "line".into(),
        dimensions: vec![Dimension {
            name: "x".into(),
            unit: "m".into(),
            lo: 0.0,
            hi: 1.0,
            wraps: false,
        }],
        order,
        created_at: String::new(),
    }
}

fn demo(task_id: &str, label: Label, xs: &[f64]) -> NewDemonstration {
    let times = (0..xs.len()).map(|i| i as f64 * 0.5).collect();
    NewDemonstration {
        task_id: task_id.into(),
        label,
        weight: 1.0,
        demonstrator: "P01".into(),
        device: "sim".into(),
        recorded_at: "2026-01-01T00:00:00Z".into(),
        trajectory: Trajectory::new(1, times, xs.to_vec()).unwrap(),
    }
}

fn is_timestamp(s: &str) -> bool {
    // 2026-12-15T05:47:07.123Z on both engines.
    s.len() == 24 && s.as_bytes()[10] == b'T' && s.ends_with('Z') && s.as_bytes()[19] == b'.'
}

#[test]
fn embedded_migrations_match_the_directory() {
    let dir =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../migrations/task-library");
    dyad_kit::sqlite::check_directory(&dir, MIGRATIONS).unwrap();
}

#[test]
fn urls_choose_the_engine() {
    assert_eq!(
        parse_url("/data/tasks.db").unwrap(),
        Target::Sqlite("/data/tasks.db".into())
    );
    assert_eq!(
        parse_url("sqlite:///data/tasks.db").unwrap(),
        Target::Sqlite("/data/tasks.db".into())
    );
    assert_eq!(
        parse_url("postgres://dyad@db/tasks").unwrap(),
        Target::Postgres("postgres://dyad@db/tasks".into())
    );
    assert!(parse_url("mysql://db/tasks").is_err());
    assert!(parse_url("sqlite://").is_err());
    assert!(parse_url("sqlite:///x.db?mode=ro").is_err());
}

#[test]
fn the_url_comes_from_the_file_before_the_default() {
    let dir = tempfile::tempdir().unwrap();
    let default = dir.path().join("tasks.db");
    let file = dir.path().join("url");
    std::fs::write(&file, "postgres://dyad:pw@db/tasks\nignored\n").unwrap();
    assert_eq!(
        database_url(Some(&file), &default).unwrap(),
        "postgres://dyad:pw@db/tasks"
    );
    std::fs::write(&file, "\n").unwrap();
    assert!(database_url(Some(&file), &default).is_err());
    assert!(database_url(Some(&dir.path().join("missing")), &default).is_err());
}

#[tokio::test]
async fn a_reopened_store_keeps_its_records() {
    for db in stores("a_reopened_store_keeps_its_records").await {
        let s = &db.store;
        let t = s.create_task(&task("t1", 4)).await.unwrap();
        assert!(t.created, "{}", db.name);
        assert!(
            is_timestamp(&t.record.created_at),
            "{}: {:?}",
            db.name,
            t.record.created_at
        );
        let new = demo("t1", Label::Positive, &[0.1, 0.5, 0.9]);
        let d = s.add_demonstration(&new).await.unwrap();
        assert!(d.created);
        s.close().await;
        let s = Store::connect(&db.url).await.unwrap();
        assert_eq!(s.backend(), db.store.backend());
        assert_eq!(s.get_task("t1").await.unwrap(), t.record, "{}", db.name);
        let back = s
            .get_demonstration(&d.record.demonstration_id, true)
            .await
            .unwrap();
        assert_eq!(back.trajectory, Some(new.trajectory.clone()), "{}", db.name);
        assert_eq!(back.coefficients, d.record.coefficients, "{}", db.name);
        assert_eq!(back, d.record, "{}", db.name);
        let def = s.definition("t1", &[], 0.5).await.unwrap();
        assert_eq!(
            (def.version, def.kind.as_str()),
            (1, "posonly"),
            "{}",
            db.name
        );
        s.close().await;
    }
}

#[tokio::test]
async fn repeats_are_idempotent_and_conflicts_refused() {
    for db in stores("repeats_are_idempotent_and_conflicts_refused").await {
        let s = &db.store;
        let first = s.create_task(&task("t1", 4)).await.unwrap();
        let again = s.create_task(&task("t1", 4)).await.unwrap();
        assert!(!again.created, "{}", db.name);
        assert_eq!(again.record, first.record, "{}", db.name);
        let err = s.create_task(&task("t1", 5)).await.unwrap_err();
        assert!(
            matches!(err, Error::AlreadyExists(_)),
            "{}: {err:?}",
            db.name
        );

        let new = demo("t1", Label::Negative, &[0.2, 0.4]);
        let d1 = s.add_demonstration(&new).await.unwrap();
        let d2 = s.add_demonstration(&new).await.unwrap();
        assert!(d1.created && !d2.created, "{}", db.name);
        assert_eq!(d1.record, d2.record, "{}", db.name);
        assert_eq!(s.list_demonstrations("t1").await.unwrap().len(), 1);

        let missing = s.get_task("nope").await.unwrap_err();
        assert!(
            matches!(missing, Error::NotFound(_)),
            "{}: {missing:?}",
            db.name
        );
        let bad = s
            .add_demonstration(&demo("t1", Label::Positive, &[0.5, 1.5]))
            .await
            .unwrap_err();
        assert!(
            matches!(bad, Error::InvalidArgument(_)),
            "{}: {bad:?}",
            db.name
        );
        assert_eq!(s.list_demonstrations("t1").await.unwrap().len(), 1);
        assert_eq!(s.list_tasks().await.unwrap(), vec![first.record]);
    }
}

#[tokio::test]
async fn definitions_are_versioned_by_their_demonstrations() {
    for db in stores("definitions_are_versioned_by_their_demonstrations").await {
        let s = &db.store;
        s.create_task(&task("t1", 4)).await.unwrap();
        let a = s
            .add_demonstration(&demo("t1", Label::Positive, &[0.1, 0.5, 0.9]))
            .await
            .unwrap()
            .record;
        let none = s.get_definition("t1", 0).await.unwrap_err();
        assert!(
            matches!(none, Error::FailedPrecondition(_)),
            "{}: {none:?}",
            db.name
        );
        let v1 = s.definition("t1", &[], 0.5).await.unwrap();
        assert_eq!(v1.version, 1);
        assert_eq!(
            s.definition("t1", &[], 0.5).await.unwrap(),
            v1,
            "{}",
            db.name
        );
        let b = s
            .add_demonstration(&demo("t1", Label::Negative, &[0.8, 0.2, 0.7]))
            .await
            .unwrap()
            .record;
        let v2 = s.definition("t1", &[], 0.5).await.unwrap();
        assert_eq!((v2.version, v2.kind.as_str()), (2, "posneg"), "{}", db.name);
        let mut ids = vec![a.demonstration_id.clone(), b.demonstration_id.clone()];
        ids.sort();
        assert_eq!(v2.demonstration_ids, ids, "{}", db.name);
        let only_a = s
            .definition("t1", std::slice::from_ref(&a.demonstration_id), 0.5)
            .await
            .unwrap();
        assert_eq!(only_a.version, 1, "{}", db.name);
        assert_eq!(s.get_definition("t1", 0).await.unwrap(), v2, "{}", db.name);
        assert_eq!(s.get_definition("t1", 1).await.unwrap(), v1, "{}", db.name);
        let gone = s.get_definition("t1", 9).await.unwrap_err();
        assert!(matches!(gone, Error::NotFound(_)), "{}: {gone:?}", db.name);
    }
}

/// Two stores on one database (two replicas): writers queue, so concurrent new definitions
/// get consecutive versions and a repeated one is stored once.
#[tokio::test]
async fn two_processes_write_one_database() {
    for db in stores("two_processes_write_one_database").await {
        let other = Store::connect(&db.url).await.unwrap();
        db.store.create_task(&task("t1", 4)).await.unwrap();
        let a = db
            .store
            .add_demonstration(&demo("t1", Label::Positive, &[0.1, 0.5, 0.9]))
            .await
            .unwrap()
            .record;
        let b = other
            .add_demonstration(&demo("t1", Label::Positive, &[0.3, 0.6]))
            .await
            .unwrap()
            .record;
        let mut jobs = Vec::new();
        for i in 0..8 {
            let s = if i % 2 == 0 {
                db.store.clone()
            } else {
                other.clone()
            };
            let ids = match i % 3 {
                0 => vec![a.demonstration_id.clone()],
                1 => vec![b.demonstration_id.clone()],
                _ => vec![],
            };
            jobs.push(tokio::spawn(
                async move { s.definition("t1", &ids, 0.5).await },
            ));
        }
        let mut versions = std::collections::BTreeSet::new();
        for j in jobs {
            versions.insert(j.await.unwrap().unwrap().version);
        }
        assert_eq!(versions, (1..=3).collect(), "{}", db.name);
        other.close().await;
    }
}
