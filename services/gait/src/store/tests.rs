//! The store on SQLite and, in the same tests, on PostgreSQL: the server at
//! `DYAD_TEST_PG_URL` (`scripts/pg-test.sh`), or else a throwaway cluster started once per
//! test process by `scripts/pg-test.sh --watch` (skipped, saying why, only where PostgreSQL's
//! binaries are missing). Each PostgreSQL store is a fresh database.

use super::*;
use crate::walking::{self, WalkingParams};
use crate::{NcdConfig, ncd};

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
    let url = dir.path().join("gait.db").to_str().unwrap().to_string();
    let store = Store::connect(&url).await.unwrap();
    assert_eq!(store.backend(), Backend::Sqlite);
    let mut out = vec![Db {
        name: "sqlite",
        store,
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

/// A small fitted model (10 s of generated walking).
fn model() -> Model {
    let w = walking::generate(&WalkingParams {
        rate_hz: 100.0,
        duration_s: 10.0,
        ..WalkingParams::default()
    })
    .unwrap();
    ncd::fit(
        &w.series,
        &NcdConfig {
            overlap: 0.8,
            ..NcdConfig::default()
        },
    )
    .unwrap()
    .model
}

#[tokio::test]
async fn versions_reload_byte_for_byte_on_both_engines() {
    let m = model();
    let bytes = codec::encode(&m);
    for db in stores("gait versions").await {
        let n = db.name;
        assert_eq!(db.store.put("walker", &m).await.unwrap(), 1, "{n}");
        assert_eq!(db.store.put("walker", &m).await.unwrap(), 2, "{n}");
        assert_eq!(db.store.put("other", &m).await.unwrap(), 1, "{n}");
        db.store.close().await;
        // Another process's view of the same database.
        let again = Store::connect(&db.url).await.unwrap();
        let v1 = again.get("walker", Some(1)).await.unwrap();
        assert_eq!(v1.bytes, bytes, "{n}");
        assert_eq!(v1.model, m, "{n}");
        assert_eq!(again.get("walker", None).await.unwrap().version, 2, "{n}");
        let e = again.get("walker", Some(3)).await.unwrap_err();
        assert_eq!(e.code(), tonic::Code::NotFound, "{n}: {e}");
        assert!(e.to_string().contains("walker@3"), "{n}: {e}");
        let e = again.get("nobody", None).await.unwrap_err();
        assert_eq!(e.code(), tonic::Code::NotFound, "{n}: {e}");
        // A bad name is refused before anything is written.
        let e = again.put("bad name", &m).await.unwrap_err();
        assert_eq!(e.code(), tonic::Code::InvalidArgument, "{n}: {e}");
        again.close().await;
    }
}

#[tokio::test]
async fn two_services_on_one_database_number_versions_without_a_clash() {
    let m = model();
    for db in stores("gait concurrent puts").await {
        let n = db.name;
        // A second store on the same database: a replica of the gait service.
        let other = Store::connect(&db.url).await.unwrap();
        let mut puts = Vec::new();
        for i in 0..8 {
            let s = if i % 2 == 0 {
                db.store.clone()
            } else {
                other.clone()
            };
            let m = m.clone();
            puts.push(tokio::spawn(async move { s.put("shared", &m).await }));
        }
        let mut versions = Vec::new();
        for p in puts {
            versions.push(p.await.unwrap().unwrap());
        }
        versions.sort_unstable();
        assert_eq!(versions, (1..=8).collect::<Vec<u32>>(), "{n}");
        assert_eq!(other.get("shared", None).await.unwrap().version, 8, "{n}");
        other.close().await;
        db.store.close().await;
    }
}

#[test]
fn the_url_is_chosen_from_file_then_environment_then_default() {
    let dir = tempfile::tempdir().unwrap();
    let default = dir.path().join("gait.db");
    let f = dir.path().join("url");
    std::fs::write(&f, "postgres://dyad:pw@db/gait\nignored\n").unwrap();
    assert_eq!(
        database_url(Some(&f), &default).unwrap(),
        "postgres://dyad:pw@db/gait"
    );
    std::fs::write(&f, "\n").unwrap();
    let e = database_url(Some(&f), &default).unwrap_err().to_string();
    assert!(e.contains("is empty"), "{e}");
    if std::env::var(URL_VAR).is_err() {
        assert_eq!(
            database_url(None, &default).unwrap(),
            default.to_string_lossy()
        );
    }
}
