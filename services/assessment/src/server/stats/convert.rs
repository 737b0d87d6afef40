//! Protobuf messages of `dyad.assessment.v1.Statistics` to and from the domain types of
//! [`crate::stats`]: request fields onto tables, queries and options (naming the field of a
//! bad value), results onto replies.

use dyad_kit::Error;
use dyad_proto::assessment::v1 as pb;

use crate::server::records_rows::{ConditionFactor, StoredQuery, Summary};
use crate::stats::anova::RmAnova;
use crate::stats::bootstrap::BootstrapCi;
use crate::stats::lmm::LmmFit;
use crate::stats::pairwise::Pairwise;
use crate::stats::table::{Duplicates, LongTable, Row};
use crate::stats::ttest::{TTest, TTestKind};
use crate::stats::{check_level, level_or_default};

/// Prefixes the field named by an INVALID_ARGUMENT message with where it sits in the request.
pub(super) fn at(prefix: &str) -> impl Fn(Error) -> Error + '_ {
    move |e| match e {
        Error::InvalidArgument(m) => Error::InvalidArgument(format!("{prefix}{m}")),
        other => other,
    }
}

pub(super) fn duplicates(p: i32) -> Result<Duplicates, Error> {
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

pub(super) fn condition_factor(field: &str, v: i32) -> Result<ConditionFactor, Error> {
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

pub(super) fn summary_pb(s: &Summary) -> pb::DataSummary {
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

pub(super) fn ci_pb(c: &BootstrapCi, data: Option<pb::DataSummary>) -> pb::BootstrapInterval {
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

pub(super) fn t_test_pb(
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

pub(super) fn pairwise_pb(
    r: &Pairwise,
    data: Option<pb::DataSummary>,
) -> pb::PairwiseTTestResponse {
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
pub(super) fn required_data(data: &Option<pb::StudyData>) -> Result<pb::StudyData, Error> {
    data.clone()
        .ok_or_else(|| Error::invalid("data", "unset", "give the study data"))
}

pub(super) fn conf_level(v: f64) -> Result<f64, Error> {
    let l = level_or_default(v);
    check_level(l)?;
    Ok(l)
}

/// A mixed model's fit as its response message.
pub fn lmm_pb(f: &LmmFit, data: Option<pb::DataSummary>) -> pb::LmmResponse {
    let n = |v: usize| u32::try_from(v).unwrap_or(u32::MAX);
    pb::LmmResponse {
        formula: f.formula.clone(),
        method: if f.reml { "REML" } else { "ML" }.into(),
        contrasts: f.contrasts.as_str().into(),
        nobs: n(f.nobs),
        criterion: f.criterion,
        singular: f.singular,
        fixed_effects: f
            .fixed
            .iter()
            .map(|e| pb::LmmFixedEffect {
                term: e.term.clone(),
                estimate: e.estimate,
                std_error: e.std_error,
            })
            .collect(),
        random_effects: f
            .random
            .iter()
            .map(|r| pb::LmmRandomEffect {
                group: r.group.clone(),
                levels: n(r.levels),
                terms: r.terms.clone(),
                variance: r.variance.clone(),
                sd: r.sd.clone(),
                correlation: r.correlation.iter().flatten().copied().collect(),
            })
            .collect(),
        residual_sd: f.sigma,
        wald_type2: f
            .wald
            .iter()
            .map(|w| pb::WaldChiSquare {
                term: w.term.clone(),
                chisq: w.chisq,
                df: n(w.df),
                p: w.p,
            })
            .collect(),
        theta: f.theta.clone(),
        converged: f.converged,
        evaluations: n(f.evaluations),
        data,
    }
}
