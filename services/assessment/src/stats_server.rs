//! gRPC mapping of `dyad.assessment.v1.Statistics` (proto/dyad/assessment/v1/stats.proto)
//! onto [`crate::stats`]. Inline tables need nothing else; stored scores are read from
//! records on behalf of the caller (its `x-dyad-actor` / `x-dyad-role` metadata and the
//! request's remaining deadline are passed on). The statistics run on the blocking pool.
//!
//! The assessment server registers it with [`service`] next to `Assessment`, under
//! [`SERVICE_NAME`].

use std::net::SocketAddr;

use dyad_kit::Error;
use dyad_kit::auth::Caller;
use dyad_kit::server::MAX_MESSAGE_BYTES;
use dyad_proto::assessment::v1 as pb;
use pb::statistics_server::{Statistics, StatisticsServer};
use tonic::{Request, Response, Status};

use crate::stats::anova::{RmAnova, rm_anova};
use crate::stats::bootstrap::{BootstrapCi, CorrelationKind, correlation_ci, percent_loss_ci};
use crate::stats::correlation::{pearson, spearman};
use crate::stats::pairwise::{Adjust, Pairwise, pairwise_t};
use crate::stats::records_rows::{ConditionFactor, StatsRecords, StoredQuery, Summary};
use crate::stats::table::{Duplicates, LongTable, Row, WithinDesign};
use crate::stats::ttest::{TTest, TTestKind, t_test};
use crate::stats::{check_level, level_or_default, paired_by_subject, t_test_table};

/// Fully qualified gRPC service name, for health and reflection.
pub const SERVICE_NAME: &str = "dyad.assessment.v1.Statistics";

/// The Statistics service.
#[derive(Debug, Clone, Default)]
pub struct StatsService {
    records: StatsRecords,
}

impl StatsService {
    /// A service reading stored scores from records at `records_addr` (`None`: inline tables
    /// only; stored-score requests are FAILED_PRECONDITION).
    pub fn new(records_addr: Option<SocketAddr>) -> Result<Self, Error> {
        Ok(StatsService {
            records: StatsRecords::new(records_addr)?,
        })
    }
}

/// The tonic server of the Statistics service, with the platform's message-size limits.
pub fn service(records_addr: Option<SocketAddr>) -> Result<StatisticsServer<StatsService>, Error> {
    Ok(StatisticsServer::new(StatsService::new(records_addr)?)
        .max_decoding_message_size(MAX_MESSAGE_BYTES)
        .max_encoding_message_size(MAX_MESSAGE_BYTES))
}

/// Prefixes the field named by an INVALID_ARGUMENT message with where it sits in the request.
fn at(prefix: &str) -> impl Fn(Error) -> Error + '_ {
    move |e| match e {
        Error::InvalidArgument(m) => Error::InvalidArgument(format!("{prefix}{m}")),
        other => other,
    }
}

fn duplicates(p: i32) -> Result<Duplicates, Error> {
    match pb::DuplicatePolicy::try_from(p) {
        Ok(pb::DuplicatePolicy::Unspecified | pb::DuplicatePolicy::Refuse) => {
            Ok(Duplicates::Refuse)
        }
        Ok(pb::DuplicatePolicy::Mean) => Ok(Duplicates::Mean),
        Err(_) => Err(Error::invalid(
            "data.duplicates",
            p,
            "unknown duplicate policy",
        )),
    }
}

fn condition_factor(field: &str, v: i32) -> Result<ConditionFactor, Error> {
    use pb::ConditionFactor as C;
    match C::try_from(v) {
        Ok(C::Resonance) => Ok(ConditionFactor::Resonance),
        Ok(C::Arm) => Ok(ConditionFactor::Arm),
        Ok(C::Side) => Ok(ConditionFactor::Side),
        Ok(C::Haptics) => Ok(ConditionFactor::Haptics),
        Ok(C::Loading) => Ok(ConditionFactor::Loading),
        Ok(C::Task) => Ok(ConditionFactor::Task),
        Ok(C::Ball) => Ok(ConditionFactor::Ball),
        Ok(C::Unspecified) | Err(_) => Err(Error::invalid(field, v, "name a condition factor")),
    }
}

fn summary_pb(s: &Summary) -> pb::DataSummary {
    let n = |v: usize| u32::try_from(v).unwrap_or(u32::MAX);
    pb::DataSummary {
        rows: n(s.rows),
        subjects: n(s.subjects),
        skipped_incomplete: n(s.skipped_incomplete),
        skipped_excluded: n(s.skipped_excluded),
        skipped_unscored: n(s.skipped_unscored),
        skipped_filtered: n(s.skipped_filtered),
    }
}

/// An inline table as a domain table.
pub fn inline_table(t: &pb::StudyTable) -> Result<LongTable, Error> {
    let rows = t
        .rows
        .iter()
        .map(|r| Row {
            subject: r.subject.clone(),
            levels: r.levels.clone(),
            value: r.value,
        })
        .collect();
    LongTable::new(t.factors.clone(), rows).map_err(at("data.table."))
}

/// A stored-scores query as a domain query.
pub fn stored_query(s: &pb::StoredScores) -> Result<StoredQuery, Error> {
    let factors = s
        .factors
        .iter()
        .enumerate()
        .map(|(i, f)| condition_factor(&format!("data.stored.factors[{i}]"), *f))
        .collect::<Result<Vec<_>, _>>()?;
    let filters = s
        .filters
        .iter()
        .enumerate()
        .map(|(i, f)| {
            Ok((
                condition_factor(&format!("data.stored.filters[{i}].factor"), f.factor)?,
                f.level.clone(),
            ))
        })
        .collect::<Result<Vec<_>, Error>>()?;
    Ok(StoredQuery {
        session_ids: s.session_ids.clone(),
        value: s.value.clone(),
        method: s.method.clone(),
        factors,
        filters,
        include_excluded: s.include_excluded,
    })
}

impl StatsService {
    /// The table a request's `data` names, its duplicate policy and how it was assembled.
    async fn table<T>(
        &self,
        req: &Request<T>,
        data: &pb::StudyData,
    ) -> Result<(LongTable, Duplicates, Summary), Error> {
        let dups = duplicates(data.duplicates)?;
        match &data.source {
            None => Err(Error::invalid(
                "data.source",
                "unset",
                "give a table or stored scores",
            )),
            Some(pb::study_data::Source::Table(t)) => {
                let table = inline_table(t)?;
                let summary = Summary {
                    rows: table.rows().len(),
                    subjects: table.subjects().len(),
                    ..Summary::default()
                };
                Ok((table, dups, summary))
            }
            Some(pb::study_data::Source::Stored(s)) => {
                let q = stored_query(s)?;
                let caller = Caller::from_metadata(req.metadata())?;
                let deadline = dyad_kit::deadline::from_metadata(req.metadata());
                let (table, summary) = self
                    .records
                    .load(&caller, deadline, &q)
                    .await
                    .map_err(at("data."))?;
                tracing::info!(
                    sessions = q.session_ids.len(),
                    rows = summary.rows,
                    subjects = summary.subjects,
                    "study table from stored scores"
                );
                Ok((table, dups, summary))
            }
        }
    }
}

/// Runs CPU work off the async workers.
async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> Result<T, Error> + Send + 'static,
) -> Result<T, Status> {
    Ok(tokio::task::spawn_blocking(f)
        .await
        .map_err(Error::internal)??)
}

fn ci_pb(c: &BootstrapCi, data: Option<pb::DataSummary>) -> pb::BootstrapInterval {
    pb::BootstrapInterval {
        estimate: c.estimate,
        lower: c.lower,
        upper: c.upper,
        confidence_level: c.conf_level,
        resamples: u32::try_from(c.resamples).unwrap_or(u32::MAX),
        used: u32::try_from(c.used).unwrap_or(u32::MAX),
        seed: c.seed,
        data,
    }
}

fn t_test_pb(
    kind: TTestKind,
    levels: (String, String),
    r: &TTest,
    data: Option<pb::DataSummary>,
) -> pb::TTestResponse {
    pb::TTestResponse {
        method: kind.as_str().into(),
        x_level: levels.0,
        y_level: levels.1,
        t: r.t,
        df: r.df,
        p: r.p,
        conf_low: r.conf_int.0,
        conf_high: r.conf_int.1,
        confidence_level: r.conf_level,
        mean_difference: r.mean_difference,
        mean_x: r.mean_x,
        mean_y: r.mean_y,
        stderr: r.stderr,
        n_x: u32::try_from(r.n_x).unwrap_or(u32::MAX),
        n_y: u32::try_from(r.n_y).unwrap_or(u32::MAX),
        data,
    }
}

/// The ANOVA as its response message.
pub fn anova_pb(a: &RmAnova, data: Option<pb::DataSummary>) -> pb::RepeatedMeasuresAnovaResponse {
    pb::RepeatedMeasuresAnovaResponse {
        subjects: u32::try_from(a.subjects).unwrap_or(u32::MAX),
        effects: a
            .effects
            .iter()
            .map(|e| pb::AnovaEffect {
                effect: e.effect.clone(),
                dfn: e.dfn,
                dfd: e.dfd,
                f: e.f,
                p: e.p,
                ges: e.ges,
                ssn: e.ssn,
                ssd: e.ssd,
            })
            .collect(),
        mauchly: a
            .mauchly
            .iter()
            .map(|m| pb::MauchlyTest {
                effect: m.effect.clone(),
                w: m.w,
                p: m.p,
            })
            .collect(),
        sphericity: a
            .sphericity
            .iter()
            .map(|s| pb::SphericityCorrection {
                effect: s.effect.clone(),
                gg_epsilon: s.gg_epsilon,
                p_gg: s.p_gg,
                hf_epsilon: s.hf_epsilon,
                p_hf: s.p_hf,
            })
            .collect(),
        data,
    }
}

fn pairwise_pb(r: &Pairwise, data: Option<pb::DataSummary>) -> pb::PairwiseTTestResponse {
    pb::PairwiseTTestResponse {
        method: r.method.into(),
        adjust: r.adjust.as_str().into(),
        levels: r.levels.clone(),
        comparisons: r
            .comparisons
            .iter()
            .map(|c| pb::PairwiseComparison {
                a: c.a.clone(),
                b: c.b.clone(),
                p: c.p,
                p_unadjusted: c.p_unadjusted,
            })
            .collect(),
        data,
    }
}

/// The study data of a request that cannot do without it.
fn required_data(data: &Option<pb::StudyData>) -> Result<pb::StudyData, Error> {
    data.clone()
        .ok_or_else(|| Error::invalid("data", "unset", "give the study data"))
}

fn conf_level(v: f64) -> Result<f64, Error> {
    let l = level_or_default(v);
    check_level(l)?;
    Ok(l)
}

#[tonic::async_trait]
impl Statistics for StatsService {
    async fn correlate(
        &self,
        req: Request<pb::CorrelateRequest>,
    ) -> Result<Response<pb::CorrelateResponse>, Status> {
        let (x, y, summary) = match &req.get_ref().data {
            None => (req.get_ref().x.clone(), req.get_ref().y.clone(), None),
            Some(data) => {
                let (table, dups, summary) = self.table(&req, data).await?;
                let r = req.get_ref();
                let (_, x, y) = paired_by_subject(&table, &r.factor, &r.x_level, &r.y_level, dups)?;
                (x, y, Some(summary_pb(&summary)))
            }
        };
        let r = req.into_inner();
        let level = conf_level(r.confidence_level)?;
        let out = blocking(move || {
            let p = pearson(&x, &y, level)?;
            let s = spearman(&x, &y)?;
            let boot = |kind| -> Result<Option<pb::BootstrapInterval>, Error> {
                if r.bootstrap_resamples == 0 {
                    return Ok(None);
                }
                let ci =
                    correlation_ci(&x, &y, kind, r.bootstrap_resamples as usize, r.seed, level)
                        .map_err(at("bootstrap_resamples: "))?;
                Ok(Some(ci_pb(&ci, None)))
            };
            Ok(pb::CorrelateResponse {
                n: u32::try_from(p.n).unwrap_or(u32::MAX),
                pearson: Some(pb::PearsonResult {
                    r: p.r,
                    t: p.t,
                    df: p.df,
                    p: p.p,
                    has_conf_int: p.conf_int.is_some(),
                    conf_low: p.conf_int.map_or(0.0, |c| c.0),
                    conf_high: p.conf_int.map_or(0.0, |c| c.1),
                }),
                spearman: Some(pb::SpearmanResult {
                    rho: s.rho,
                    s: s.s,
                    p: s.p,
                    method: s.method.as_str().into(),
                    ties: s.ties,
                }),
                pearson_bootstrap: boot(CorrelationKind::Pearson)?,
                spearman_bootstrap: boot(CorrelationKind::Spearman)?,
                data: summary,
            })
        })
        .await?;
        Ok(Response::new(out))
    }

    async fn t_test(
        &self,
        req: Request<pb::TTestRequest>,
    ) -> Result<Response<pb::TTestResponse>, Status> {
        let r = req.get_ref();
        let kind = match (r.paired, r.var_equal) {
            (true, true) => {
                return Err(
                    Error::invalid("var_equal", true, "applies to unpaired tests only").into(),
                );
            }
            (true, false) => TTestKind::Paired,
            (false, true) => TTestKind::Pooled,
            (false, false) => TTestKind::Welch,
        };
        let level = conf_level(r.confidence_level)?;
        let out = match &r.data {
            None => {
                let (x, y) = (r.x.clone(), r.y.clone());
                blocking(move || {
                    Ok(t_test_pb(
                        kind,
                        (String::new(), String::new()),
                        &t_test(kind, &x, &y, level)?,
                        None,
                    ))
                })
                .await?
            }
            Some(data) => {
                let (table, dups, summary) = self.table(&req, data).await?;
                let r = req.into_inner();
                blocking(move || {
                    let (a, b, t) = t_test_table(&table, &r.factor, &r.levels, kind, level, dups)?;
                    Ok(t_test_pb(kind, (a, b), &t, Some(summary_pb(&summary))))
                })
                .await?
            }
        };
        Ok(Response::new(out))
    }

    async fn repeated_measures_anova(
        &self,
        req: Request<pb::RepeatedMeasuresAnovaRequest>,
    ) -> Result<Response<pb::RepeatedMeasuresAnovaResponse>, Status> {
        let data = required_data(&req.get_ref().data)?;
        let (table, dups, summary) = self.table(&req, &data).await?;
        let within = req.into_inner().within;
        let out = blocking(move || {
            let within = if within.is_empty() {
                table.factors().to_vec()
            } else {
                within
            };
            let t = table.select(&within)?;
            let design = WithinDesign::from_table(&t, dups)?;
            Ok(anova_pb(&rm_anova(&design)?, Some(summary_pb(&summary))))
        })
        .await?;
        Ok(Response::new(out))
    }

    async fn pairwise_t_test(
        &self,
        req: Request<pb::PairwiseTTestRequest>,
    ) -> Result<Response<pb::PairwiseTTestResponse>, Status> {
        let data = required_data(&req.get_ref().data)?;
        let adjust = match pb::PAdjustMethod::try_from(req.get_ref().adjust) {
            Ok(pb::PAdjustMethod::Unspecified | pb::PAdjustMethod::Bonferroni) => {
                Adjust::Bonferroni
            }
            Ok(pb::PAdjustMethod::Holm) => Adjust::Holm,
            Ok(pb::PAdjustMethod::None) => Adjust::None,
            Err(_) => {
                return Err(
                    Error::invalid("adjust", req.get_ref().adjust, "unknown adjustment").into(),
                );
            }
        };
        let (table, dups, summary) = self.table(&req, &data).await?;
        let r = req.into_inner();
        let out = blocking(move || {
            let p = pairwise_t(&table, &r.factor, r.paired, r.pool_sd, adjust, dups)?;
            Ok(pairwise_pb(&p, Some(summary_pb(&summary))))
        })
        .await?;
        Ok(Response::new(out))
    }

    async fn percent_loss_interval(
        &self,
        req: Request<pb::PercentLossIntervalRequest>,
    ) -> Result<Response<pb::BootstrapInterval>, Status> {
        let (reference, test, summary) = match &req.get_ref().data {
            None => (
                req.get_ref().reference.clone(),
                req.get_ref().test.clone(),
                None,
            ),
            Some(data) => {
                let (table, dups, summary) = self.table(&req, data).await?;
                let r = req.get_ref();
                let (_, a, b) =
                    paired_by_subject(&table, &r.factor, &r.reference_level, &r.test_level, dups)
                        .map_err(|e| match e {
                        Error::InvalidArgument(m) => Error::InvalidArgument(
                            m.replace("x_level", "reference_level")
                                .replace("y_level", "test_level"),
                        ),
                        other => other,
                    })?;
                (a, b, Some(summary_pb(&summary)))
            }
        };
        let r = req.into_inner();
        let level = conf_level(r.confidence_level)?;
        let out = blocking(move || {
            let ci = percent_loss_ci(&reference, &test, r.resamples as usize, r.seed, level)?;
            Ok(ci_pb(&ci, summary))
        })
        .await?;
        Ok(Response::new(out))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(rows: &[(&str, &str, f64)]) -> pb::StudyData {
        pb::StudyData {
            source: Some(pb::study_data::Source::Table(pb::StudyTable {
                factors: vec!["resonance".into()],
                rows: rows
                    .iter()
                    .map(|(s, l, v)| pb::StudyRow {
                        subject: (*s).into(),
                        levels: vec![(*l).into()],
                        value: *v,
                    })
                    .collect(),
            })),
            duplicates: 0,
        }
    }

    fn oneway() -> pb::StudyData {
        table(&[
            ("a", "0.5", 1.0),
            ("a", "1", 2.0),
            ("a", "1.5", 4.0),
            ("b", "0.5", 2.0),
            ("b", "1", 2.5),
            ("b", "1.5", 5.0),
            ("c", "0.5", 0.5),
            ("c", "1", 2.0),
            ("c", "1.5", 3.0),
            ("d", "0.5", 1.5),
            ("d", "1", 3.5),
            ("d", "1.5", 3.0),
        ])
    }

    #[test]
    fn service_name_matches_generated_code() {
        use tonic::server::NamedService;
        assert_eq!(
            SERVICE_NAME,
            <StatisticsServer<StatsService> as NamedService>::NAME
        );
    }

    #[tokio::test]
    async fn anova_and_pairwise_over_an_inline_table() {
        let svc = StatsService::default();
        let a = svc
            .repeated_measures_anova(Request::new(pb::RepeatedMeasuresAnovaRequest {
                data: Some(oneway()),
                within: vec![],
            }))
            .await
            .unwrap()
            .into_inner();
        assert_eq!(a.effects[0].effect, "resonance");
        assert_eq!((a.effects[0].dfn, a.effects[0].dfd), (2.0, 6.0));
        assert_eq!(a.sphericity.len(), 1);
        assert_eq!(a.data.unwrap().subjects, 4);
        let p = svc
            .pairwise_t_test(Request::new(pb::PairwiseTTestRequest {
                data: Some(oneway()),
                factor: "resonance".into(),
                paired: true,
                pool_sd: None,
                adjust: 0,
            }))
            .await
            .unwrap()
            .into_inner();
        assert_eq!(p.adjust, "bonferroni");
        assert_eq!(p.comparisons.len(), 3);
        assert_eq!(
            (p.comparisons[2].a.as_str(), p.comparisons[2].b.as_str()),
            ("1", "1.5")
        );
    }

    #[tokio::test]
    async fn correlate_t_test_and_percent_loss_inline() {
        let svc = StatsService::default();
        let c = svc
            .correlate(Request::new(pb::CorrelateRequest {
                x: vec![1.0, 2.0, 3.0, 4.0, 5.0],
                y: vec![2.0, 1.0, 4.0, 3.5, 6.0],
                bootstrap_resamples: 200,
                seed: 3,
                ..Default::default()
            }))
            .await
            .unwrap()
            .into_inner();
        assert_eq!(c.n, 5);
        assert!(c.pearson.unwrap().has_conf_int);
        assert_eq!(c.spearman.unwrap().method, "exact");
        assert!(c.pearson_bootstrap.is_some());
        let t = svc
            .t_test(Request::new(pb::TTestRequest {
                data: Some(oneway()),
                factor: "resonance".into(),
                levels: vec!["0.5".into(), "1.5".into()],
                paired: true,
                ..Default::default()
            }))
            .await
            .unwrap()
            .into_inner();
        assert_eq!((t.method.as_str(), t.df), ("paired", 3.0));
        let ci = svc
            .percent_loss_interval(Request::new(pb::PercentLossIntervalRequest {
                data: Some(oneway()),
                factor: "resonance".into(),
                reference_level: "1.5".into(),
                test_level: "0.5".into(),
                resamples: 100,
                seed: 1,
                ..Default::default()
            }))
            .await
            .unwrap()
            .into_inner();
        assert!(ci.lower <= ci.estimate && ci.estimate <= ci.upper);
    }

    #[tokio::test]
    async fn bad_input_is_invalid_argument_naming_the_field() {
        let svc = StatsService::default();
        let mut data = oneway();
        if let Some(pb::study_data::Source::Table(t)) = &mut data.source {
            t.rows[4].value = f64::NAN;
        }
        let e = svc
            .repeated_measures_anova(Request::new(pb::RepeatedMeasuresAnovaRequest {
                data: Some(data),
                within: vec![],
            }))
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::InvalidArgument);
        assert!(
            e.message().starts_with("data.table.rows[4].value"),
            "{}",
            e.message()
        );

        let mut data = oneway();
        if let Some(pb::study_data::Source::Table(t)) = &mut data.source {
            t.rows.pop();
        }
        let e = svc
            .repeated_measures_anova(Request::new(pb::RepeatedMeasuresAnovaRequest {
                data: Some(data),
                within: vec![],
            }))
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::InvalidArgument);
        assert!(
            e.message()
                .contains("subject \"d\" has no value at resonance=1.5"),
            "{}",
            e.message()
        );

        let e = svc
            .repeated_measures_anova(Request::new(pb::RepeatedMeasuresAnovaRequest {
                data: Some(oneway()),
                within: vec!["arm".into()],
            }))
            .await
            .unwrap_err();
        assert!(e.message().contains("unknown factor"), "{}", e.message());
    }

    #[tokio::test]
    async fn stored_scores_need_a_caller_and_records() {
        let svc = StatsService::default();
        let data = pb::StudyData {
            source: Some(pb::study_data::Source::Stored(pb::StoredScores {
                session_ids: vec!["sess-1".into()],
                value: "energy_at_resonance".into(),
                factors: vec![pb::ConditionFactor::Resonance as i32],
                ..Default::default()
            })),
            duplicates: 0,
        };
        let req = || pb::RepeatedMeasuresAnovaRequest {
            data: Some(data.clone()),
            within: vec![],
        };
        let e = svc
            .repeated_measures_anova(Request::new(req()))
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::Unauthenticated);
        let caller = Caller {
            actor: "staff-1".into(),
            role: dyad_kit::auth::Role::Researcher,
        };
        let e = svc
            .repeated_measures_anova(caller.request(req()))
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::FailedPrecondition, "{}", e.message());

        let mut bad = data.clone();
        if let Some(pb::study_data::Source::Stored(s)) = &mut bad.source {
            s.factors = vec![0];
        }
        let e = svc
            .repeated_measures_anova(caller.request(pb::RepeatedMeasuresAnovaRequest {
                data: Some(bad),
                within: vec![],
            }))
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::InvalidArgument);
        assert!(
            e.message().starts_with("data.stored.factors[0]"),
            "{}",
            e.message()
        );
    }

    /// Stored scores through a real records server (SQLite in a temporary directory): the
    /// table built from them gives the same ANOVA as the same values inline, and skipped trials
    /// are counted.
    #[tokio::test]
    async fn stored_scores_through_records() {
        use dyad_proto::common::v1 as cpb;
        use dyad_proto::records::v1 as rpb;
        use rpb::records_client::RecordsClient;

        let dir = tempfile::tempdir().unwrap();
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let db = dir.path().join("records.db");
        let server = tokio::spawn(async move {
            let limits = dyad_kit::server::Limits::default();
            dyad_records::server::serve(listener, &db, &limits, async {
                let _ = stopped.await;
            })
            .await
        });
        let clinician = Caller {
            actor: "staff-1".into(),
            role: dyad_kit::auth::Role::Clinician,
        };
        let mut rc = RecordsClient::connect(format!("http://{addr}"))
            .await
            .unwrap();
        let series = cpb::TimeSeries {
            sample_rate_hz: 20.0,
            start_time_s: 0.0,
            channels: ["fx", "fy"]
                .iter()
                .map(|n| cpb::Channel {
                    name: (*n).into(),
                    unit: "N".into(),
                    values: vec![0.5; 40],
                })
                .collect(),
        };
        let values = [
            [1.0, 2.0, 4.0],
            [2.0, 2.5, 5.0],
            [0.5, 2.0, 3.0],
            [1.5, 3.5, 3.0],
        ];
        let levels = [0.5, 1.0, 1.5];
        let mut inline = Vec::new();
        for (p, row) in values.iter().enumerate() {
            let pid = format!("p{p}");
            let sid = format!("s{p}");
            rc.create_participant(clinician.request(rpb::Participant {
                participant_id: pid.clone(),
                code: format!("S{p:02}"),
                group: cpb::Group::Stroke as i32,
                ..Default::default()
            }))
            .await
            .unwrap();
            rc.create_session(clinician.request(rpb::Session {
                session_id: sid.clone(),
                participant_id: pid.clone(),
                protocol: "stroke".into(),
                ..Default::default()
            }))
            .await
            .unwrap();
            let mut ordinal = 0;
            let mut store = |status: &str, res: f64, value: f64, excluded: bool| {
                let tid = format!("{sid}-t{ordinal}");
                let trial = rpb::Trial {
                    trial_id: tid.clone(),
                    session_id: sid.clone(),
                    ordinal,
                    conditions: Some(cpb::TrialConditions {
                        task: cpb::Task::BallInBowl as i32,
                        resonance_hz: res,
                        arm_role: cpb::ArmRole::Paretic as i32,
                        ..Default::default()
                    }),
                    status: status.into(),
                    series: Some(series.clone()),
                    ..Default::default()
                };
                let score = rpb::Score {
                    score_id: format!("{tid}-score"),
                    trial_id: tid,
                    method: "standard".into(),
                    code_version: "test".into(),
                    energy_at_resonance: value,
                    excluded,
                    exclusion_reason: if excluded {
                        "too short".into()
                    } else {
                        String::new()
                    },
                    ..Default::default()
                };
                ordinal += 1;
                (trial, score)
            };
            let mut trials: Vec<(rpb::Trial, rpb::Score)> = row
                .iter()
                .zip(levels)
                .map(|(v, res)| store("completed", res, *v, false))
                .collect();
            trials.push(store("aborted", 1.0, 9.0, false));
            trials.push(store("completed", 1.0, 9.0, true));
            for (t, sc) in trials {
                let aborted = t.status == "aborted";
                rc.store_trial(clinician.request(t)).await.unwrap();
                if !aborted {
                    rc.store_score(clinician.request(sc)).await.unwrap();
                }
            }
            for (v, res) in row.iter().zip(levels) {
                inline.push((pid.clone(), format!("{res}"), *v));
            }
        }

        let svc = StatsService::new(Some(addr)).unwrap();
        let stored = pb::StudyData {
            source: Some(pb::study_data::Source::Stored(pb::StoredScores {
                session_ids: (0..4).map(|p| format!("s{p}")).collect(),
                value: "energy_at_resonance".into(),
                factors: vec![pb::ConditionFactor::Resonance as i32],
                ..Default::default()
            })),
            duplicates: 0,
        };
        let researcher = Caller {
            actor: "staff-2".into(),
            role: dyad_kit::auth::Role::Researcher,
        };
        let a = svc
            .repeated_measures_anova(researcher.request(pb::RepeatedMeasuresAnovaRequest {
                data: Some(stored),
                within: vec![],
            }))
            .await
            .unwrap()
            .into_inner();
        let rows: Vec<(&str, &str, f64)> = inline
            .iter()
            .map(|(s, l, v)| (s.as_str(), l.as_str(), *v))
            .collect();
        let b = svc
            .repeated_measures_anova(Request::new(pb::RepeatedMeasuresAnovaRequest {
                data: Some(table(&rows)),
                within: vec![],
            }))
            .await
            .unwrap()
            .into_inner();
        assert_eq!(a.effects, b.effects);
        assert_eq!(a.sphericity, b.sphericity);
        let summary = a.data.unwrap();
        assert_eq!((summary.rows, summary.subjects), (12, 4));
        assert_eq!(
            (summary.skipped_incomplete, summary.skipped_excluded),
            (4, 4)
        );
        let _ = stop.send(());
        let _ = server.await;
    }
}
