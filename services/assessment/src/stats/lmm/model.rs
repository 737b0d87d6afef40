//! Model matrices and the profiled deviance of a linear mixed model (Bates, Maechler, Bolker
//! and Walker 2015, "Fitting Linear Mixed-Effects Models Using lme4", section 3).
//!
//! The model is y = X beta + Z b + e with b = Lambda(theta) u, u ~ N(0, sigma^2 I) and
//! e ~ N(0, sigma^2 I). For a given theta the penalized least squares problem is solved by
//! the Cholesky factors of
//!   L L' = Lambda' Z'Z Lambda + I,       L R_ZX = Lambda' Z'X,
//!   R_X R_X' = X'X - R_ZX' R_ZX          (R_X lower triangular here),
//! and beta, sigma are profiled out, leaving (their eqs. 34 and 41)
//!   ML:   log|L|^2 + n (1 + log(2 pi r^2 / n))
//!   REML: log|L|^2 + log|R_X|^2 + (n - p)(1 + log(2 pi r^2 / (n - p)))
//! with r^2 the penalized residual sum of squares. The residual sum is computed from the
//! residuals themselves (not as y'y minus the projections) so that it keeps its precision
//! when the response has a large mean.
//!
//! Z'Z is stored by blocks: with one random-effects term it is block diagonal (one k x k
//! block per level of the grouping factor), and the factorization is done per block; with
//! several terms it is one dense block. Lambda is block diagonal with one lower-triangular
//! k x k template per term, repeated for every level; theta lists each template's lower
//! triangle by columns, as lme4 does.

use nalgebra::{DMatrix, DVector};

use dyad_kit::Error;

use super::formula::{Formula, Term};

/// Coding of a factor's levels in the model matrices.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Contrasts {
    /// `contr.sum`: level j of k (j < k) is +1 in column j, the last level is -1 in every
    /// column. Columns are named `Arm1`, `Arm2`, ... (the lab's setting).
    #[default]
    Sum,
    /// `contr.treatment`: indicator columns of levels 2..k, named `Armparetic`.
    Treatment,
}

impl Contrasts {
    pub fn as_str(self) -> &'static str {
        match self {
            Contrasts::Sum => "sum",
            Contrasts::Treatment => "treatment",
        }
    }

    /// "sum" or "treatment".
    pub fn parse(s: &str) -> Result<Self, Error> {
        match s {
            "sum" | "contr.sum" => Ok(Contrasts::Sum),
            "treatment" | "contr.treatment" => Ok(Contrasts::Treatment),
            other => Err(Error::invalid(
                "contrasts",
                format!("{other:?}"),
                "must be \"sum\" or \"treatment\"",
            )),
        }
    }
}

/// A factor's levels (R's order) and each observation's level.
#[derive(Debug, Clone, PartialEq)]
pub struct Factor {
    pub name: String,
    pub levels: Vec<String>,
    pub codes: Vec<usize>,
}

/// The value of contrast column `col` at level `level` of a factor with `k` levels.
fn contrast_code(contrasts: Contrasts, k: usize, level: usize, col: usize) -> f64 {
    match contrasts {
        Contrasts::Sum if level == col => 1.0,
        Contrasts::Sum if level == k - 1 => -1.0,
        Contrasts::Treatment if level == col + 1 => 1.0,
        _ => 0.0,
    }
}

/// The columns of one model term: one column per combination of the factors' contrast
/// columns, the first factor varying fastest (R's `model.matrix` order).
fn term_columns(
    term: &Term,
    factors: &[Factor],
    contrasts: Contrasts,
) -> (Vec<String>, Vec<Vec<f64>>) {
    let n = factors.first().map_or(0, |f| f.codes.len());
    let mut names = vec![String::new()];
    let mut cols = vec![vec![1.0; n]];
    for &v in term {
        let f = &factors[v];
        let k = f.levels.len();
        let cnames: Vec<String> = match contrasts {
            Contrasts::Sum => (1..k).map(|j| format!("{}{j}", f.name)).collect(),
            Contrasts::Treatment => f.levels[1..]
                .iter()
                .map(|l| format!("{}{l}", f.name))
                .collect(),
        };
        let mut next_names = Vec::new();
        let mut next_cols = Vec::new();
        for (c, cn) in cnames.iter().enumerate() {
            for (prev_name, prev) in names.iter().zip(&cols) {
                next_names.push(if prev_name.is_empty() {
                    cn.clone()
                } else {
                    format!("{prev_name}:{cn}")
                });
                next_cols.push(
                    prev.iter()
                        .zip(&f.codes)
                        .map(|(p, &l)| p * contrast_code(contrasts, k, l, c))
                        .collect(),
                );
            }
        }
        names = next_names;
        cols = next_cols;
    }
    if term.is_empty() {
        names = vec!["(Intercept)".into()];
    }
    (names, cols)
}

/// One random-effects term's part of Z.
#[derive(Debug, Clone, PartialEq)]
pub struct ReTerm {
    /// Grouping factor as lme4 prints it (`Subject`, `Subject:Resonance`).
    pub group: String,
    /// Column names of the term (`(Intercept)`, `Arm1`, ...).
    pub names: Vec<String>,
    /// Levels of the grouping factor.
    pub levels: usize,
    /// Observation i's level of the grouping factor.
    pub level_of: Vec<usize>,
    /// The term's model matrix, n x k (row-major: row i at i*k).
    pub x: Vec<f64>,
    /// Offset of the term's random effects in b (levels * k of them, level-major).
    pub offset: usize,
    /// Offset of the term's template in theta.
    pub theta_offset: usize,
    /// The term as written.
    pub text: String,
}

impl ReTerm {
    pub fn k(&self) -> usize {
        self.names.len()
    }
}

/// Number of theta parameters of a k x k lower-triangular template.
pub fn n_theta(k: usize) -> usize {
    k * (k + 1) / 2
}

/// The lower-triangular template of a term from theta (column-major lower triangle).
pub fn template(theta: &[f64], k: usize) -> DMatrix<f64> {
    let mut t = DMatrix::zeros(k, k);
    let mut i = 0;
    for c in 0..k {
        for r in c..k {
            t[(r, c)] = theta[i];
            i += 1;
        }
    }
    t
}

/// A mixed model's matrices, ready for deviance evaluations.
#[derive(Debug, Clone)]
pub struct Model {
    pub n: usize,
    pub y: DVector<f64>,
    /// Fixed-effects model matrix, n x p.
    pub x: DMatrix<f64>,
    pub x_names: Vec<String>,
    /// The fixed term of each column of X: 0 for the intercept, t + 1 for `formula.fixed[t]`.
    pub x_assign: Vec<usize>,
    pub re: Vec<ReTerm>,
    /// Total random effects (columns of Z).
    pub q: usize,
    pub n_theta: usize,
    /// Lower bounds of theta: 0 on template diagonals, -infinity elsewhere.
    pub lower: Vec<f64>,
    /// Diagonal blocks of Z'Z (ranges of b) and their dense contents.
    blocks: Vec<(usize, usize)>,
    ztz: Vec<DMatrix<f64>>,
    ztx: Vec<DMatrix<f64>>,
    zty: Vec<DVector<f64>>,
    xtx: DMatrix<f64>,
    xty: DVector<f64>,
}

/// Everything the deviance at one theta determines.
#[derive(Debug, Clone)]
pub struct Solution {
    pub beta: DVector<f64>,
    /// Penalized residual sum of squares r^2.
    pub pwrss: f64,
    /// log|L|^2 and log|R_X|^2.
    pub logdet_l: f64,
    pub logdet_rx: f64,
    /// The lower Cholesky factor R_X of X'V X / sigma^2 (beta's precision up to sigma^2).
    pub rx: DMatrix<f64>,
}

impl Model {
    /// Builds the matrices of `formula` over the factors (indexed like `formula.variables`)
    /// and the response. Refuses grouping factors with one level, random-effects terms with
    /// at least as many random effects as observations (lme4's check), and a fixed-effects
    /// matrix that is rank deficient (a column that is a combination of the earlier ones,
    /// e.g. an interaction cell without observations).
    pub fn new(
        formula: &Formula,
        factors: &[Factor],
        y: Vec<f64>,
        contrasts: Contrasts,
    ) -> Result<Model, Error> {
        let n = y.len();
        let mut x_names = vec!["(Intercept)".to_string()];
        let mut x_cols = vec![vec![1.0; n]];
        let mut x_assign = vec![0];
        for (t, term) in formula.fixed.iter().enumerate() {
            let (names, cols) = term_columns(term, factors, contrasts);
            x_assign.extend(std::iter::repeat_n(t + 1, names.len()));
            x_names.extend(names);
            x_cols.extend(cols);
        }
        let p = x_cols.len();
        if n <= p {
            return Err(Error::invalid(
                "rows",
                n,
                &format!(
                    "the fixed effects have {p} coefficients; need more observations than that"
                ),
            ));
        }
        let x = DMatrix::from_fn(n, p, |i, j| x_cols[j][i]);
        check_full_rank(&x, &x_names)?;

        let mut re = Vec::new();
        let (mut q, mut nt) = (0usize, 0usize);
        for r in &formula.random {
            let group = formula.group_label(r);
            // The grouping factor's levels: the distinct combinations present, in order.
            let keys: Vec<Vec<usize>> = (0..n)
                .map(|i| r.group.iter().map(|&g| factors[g].codes[i]).collect())
                .collect();
            let mut distinct = keys.clone();
            distinct.sort();
            distinct.dedup();
            let levels = distinct.len();
            if levels < 2 {
                return Err(Error::invalid(
                    "formula",
                    format!("({})", r.text),
                    &format!(
                        "the grouping factor {group:?} has {levels} level; it needs at least 2"
                    ),
                ));
            }
            let level_of = keys
                .iter()
                .map(|k| distinct.binary_search(k).unwrap_or(0))
                .collect();
            let mut names = Vec::new();
            let mut cols = Vec::new();
            for term in &r.terms {
                let (nm, c) = term_columns(term, factors, contrasts);
                names.extend(nm);
                cols.extend(c);
            }
            let k = names.len();
            if levels * k >= n {
                return Err(Error::invalid(
                    "formula",
                    format!("({})", r.text),
                    &format!(
                        "{k} random effects for each of the {levels} levels of {group:?} are {} \
                         parameters, not fewer than the {n} observations; the random effects \
                         and the residual variance cannot be told apart",
                        levels * k
                    ),
                ));
            }
            let mut xr = vec![0.0; n * k];
            for i in 0..n {
                for j in 0..k {
                    xr[i * k + j] = cols[j][i];
                }
            }
            re.push(ReTerm {
                group,
                names,
                levels,
                level_of,
                x: xr,
                offset: q,
                theta_offset: nt,
                text: r.text.clone(),
            });
            q += levels * k;
            nt += n_theta(k);
        }
        let mut lower = Vec::with_capacity(nt);
        for t in &re {
            for c in 0..t.k() {
                for r in c..t.k() {
                    lower.push(if r == c { 0.0 } else { f64::NEG_INFINITY });
                }
            }
        }
        let blocks: Vec<(usize, usize)> = if re.len() == 1 {
            let k = re[0].k();
            (0..re[0].levels).map(|l| (l * k, k)).collect()
        } else {
            vec![(0, q)]
        };
        let mut m = Model {
            n,
            y: DVector::from_vec(y),
            xtx: x.transpose() * &x,
            xty: DVector::zeros(p),
            x,
            x_names,
            x_assign,
            re,
            q,
            n_theta: nt,
            lower,
            blocks,
            ztz: Vec::new(),
            ztx: Vec::new(),
            zty: Vec::new(),
        };
        m.xty = m.x.transpose() * &m.y;
        m.cross_products();
        Ok(m)
    }

    /// The block (and position in it) of random effect `j`.
    fn block_of(&self, j: usize) -> (usize, usize) {
        if self.blocks.len() == 1 {
            (0, j)
        } else {
            let k = self.blocks[0].1;
            (j / k, j % k)
        }
    }

    /// The nonzero entries of row i of Z: (random-effect index, value).
    fn z_row(&self, i: usize) -> impl Iterator<Item = (usize, f64)> + '_ {
        self.re.iter().flat_map(move |t| {
            let k = t.k();
            let base = t.offset + t.level_of[i] * k;
            (0..k).map(move |j| (base + j, t.x[i * k + j]))
        })
    }

    fn cross_products(&mut self) {
        let p = self.x.ncols();
        self.ztz = self
            .blocks
            .iter()
            .map(|&(_, s)| DMatrix::zeros(s, s))
            .collect();
        self.ztx = self
            .blocks
            .iter()
            .map(|&(_, s)| DMatrix::zeros(s, p))
            .collect();
        self.zty = self
            .blocks
            .iter()
            .map(|&(_, s)| DVector::zeros(s))
            .collect();
        for i in 0..self.n {
            let row: Vec<(usize, f64)> = self.z_row(i).collect();
            for &(a, va) in &row {
                let (ba, ia) = self.block_of(a);
                for &(b, vb) in &row {
                    let (bb, ib) = self.block_of(b);
                    if ba == bb {
                        self.ztz[ba][(ia, ib)] += va * vb;
                    }
                }
                for c in 0..p {
                    self.ztx[ba][(ia, c)] += va * self.x[(i, c)];
                }
                self.zty[ba][ia] += va * self.y[i];
            }
        }
    }

    /// Lambda restricted to block `b` (dense), from theta.
    fn lambda_block(&self, theta: &[f64], b: usize) -> DMatrix<f64> {
        let (start, size) = self.blocks[b];
        let mut lam = DMatrix::zeros(size, size);
        for t in &self.re {
            let k = t.k();
            let tm = template(&theta[t.theta_offset..t.theta_offset + n_theta(k)], k);
            for l in 0..t.levels {
                let off = t.offset + l * k;
                if off < start || off + k > start + size {
                    continue;
                }
                let o = off - start;
                lam.view_mut((o, o), (k, k)).copy_from(&tm);
            }
        }
        lam
    }

    /// Solves the penalized least squares problem at theta. `None` when a factorization
    /// fails (not positive definite: theta far outside any sensible range).
    pub fn solve(&self, theta: &[f64]) -> Option<Solution> {
        let p = self.x.ncols();
        let mut logdet_l = 0.0;
        let mut ls = Vec::with_capacity(self.blocks.len());
        let mut lams = Vec::with_capacity(self.blocks.len());
        let mut rzx = Vec::with_capacity(self.blocks.len());
        let mut cu = Vec::with_capacity(self.blocks.len());
        let mut xtx = self.xtx.clone();
        for b in 0..self.blocks.len() {
            let lam = self.lambda_block(theta, b);
            let lt = lam.transpose();
            let mut m = &lt * &self.ztz[b] * &lam;
            for d in 0..m.nrows() {
                m[(d, d)] += 1.0;
            }
            let chol = m.cholesky()?;
            let l = chol.l();
            logdet_l += 2.0 * l.diagonal().iter().map(|v| v.ln()).sum::<f64>();
            let r = l.solve_lower_triangular(&(&lt * &self.ztx[b]))?;
            let c = l.solve_lower_triangular(&(&lt * &self.zty[b]))?;
            xtx -= r.transpose() * &r;
            ls.push(l);
            lams.push(lam);
            rzx.push(r);
            cu.push(c);
        }
        let rx = xtx.cholesky()?.l();
        let logdet_rx = 2.0 * rx.diagonal().iter().map(|v| v.ln()).sum::<f64>();
        let mut rhs = self.xty.clone();
        for (r, c) in rzx.iter().zip(&cu) {
            rhs -= r.transpose() * c;
        }
        let cb = rx.solve_lower_triangular(&rhs)?;
        let beta = rx.transpose().solve_upper_triangular(&cb)?;
        // u per block, then b = Lambda u.
        let mut bvec = DVector::zeros(self.q);
        let mut usq = 0.0;
        for (bi, &(start, size)) in self.blocks.iter().enumerate() {
            let u = ls[bi]
                .transpose()
                .solve_upper_triangular(&(&cu[bi] - &rzx[bi] * &beta))?;
            usq += u.norm_squared();
            bvec.rows_mut(start, size).copy_from(&(&lams[bi] * u));
        }
        let fitted = &self.x * &beta;
        let mut rss = 0.0;
        for i in 0..self.n {
            let zb: f64 = self.z_row(i).map(|(j, v)| v * bvec[j]).sum();
            let e = self.y[i] - fitted[i] - zb;
            rss += e * e;
        }
        debug_assert_eq!(p, beta.len());
        Some(Solution {
            beta,
            pwrss: rss + usq,
            logdet_l,
            logdet_rx,
            rx,
        })
    }

    /// The profiled deviance: the REML criterion, or -2 log-likelihood for ML.
    pub fn deviance(&self, s: &Solution, reml: bool) -> f64 {
        let n = self.n as f64;
        let p = self.x.ncols() as f64;
        let tau = 2.0 * std::f64::consts::PI;
        if reml {
            let d = n - p;
            s.logdet_l + s.logdet_rx + d * (1.0 + (tau * s.pwrss / d).ln())
        } else {
            s.logdet_l + n * (1.0 + (tau * s.pwrss / n).ln())
        }
    }

    /// The deviance at theta; infinity where it cannot be evaluated.
    pub fn objective(&self, theta: &[f64], reml: bool) -> f64 {
        match self.solve(theta) {
            Some(s) => self.deviance(&s, reml),
            None => f64::INFINITY,
        }
    }
}

/// Refuses an X whose column is (numerically) a combination of the columns before it, by
/// the pivots of a Cholesky factorization of X'X in column order, scaled by each column's
/// norm.
fn check_full_rank(x: &DMatrix<f64>, names: &[String]) -> Result<(), Error> {
    let p = x.ncols();
    let xtx = x.transpose() * x;
    let mut l = DMatrix::<f64>::zeros(p, p);
    for j in 0..p {
        let mut d = xtx[(j, j)];
        for k in 0..j {
            d -= l[(j, k)] * l[(j, k)];
        }
        if d <= 1e-10 * xtx[(j, j)] {
            return Err(Error::invalid(
                "formula",
                format!("column {:?}", names[j]),
                "the fixed-effects model matrix is rank deficient: this column is a \
                 combination of the ones before it (is a cell of the design without observations?)",
            ));
        }
        let d = d.sqrt();
        l[(j, j)] = d;
        for i in j + 1..p {
            let mut s = xtx[(i, j)];
            for k in 0..j {
                s -= l[(i, k)] * l[(j, k)];
            }
            l[(i, j)] = s / d;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::super::formula::parse;
    use super::*;

    fn factor(name: &str, codes: &[usize], levels: &[&str]) -> Factor {
        Factor {
            name: name.into(),
            levels: levels.iter().map(|s| s.to_string()).collect(),
            codes: codes.to_vec(),
        }
    }

    #[test]
    fn columns_are_named_and_coded_as_r() {
        let a = factor("A", &[0, 1, 2, 0], &["x", "y", "z"]);
        let b = factor("B", &[0, 0, 1, 1], &["p", "q"]);
        let f = [a, b];
        let (names, cols) = term_columns(&vec![0, 1], &f, Contrasts::Sum);
        assert_eq!(names, ["A1:B1", "A2:B1"]);
        // A = z is -1 in both A columns; B = q is -1.
        assert_eq!(cols[0], [1.0, 0.0, 1.0, -1.0]);
        assert_eq!(cols[1], [0.0, 1.0, 1.0, 0.0]);
        let (names, cols) = term_columns(&vec![0], &f, Contrasts::Treatment);
        assert_eq!(names, ["Ay", "Az"]);
        assert_eq!(cols[1], [0.0, 0.0, 1.0, 0.0]);
    }

    /// With one grouping factor and no fixed effects beyond the intercept, the model is
    /// the balanced one-way random-effects model, whose REML estimates are the ANOVA ones:
    /// sigma^2 = MSW and sigma_b^2 = (MSB - MSW) / m (when positive).
    #[test]
    fn one_way_balanced_reml_matches_anova_estimates() {
        let groups = 5;
        let m = 4;
        let mut codes = Vec::new();
        let mut y = Vec::new();
        for g in 0..groups {
            for j in 0..m {
                codes.push(g);
                y.push(g as f64 * 0.7 + [0.3, -0.1, 0.25, -0.4][j] * (1.0 + g as f64 * 0.1));
            }
        }
        let f = parse("y ~ 1 + (1 | g)").unwrap();
        let fac = factor("g", &codes, &["a", "b", "c", "d", "e"]);
        let model = Model::new(&f, &[fac], y.clone(), Contrasts::Sum).unwrap();
        let grand = y.iter().sum::<f64>() / y.len() as f64;
        let means: Vec<f64> = (0..groups)
            .map(|g| y[g * m..(g + 1) * m].iter().sum::<f64>() / m as f64)
            .collect();
        let ssb: f64 = means.iter().map(|mu| m as f64 * (mu - grand).powi(2)).sum();
        let ssw: f64 = (0..y.len()).map(|i| (y[i] - means[i / m]).powi(2)).sum();
        let msb = ssb / (groups - 1) as f64;
        let msw = ssw / (groups * (m - 1)) as f64;
        let sb2 = (msb - msw) / m as f64;
        let theta = (sb2 / msw).sqrt();
        // The REML optimum sits at that theta: the deviance is larger on either side.
        let at = model.objective(&[theta], true);
        assert!(model.objective(&[theta * 1.001], true) > at);
        assert!(model.objective(&[theta * 0.999], true) > at);
        let s = model.solve(&[theta]).unwrap();
        let sigma2 = s.pwrss / (y.len() - 1) as f64;
        assert!((sigma2 - msw).abs() < 1e-12 * msw, "{sigma2} vs {msw}");
        assert!((s.beta[0] - grand).abs() < 1e-12);
    }
}
