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
use dyad_proto::assessment::v1 as pb;
use pb::statistics_server::{Statistics, StatisticsServer};
use tonic::{Request, Response, Status};

use crate::server::records_rows::{StatsRecords, Summary};
use crate::stats::anova::rm_anova;
use crate::stats::bootstrap::{CorrelationKind, correlation_ci, percent_loss_ci};
use crate::stats::correlation::{pearson, spearman};
use crate::stats::lmm::{Contrasts, LmmOptions, fit_table};
use crate::stats::pairwise::{Adjust, pairwise_t};
use crate::stats::shapiro::{by_cells, shapiro_wilk};
use crate::stats::table::{Duplicates, LongTable, WithinDesign};
use crate::stats::ttest::{TTestKind, t_test};
use crate::stats::{paired_by_subject, t_test_table};

mod convert;
#[cfg(test)]
mod tests;

pub use convert::{anova_pb, inline_table, lmm_pb, stored_query};
use convert::{
    at, ci_pb, conf_level, duplicates, pairwise_pb, required_data, summary_pb, t_test_pb,
};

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
    Ok(dyad_kit::with_message_limits!(StatisticsServer::new(
        StatsService::new(records_addr)?
    )))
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

    async fn lmm(&self, req: Request<pb::LmmRequest>) -> Result<Response<pb::LmmResponse>, Status> {
        let data = required_data(&req.get_ref().data)?;
        if duplicates(data.duplicates)? == Duplicates::Mean {
            return Err(Error::invalid(
                "data.duplicates",
                "DUPLICATE_POLICY_MEAN",
                "a mixed model fits every row; rows are not averaged",
            )
            .into());
        }
        let contrasts = match pb::Contrasts::try_from(req.get_ref().contrasts) {
            Ok(pb::Contrasts::Unspecified | pb::Contrasts::Sum) => Contrasts::Sum,
            Ok(pb::Contrasts::Treatment) => Contrasts::Treatment,
            Err(_) => {
                return Err(Error::invalid(
                    "contrasts",
                    req.get_ref().contrasts,
                    "unknown contrasts",
                )
                .into());
            }
        };
        let (table, _, summary) = self.table(&req, &data).await?;
        let r = req.into_inner();
        let opts = LmmOptions {
            reml: !r.ml,
            contrasts,
        };
        let out = blocking(move || {
            let fit = fit_table(&table, &r.formula, opts)?;
            tracing::info!(
                formula = %r.formula,
                nobs = fit.nobs,
                singular = fit.singular,
                evaluations = fit.evaluations,
                "mixed model fitted"
            );
            Ok(lmm_pb(&fit, Some(summary_pb(&summary))))
        })
        .await?;
        Ok(Response::new(out))
    }

    async fn shapiro_wilk(
        &self,
        req: Request<pb::ShapiroWilkRequest>,
    ) -> Result<Response<pb::ShapiroWilkResponse>, Status> {
        let test_pb =
            |levels: Vec<String>, t: crate::stats::shapiro::ShapiroWilk| pb::ShapiroWilkTest {
                levels,
                n: u32::try_from(t.n).unwrap_or(u32::MAX),
                w: t.w,
                p: t.p,
            };
        let out = match &req.get_ref().data {
            None => {
                if !req.get_ref().by.is_empty() {
                    return Err(Error::invalid(
                        "by",
                        format!("{:?}", req.get_ref().by),
                        "needs `data`",
                    )
                    .into());
                }
                let x = req.into_inner().x;
                blocking(move || {
                    Ok(pb::ShapiroWilkResponse {
                        by: vec![],
                        tests: vec![test_pb(vec![], shapiro_wilk(&x)?)],
                        data: None,
                    })
                })
                .await?
            }
            Some(data) => {
                let (table, _, summary) = self.table(&req, data).await?;
                let by = req.into_inner().by;
                blocking(move || {
                    let tests = by_cells(&table, &by)?
                        .into_iter()
                        .map(|(levels, t)| test_pb(levels, t))
                        .collect();
                    Ok(pb::ShapiroWilkResponse {
                        by,
                        tests,
                        data: Some(summary_pb(&summary)),
                    })
                })
                .await?
            }
        };
        Ok(Response::new(out))
    }
}
