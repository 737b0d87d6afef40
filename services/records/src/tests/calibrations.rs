//! Calibrations: stored per participant, session and arm, listed both ways, idempotent, and
//! validated (finite, in range, known ids) with nothing written on a refusal.

use dyad_proto::device::v1 as dpb;

use super::*;

pub(crate) fn calibration(id: &str, pid: &str, sid: &str) -> pb::Calibration {
    pb::Calibration {
        calibration_id: id.into(),
        participant_id: pid.into(),
        session_id: sid.into(),
        arm_role: common::ArmRole::Paretic as i32,
        measured: Some(dpb::Calibration {
            arm_weight_n: 24.75,
            max_abduction_force_n: 31.2,
            abduction_tries_n: vec![28.0, 31.2, 0.1 + 0.2],
            workspace: Some(dpb::Workspace {
                cell_m: 0.02,
                origin_x_m: -0.15,
                origin_y_m: -0.1,
                nx: 15,
                ny: 10,
                covered: vec![0, 1, 2, 16, 17, 149],
            }),
        }),
        created_at: String::new(),
    }
}

#[tokio::test]
async fn calibrations_round_trip_by_participant_and_session() {
    let f = fixture().await;
    let svc = &f.svc;
    seed_p1_s1_t1(svc).await;
    svc.create_session(clinician().request(session("S2", "P1")))
        .await
        .unwrap();

    let first = svc
        .record_calibration(researcher().request(calibration("K1", "P1", "S1")))
        .await
        .unwrap()
        .into_inner();
    assert_rfc3339(&first.created_at);
    assert_eq!(
        first,
        pb::Calibration {
            created_at: first.created_at.clone(),
            ..calibration("K1", "P1", "S1")
        }
    );
    let mut other_arm = calibration("K2", "P1", "S2");
    other_arm.arm_role = common::ArmRole::Nonparetic as i32;
    svc.record_calibration(clinician().request(other_arm.clone()))
        .await
        .unwrap();

    let list = |req: pb::ListCalibrationsRequest| {
        let svc = svc.clone();
        async move {
            svc.list_calibrations(clinician().request(req))
                .await
                .map(|r| {
                    r.into_inner()
                        .calibrations
                        .into_iter()
                        .map(|c| c.calibration_id)
                        .collect::<Vec<_>>()
                })
        }
    };
    let by_participant = list(pb::ListCalibrationsRequest {
        participant_id: "P1".into(),
        session_id: String::new(),
    })
    .await
    .unwrap();
    assert_eq!(by_participant, ["K1", "K2"]);
    let by_session = list(pb::ListCalibrationsRequest {
        participant_id: String::new(),
        session_id: "S2".into(),
    })
    .await
    .unwrap();
    assert_eq!(by_session, ["K2"]);

    // Everything comes back bit for bit, the tries' 0.1 + 0.2 included.
    let back = svc
        .list_calibrations(researcher().request(pb::ListCalibrationsRequest {
            participant_id: String::new(),
            session_id: "S1".into(),
        }))
        .await
        .unwrap()
        .into_inner()
        .calibrations;
    assert_eq!(back, vec![first.clone()]);
    let tries = &back[0].measured.as_ref().unwrap().abduction_tries_n;
    assert_eq!(tries[2].to_bits(), (0.1f64 + 0.2).to_bits());

    // Idempotent repeat: the stored record, nothing written.
    let before = counts(svc).await;
    let again = svc
        .record_calibration(researcher().request(calibration("K1", "P1", "S1")))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(again, first);
    assert_eq!(counts(svc).await, before);
    // The same id with other content is ALREADY_EXISTS.
    let mut changed = calibration("K1", "P1", "S1");
    changed.measured.as_mut().unwrap().arm_weight_n = 25.0;
    let e = svc
        .record_calibration(researcher().request(changed))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::AlreadyExists, "{e:?}");

    // Neither or both scopes: INVALID_ARGUMENT; an unknown one: NOT_FOUND.
    for (p, s) in [("", ""), ("P1", "S1")] {
        let e = list(pb::ListCalibrationsRequest {
            participant_id: p.into(),
            session_id: s.into(),
        })
        .await
        .unwrap_err();
        assert_eq!(e.code(), Code::InvalidArgument);
    }
    let e = list(pb::ListCalibrationsRequest {
        participant_id: "P9".into(),
        session_id: String::new(),
    })
    .await
    .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    assert!(e.message().contains("P9"), "{}", e.message());
}

#[tokio::test]
async fn a_calibration_must_name_a_session_of_its_participant() {
    let f = fixture().await;
    let svc = &f.svc;
    seed_p1_s1_t1(svc).await;
    svc.create_participant(clinician().request(participant("P2", "S08")))
        .await
        .unwrap();
    let before = counts(svc).await;

    let e = svc
        .record_calibration(clinician().request(calibration("K1", "P2", "S1")))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().contains("session_id"), "{}", e.message());
    let e = svc
        .record_calibration(clinician().request(calibration("K1", "P1", "S9")))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    assert!(e.message().contains("S9"), "{}", e.message());
    assert_eq!(counts(svc).await, before, "refusals write nothing");
}

#[tokio::test]
async fn invalid_calibrations_are_refused_naming_the_field_and_write_nothing() {
    let f = fixture().await;
    let svc = &f.svc;
    seed_p1_s1_t1(svc).await;
    let before = counts(svc).await;

    type Edit = fn(&mut pb::Calibration);
    fn m(c: &mut pb::Calibration) -> &mut dpb::Calibration {
        c.measured.as_mut().unwrap()
    }
    fn w(c: &mut pb::Calibration) -> &mut dpb::Workspace {
        m(c).workspace.as_mut().unwrap()
    }
    let cases: Vec<(&str, Edit)> = vec![
        ("calibration_id", |c| c.calibration_id = "K 1".into()),
        ("calibration_id", |c| c.calibration_id.clear()),
        ("arm_role", |c| c.arm_role = 0),
        ("arm_role", |c| c.arm_role = 9),
        ("measured", |c| c.measured = None),
        ("measured.workspace", |c| m(c).workspace = None),
        ("measured.arm_weight_n", |c| m(c).arm_weight_n = f64::NAN),
        ("measured.arm_weight_n", |c| m(c).arm_weight_n = -1.0),
        ("measured.max_abduction_force_n", |c| {
            m(c).max_abduction_force_n = 600.0;
        }),
        ("measured.max_abduction_force_n", |c| {
            m(c).max_abduction_force_n = f64::INFINITY;
        }),
        ("measured.abduction_tries_n[1]", |c| {
            m(c).abduction_tries_n[1] = f64::NAN;
        }),
        ("measured.abduction_tries_n[0]", |c| {
            m(c).abduction_tries_n[0] = 40.0;
        }),
        ("measured.workspace.cell_m", |c| w(c).cell_m = 0.0),
        ("measured.workspace.cell_m", |c| w(c).cell_m = f64::NAN),
        ("measured.workspace.origin_x_m", |c| w(c).origin_x_m = 2.0),
        ("measured.workspace.origin_y_m", |c| {
            w(c).origin_y_m = f64::NEG_INFINITY;
        }),
        ("measured.workspace.nx", |c| w(c).nx = 0),
        ("measured.workspace.ny", |c| w(c).ny = 101),
        ("measured.workspace.covered", |c| w(c).covered.clear()),
        ("measured.workspace.covered[5]", |c| w(c).covered[5] = 150),
        ("measured.workspace.covered[1]", |c| w(c).covered[1] = 0),
    ];
    for (field, edit) in cases {
        let mut c = calibration("K1", "P1", "S1");
        edit(&mut c);
        let e = svc
            .record_calibration(clinician().request(c))
            .await
            .unwrap_err();
        assert_eq!(e.code(), Code::InvalidArgument, "{field}: {e:?}");
        assert!(
            e.message().starts_with(field),
            "expected {field}: {}",
            e.message()
        );
    }
    assert_eq!(counts(svc).await, before, "refusals write nothing");

    // The bounds themselves are accepted.
    let mut edge = calibration("K1", "P1", "S1");
    *m(&mut edge) = dpb::Calibration {
        arm_weight_n: 0.0,
        max_abduction_force_n: 500.0,
        abduction_tries_n: vec![500.0, 0.0],
        workspace: Some(dpb::Workspace {
            cell_m: 0.1,
            origin_x_m: -1.0,
            origin_y_m: 1.0,
            nx: 100,
            ny: 100,
            covered: vec![9999],
        }),
    };
    svc.record_calibration(clinician().request(edge))
        .await
        .unwrap();
}
