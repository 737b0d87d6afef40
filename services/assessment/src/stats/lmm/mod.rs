//! Linear mixed models as lme4's `lmer` fits them, with Type II Wald chi-square tests as
//! `car::Anova(model, type = "II")` computes them (thesis §3.4: H3 and H4 are tested with
//! `E@R ~ Arm * Loading + (1 + Arm * Loading | Participant)` and Wald chi-squares).
//!
//! - [`formula`]: lme4's formula syntax (fixed terms with `*` and `:`, correlated random
//!   intercepts and slopes per grouping factor);
//! - [`model`]: the model matrices under sum or treatment contrasts and the profiled
//!   deviance on the relative covariance factor theta (Bates et al. 2015);
//! - [`optimize`]: the bounded derivative-free minimizer of that deviance;
//! - [`wald`]: the Type II tests.
//!
//! Every predictor is a factor (its values are levels, ordered as [`order_levels`] orders
//! them, which is R's order for the lab's level names). Every row is an observation: a
//! subject's repeated trials of one condition all stay in, and a subject missing some
//! trials or conditions keeps the rest (what a repeated-measures ANOVA cannot do). Parity
//! with R is tested in `tests/lmm_parity.rs` against `scripts/reference/lmm_r.R`.

pub mod formula;
pub mod model;
pub mod optimize;
pub mod wald;

use std::collections::BTreeMap;

use nalgebra::DMatrix;
use serde_json::{Value, json};

use dyad_kit::Error;

use super::table::{Csv, LongTable, order_levels};
pub use formula::{Formula, parse};
pub use model::Contrasts;
use model::{Factor, Model, n_theta, template};
pub use wald::WaldTest;

/// lme4's tolerance of `isSingular`: a template diagonal below it is on the boundary.
pub const SINGULAR_TOL: f64 = 1e-4;
/// Most random effects per level of a grouping factor (columns of one random term).
pub const MAX_TERM_COLUMNS: usize = 16;
/// Most random effects in all when the model has several random terms (their Z'Z is
/// factored as one dense matrix).
pub const MAX_DENSE_RANDOM_EFFECTS: usize = 3000;
/// Longest formula accepted.
pub const MAX_FORMULA_BYTES: usize = 4096;

/// How to fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LmmOptions {
    /// REML (lmer's default); false fits by maximum likelihood.
    pub reml: bool,
    pub contrasts: Contrasts,
}

impl Default for LmmOptions {
    fn default() -> Self {
        LmmOptions {
            reml: true,
            contrasts: Contrasts::Sum,
        }
    }
}

/// A fixed-effect coefficient.
#[derive(Debug, Clone, PartialEq)]
pub struct FixedEffect {
    /// R's column name, e.g. `(Intercept)`, `Arm1`, `Arm1:Loading1`.
    pub term: String,
    pub estimate: f64,
    pub std_error: f64,
}

/// The covariance of one random-effects term.
#[derive(Debug, Clone, PartialEq)]
pub struct RandomEffect {
    /// The grouping factor, e.g. `Subject`.
    pub group: String,
    /// Levels of the grouping factor.
    pub levels: usize,
    /// Column names, e.g. `(Intercept)`, `Arm1`.
    pub terms: Vec<String>,
    pub variance: Vec<f64>,
    pub sd: Vec<f64>,
    /// Correlation matrix, row by row (k x k).
    pub correlation: Vec<Vec<f64>>,
}

/// A fitted model.
#[derive(Debug, Clone, PartialEq)]
pub struct LmmFit {
    pub formula: String,
    pub response: String,
    pub reml: bool,
    pub contrasts: Contrasts,
    pub nobs: usize,
    /// The REML criterion (REML fits) or the deviance, -2 log-likelihood (ML fits), at the
    /// optimum: lme4's `REMLcrit(m)` or `deviance(m)`.
    pub criterion: f64,
    /// Whether a variance parameter sits on its bound (lme4's `isSingular`).
    pub singular: bool,
    /// Residual standard deviation.
    pub sigma: f64,
    /// The relative covariance factors' parameters (lme4's `getME(m, "theta")` order).
    pub theta: Vec<f64>,
    pub fixed: Vec<FixedEffect>,
    pub random: Vec<RandomEffect>,
    pub wald: Vec<WaldTest>,
    /// Deviance evaluations of the optimizer, and whether it met its tolerances.
    pub evaluations: usize,
    pub converged: bool,
}

fn unknown_column(name: &str, available: &[String]) -> Error {
    Error::invalid(
        "formula",
        format!("column {name:?}"),
        &format!("unknown column; the table has {available:?}"),
    )
}

/// A factor from a column's text values.
fn factor(name: &str, values: Vec<String>) -> Factor {
    let mut levels: Vec<String> = values.clone();
    levels.sort();
    levels.dedup();
    let levels = order_levels(levels);
    let index: BTreeMap<&str, usize> = levels
        .iter()
        .enumerate()
        .map(|(i, l)| (l.as_str(), i))
        .collect();
    let codes = values
        .iter()
        .map(|v| index.get(v.as_str()).copied().unwrap_or(0))
        .collect();
    Factor {
        name: name.to_string(),
        levels,
        codes,
    }
}

fn parse_checked(formula: &str) -> Result<Formula, Error> {
    if formula.len() > MAX_FORMULA_BYTES {
        return Err(Error::invalid(
            "formula",
            format!("{} bytes", formula.len()),
            &format!("at most {MAX_FORMULA_BYTES} bytes"),
        ));
    }
    parse(formula)
}

/// Fits a model to the columns of a CSV file: the response is read as numbers (every
/// value finite), every other variable of the formula as factor levels.
pub fn fit_csv(csv: &Csv, formula: &str, opts: LmmOptions) -> Result<LmmFit, Error> {
    let f = parse_checked(formula)?;
    let col = |name: &str| {
        csv.header
            .iter()
            .position(|h| h == name)
            .ok_or_else(|| unknown_column(name, &csv.header))
    };
    col(&f.response)?;
    let y = csv.numeric_column(&f.response)?;
    let mut factors = Vec::new();
    for v in &f.variables {
        let c = col(v)?;
        let mut values = Vec::with_capacity(csv.records.len());
        for (line, r) in &csv.records {
            let t = r[c].trim();
            if t.is_empty() {
                return Err(Error::invalid(
                    &format!("csv line {line}, column {v:?}"),
                    "\"\"",
                    "empty value",
                ));
            }
            values.push(t.to_string());
        }
        factors.push(factor(v, values));
    }
    fit_factors(&f, formula, factors, y, opts)
}

/// Fits a model to a long table: the formula's variables are the table's factors and
/// `subject` (the rows' subject); its response, any other name, is the rows' value.
pub fn fit_table(table: &LongTable, formula: &str, opts: LmmOptions) -> Result<LmmFit, Error> {
    let f = parse_checked(formula)?;
    let mut available: Vec<String> = vec!["subject".into()];
    available.extend(table.factors().iter().cloned());
    if available.contains(&f.response) {
        return Err(Error::invalid(
            "formula",
            format!("response {:?}", f.response),
            &format!(
                "is a factor of the table ({available:?}); the response names the rows' value, \
                 e.g. energy_at_resonance"
            ),
        ));
    }
    let mut factors = Vec::new();
    for v in &f.variables {
        let values: Vec<String> = if v == "subject" {
            table.rows().iter().map(|r| r.subject.clone()).collect()
        } else {
            let i = table
                .factors()
                .iter()
                .position(|n| n == v)
                .ok_or_else(|| unknown_column(v, &available))?;
            table.rows().iter().map(|r| r.levels[i].clone()).collect()
        };
        factors.push(factor(v, values));
    }
    let y = table.rows().iter().map(|r| r.value).collect();
    fit_factors(&f, formula, factors, y, opts)
}

/// Fits a parsed formula to factors (indexed like `f.variables`) and a response.
pub fn fit_factors(
    f: &Formula,
    text: &str,
    factors: Vec<Factor>,
    y: Vec<f64>,
    opts: LmmOptions,
) -> Result<LmmFit, Error> {
    super::check_finite(&f.response, &y)?;
    let model = Model::new(f, &factors, y, opts.contrasts)?;
    for t in &model.re {
        if t.k() > MAX_TERM_COLUMNS {
            return Err(Error::invalid(
                "formula",
                format!("({})", t.text),
                &format!(
                    "{} random effects per level of {:?}; at most {MAX_TERM_COLUMNS}",
                    t.k(),
                    t.group
                ),
            ));
        }
    }
    if model.re.len() > 1 && model.q > MAX_DENSE_RANDOM_EFFECTS {
        return Err(Error::invalid(
            "formula",
            format!("{} random effects", model.q),
            &format!("with several random terms, at most {MAX_DENSE_RANDOM_EFFECTS}"),
        ));
    }
    // lme4's start: every template the identity.
    let mut theta0 = vec![0.0; model.n_theta];
    for (t, lo) in theta0.iter_mut().zip(&model.lower) {
        if *lo == 0.0 {
            *t = 1.0;
        }
    }
    let upper = vec![f64::INFINITY; model.n_theta];
    let min = optimize::minimize(
        |th| model.objective(th, opts.reml),
        &theta0,
        &model.lower,
        &upper,
        optimize::Settings::default(),
    );
    let theta = min.x;
    let sol = model
        .solve(&theta)
        .ok_or_else(|| Error::internal("the fitted model's factorization failed"))?;
    let criterion = model.deviance(&sol, opts.reml);
    let p = model.x.ncols();
    let dof = if opts.reml { model.n - p } else { model.n } as f64;
    let sigma2 = sol.pwrss / dof;
    // Var(beta) = sigma^2 (R_X R_X')^-1.
    let rx_inv = sol
        .rx
        .solve_lower_triangular(&DMatrix::identity(p, p))
        .ok_or_else(|| Error::internal("R_X is singular"))?;
    let vcov = rx_inv.transpose() * rx_inv * sigma2;
    let fixed = model
        .x_names
        .iter()
        .enumerate()
        .map(|(j, name)| FixedEffect {
            term: name.clone(),
            estimate: sol.beta[j],
            std_error: vcov[(j, j)].sqrt(),
        })
        .collect();
    let singular = theta
        .iter()
        .zip(&model.lower)
        .any(|(t, lo)| *lo == 0.0 && *t < SINGULAR_TOL);
    let random = model
        .re
        .iter()
        .map(|t| {
            let k = t.k();
            let tm = template(&theta[t.theta_offset..t.theta_offset + n_theta(k)], k);
            let cov = &tm * tm.transpose() * sigma2;
            let sd: Vec<f64> = (0..k).map(|i| cov[(i, i)].sqrt()).collect();
            let correlation = (0..k)
                .map(|i| {
                    (0..k)
                        .map(|j| {
                            if i == j {
                                1.0
                            } else if sd[i] > 0.0 && sd[j] > 0.0 {
                                cov[(i, j)] / (sd[i] * sd[j])
                            } else {
                                f64::NAN
                            }
                        })
                        .collect()
                })
                .collect();
            RandomEffect {
                group: t.group.clone(),
                levels: t.levels,
                terms: t.names.clone(),
                variance: (0..k).map(|i| cov[(i, i)]).collect(),
                sd,
                correlation,
            }
        })
        .collect();
    let wald = wald::type_ii(f, &sol.beta, &vcov, &model.x_assign);
    Ok(LmmFit {
        formula: text.to_string(),
        response: f.response.clone(),
        reml: opts.reml,
        contrasts: opts.contrasts,
        nobs: model.n,
        criterion,
        singular,
        sigma: sigma2.sqrt(),
        theta,
        fixed,
        random,
        wald,
        evaluations: min.evaluations,
        converged: min.converged,
    })
}

/// A number for JSON: non-finite values (an undefined correlation) become null.
fn num(v: f64) -> Value {
    if v.is_finite() { json!(v) } else { Value::Null }
}

/// The fit as the JSON `dyad stats lmm` prints: `wald_type2`, `fixed_effects`, `reml` (the
/// REML criterion; null for ML fits, whose `deviance` is given instead), `singular`,
/// `random_effects` and the residual.
pub fn lmm_json(fit: &LmmFit) -> Value {
    json!({
        "formula": fit.formula,
        "response": fit.response,
        "method": if fit.reml { "REML" } else { "ML" },
        "contrasts": fit.contrasts.as_str(),
        "nobs": fit.nobs,
        "reml": if fit.reml { num(fit.criterion) } else { Value::Null },
        "deviance": if fit.reml { Value::Null } else { num(fit.criterion) },
        "singular": fit.singular,
        "converged": fit.converged,
        "evaluations": fit.evaluations,
        "theta": fit.theta,
        "wald_type2": fit.wald.iter().map(|w| json!({
            "term": w.term, "chisq": num(w.chisq), "df": w.df, "p": num(w.p),
        })).collect::<Vec<_>>(),
        "fixed_effects": fit.fixed.iter().map(|e| json!({
            "term": e.term, "estimate": num(e.estimate), "std_error": num(e.std_error),
        })).collect::<Vec<_>>(),
        "random_effects": fit.random.iter().map(|r| json!({
            "group": r.group, "levels": r.levels, "terms": r.terms,
            "variance": r.variance.iter().map(|v| num(*v)).collect::<Vec<_>>(),
            "sd": r.sd.iter().map(|v| num(*v)).collect::<Vec<_>>(),
            "correlation": r.correlation.iter()
                .map(|row| row.iter().map(|v| num(*v)).collect::<Vec<_>>())
                .collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
        "residual": { "variance": num(fit.sigma * fit.sigma), "sd": num(fit.sigma) },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stats::table::parse_csv;

    /// Four subjects by two arms by three trials, with subject and arm effects.
    fn csv(extra: &str) -> Csv {
        let mut s = String::from("Subject,Arm,Site,E\n");
        for (i, subj) in ["a", "b", "c", "d"].iter().enumerate() {
            for (j, arm) in ["np", "p"].iter().enumerate() {
                for t in 0..3 {
                    let e =
                        1.0 + 0.3 * i as f64 - 0.4 * j as f64 + 0.05 * ((i + 2 * t + j) % 3) as f64;
                    s.push_str(&format!("{subj},{arm},x,{e}\n"));
                }
            }
        }
        s.push_str(extra);
        parse_csv(&s).unwrap()
    }

    fn err(formula: &str) -> String {
        fit_csv(&csv(""), formula, LmmOptions::default())
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn fits_a_small_model() {
        let fit = fit_csv(&csv(""), "E ~ Arm + (1 | Subject)", LmmOptions::default()).unwrap();
        assert_eq!(fit.nobs, 24);
        assert_eq!(fit.fixed[1].term, "Arm1");
        // Arm1 is +1 at "np": half the np - p difference of 0.4.
        assert!((fit.fixed[1].estimate - 0.2).abs() < 0.02, "{fit:?}");
        assert!(fit.converged && !fit.singular);
        let v = lmm_json(&fit);
        assert_eq!(v["wald_type2"][0]["term"], "Arm");
        assert!(v["reml"].as_f64().is_some());
    }

    #[test]
    fn refuses_an_unknown_column() {
        let e = err("E ~ Loading + (1 | Subject)");
        assert!(e.contains("column \"Loading\": unknown column"), "{e}");
        let e = err("EResonance ~ Arm + (1 | Subject)");
        assert!(e.contains("column \"EResonance\""), "{e}");
    }

    #[test]
    fn refuses_a_random_term_the_data_cannot_carry() {
        // Three subjects with two rows each: (1 + Arm | Subject) has 3 x 2 random effects.
        let small =
            parse_csv("Subject,Arm,E\na,x,1\na,y,2\nb,x,1.5\nb,y,2.5\nc,x,1.1\nc,y,2.9\n").unwrap();
        let e = fit_csv(&small, "E ~ 1 + (1 + Arm | Subject)", LmmOptions::default())
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("formula = (1 + Arm | Subject)"), "{e}");
        assert!(
            e.contains("6 parameters, not fewer than the 6 observations"),
            "{e}"
        );
    }

    #[test]
    fn refuses_a_grouping_factor_with_one_level() {
        let e = err("E ~ Arm + (1 | Site)");
        assert!(
            e.contains("the grouping factor \"Site\" has 1 level"),
            "{e}"
        );
    }

    #[test]
    fn refuses_nan_values() {
        for bad in ["NaN", "nan", "inf", "NA"] {
            let c = format!("Subject,Arm,E\na,x,1\nb,x,{bad}\n");
            let e = fit_csv(
                &parse_csv(&c).unwrap(),
                "E ~ Arm + (1 | Subject)",
                LmmOptions::default(),
            )
            .unwrap_err()
            .to_string();
            assert!(
                e.contains("csv line 3, column \"E\"") && e.contains("finite"),
                "{bad}: {e}"
            );
        }
        // The same through the factors directly (the gRPC path checks here too).
        let f = parse("E ~ 1 + (1 | g)").unwrap();
        let g = factor("g", vec!["a".into(), "b".into(), "a".into(), "b".into()]);
        let e = fit_factors(
            &f,
            "E ~ 1 + (1 | g)",
            vec![g],
            vec![1.0, f64::NAN, 2.0, 3.0],
            LmmOptions::default(),
        )
        .unwrap_err()
        .to_string();
        assert!(e.starts_with("E[1] = NaN"), "{e}");
    }

    #[test]
    fn refuses_a_design_with_an_empty_cell() {
        // Arm x Site where Site has a second level only at one arm: the interaction column
        // is aliased.
        let c = csv("a,np,y,1.2\nb,np,y,1.4\n");
        let e = fit_csv(&c, "E ~ Arm*Site + (1 | Subject)", LmmOptions::default())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("rank deficient") && e.contains("Arm1:Site1"),
            "{e}"
        );
    }

    #[test]
    fn a_singular_fit_is_reported_not_refused() {
        // No subject effect at all: the subject variance goes to its bound.
        let mut s = String::from("Subject,Arm,E\n");
        for subj in ["a", "b", "c", "d", "e"] {
            for (j, arm) in ["np", "p"].iter().enumerate() {
                for t in 0..4 {
                    s.push_str(&format!(
                        "{subj},{arm},{}\n",
                        j as f64 + [0.1, -0.1, 0.05, -0.05][t]
                    ));
                }
            }
        }
        let fit = fit_csv(
            &parse_csv(&s).unwrap(),
            "E ~ Arm + (1 | Subject)",
            LmmOptions::default(),
        )
        .unwrap();
        assert!(fit.singular, "{fit:?}");
        assert!(fit.theta[0] < SINGULAR_TOL);
        assert!(fit.wald[0].chisq > 100.0);
    }
}
