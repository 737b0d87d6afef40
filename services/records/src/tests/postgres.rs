//! PostgreSQL in the default suite (the whole suite runs there under `scripts/pg-test.sh`):
//! the schema, the write lock shared by two records services on one database, cascades, and
//! what only PostgreSQL's side has (several services migrating the same database at once).
//! Each test runs on a fresh database of [`pg::server`] (a throwaway cluster when
//! `DYAD_TEST_PG_URL` is not set), and is skipped, saying why, only on a machine without
//! PostgreSQL's binaries.

use super::*;

async fn two_stores(what: &str) -> Option<(RecordsService, RecordsService)> {
    let url = pg::fresh_database(what).await?;
    // Two services starting together on an empty database: the migration runs once (sqlx
    // takes PostgreSQL's advisory lock), and both open.
    let (a, b) = tokio::join!(Store::connect(&url), Store::connect(&url));
    let (a, b) = (a.expect("first store"), b.expect("second store"));
    assert_eq!(a.backend(), crate::store::Backend::Postgres);
    Some((RecordsService::new(a), RecordsService::new(b)))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn postgres_round_trip_cascade_and_two_services() {
    let Some((svc, other)) = two_stores("postgres_round_trip_cascade_and_two_services").await
    else {
        return;
    };
    seed_p1_s1_t1(&svc).await;
    svc.store_score(researcher().request(score("C1", "T1")))
        .await
        .unwrap();

    // The other service reads what this one wrote, bit for bit.
    let got = other
        .get_trial(researcher().request(pb::GetTrialRequest {
            trial_id: "T1".into(),
        }))
        .await
        .unwrap()
        .into_inner();
    assert_rfc3339(&got.created_at);
    let sent = trial("T1", "S1", 0);
    assert_eq!(
        pb::Trial {
            created_at: String::new(),
            ..got.clone()
        },
        sent
    );
    for (g, s) in got
        .series
        .iter()
        .flat_map(|s| &s.channels)
        .zip(sent.series.iter().flat_map(|s| &s.channels))
    {
        assert_eq!(bits(&g.values), bits(&s.values));
    }

    // Writers of both services at once: each create is checked and inserted under the
    // database's write lock, so all land and none collides.
    let mut tasks = tokio::task::JoinSet::new();
    for i in 1..=8u32 {
        let s = if i % 2 == 0 {
            svc.clone()
        } else {
            other.clone()
        };
        tasks.spawn(async move {
            s.store_trial(researcher().request(trial(&format!("W{i}"), "S1", i)))
                .await
                .map(|r| r.into_inner().created)
        });
    }
    while let Some(r) = tasks.join_next().await {
        assert!(r.unwrap().unwrap(), "every concurrent write is created");
    }
    // The same id from both services at once: one creates, the other is a repeat.
    let (a, b) = tokio::join!(
        svc.store_trial(researcher().request(trial("R1", "S1", 20))),
        other.store_trial(researcher().request(trial("R1", "S1", 20)))
    );
    let created = [
        a.unwrap().into_inner().created,
        b.unwrap().into_inner().created,
    ];
    assert_eq!(created.iter().filter(|c| **c).count(), 1, "{created:?}");
    assert_eq!(svc.store().count_rows("trials").await, 10);
    assert_eq!(svc.store().count_rows("trial_channels").await, 10 * 3);

    // Deleting a participant removes all of their data; the audit log stays.
    let audit_before = svc.store().count_rows("audit_log").await;
    sqlx::query("DELETE FROM participants WHERE participant_id = $1")
        .bind("P1")
        .execute(svc.store().pool())
        .await
        .expect("delete");
    for t in [
        "participants",
        "clinical_assessments",
        "sessions",
        "trials",
        "trial_channels",
        "scores",
    ] {
        assert_eq!(svc.store().count_rows(t).await, 0, "{t} cascades");
    }
    assert_eq!(svc.store().count_rows("audit_log").await, audit_before);
}

#[tokio::test]
async fn postgres_schema_checks_refuse_what_sqlite_refuses() {
    let Some(url) = pg::fresh_database("postgres_schema_checks_refuse_what_sqlite_refuses").await
    else {
        return;
    };
    let store = Store::connect(&url).await.unwrap();
    // A flag that is not 0/1, and an age out of range: the CHECKs of both schemas.
    for sql in [
        "INSERT INTO participants (participant_id, code, age, sex, dominant_hand, affected_side,
             years_since_stroke, grp, digest) VALUES ('P9', 'X9', 121, '', 'r', 'l', 0, 'G', 'd')",
        "INSERT INTO participants (participant_id, code, age, sex, dominant_hand, affected_side,
             years_since_stroke, grp, digest) VALUES ('P9', 'X9', 40, 'x', 'r', 'l', 0, 'G', 'd')",
    ] {
        assert!(
            sqlx::query(sql).execute(store.pool()).await.is_err(),
            "{sql}"
        );
    }
    assert_eq!(store.count_rows("participants").await, 0);
    // Reopening an up-to-date database applies nothing and keeps the rows.
    store.close().await;
    let again = RecordsService::new(Store::connect(&url).await.unwrap());
    seed_p1_s1_t1(&again).await;
    assert_eq!(again.store().count_rows("trials").await, 1);
}
