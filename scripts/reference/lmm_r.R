#!/usr/bin/env Rscript
# Reference values for Dyad's linear mixed models (services/assessment/src/stats/lmm),
# computed with lme4::lmer and car::Anova(type = "II") on data this script makes (seeded),
# with designs like the lab's: Subject x Arm x Loading x Resonance, repeated trials, and
# some trials dropped at random (as the study drops unsafe trials).
#
# Usage (from the workspace root):
#   Rscript scripts/reference/lmm_r.R [OUT_DIR]
# OUT_DIR defaults to services/assessment/tests/fixtures. It writes
#   lmm_r.json         every case: the data (columns), the formula and options, and R's fit
#   lmm_slopes_2x2.csv the data of one case as a CSV, for the CLI path of the parity test
#
# Benchmark mode (services/assessment/benches/lmm.rs runs it in the same run as Dyad's fits):
#   Rscript scripts/reference/lmm_r.R --bench RUNS FIXTURE_JSON
# fits every case of FIXTURE_JSON RUNS times with lmer as a user would (default control)
# and with the tight control above, after one warm-up fit each, and prints one JSON object:
# per case, the best and median seconds of one fit. Run it with one BLAS thread
# (OPENBLAS_NUM_THREADS=1); lmer itself is single-threaded.
#
# R from Debian: apt-get install r-base-core r-cran-lme4 r-cran-car r-cran-jsonlite.
# Generated with R 4.2.2, lme4 1.1-31, car 3.1-1.
#
# The reference fit is converged tightly (nloptwrap's BOBYQA with tolerances near machine
# precision) so that it is the optimum of the REML criterion, not a point within lme4's
# default tolerance of it; the default fit's criterion and Wald chi-squares are recorded
# too (`default_fit`) so the docs can say how far the default stops from the optimum.
# Data values are rounded to 6 decimals before fitting, so the JSON text of a value is
# exactly the double R used.

suppressPackageStartupMessages({
  library(lme4)
  library(car)
  library(jsonlite)
})

args <- commandArgs(trailingOnly = TRUE)

tight <- lmerControl(
  optimizer = "nloptwrap",
  optCtrl = list(xtol_abs = 1e-12, ftol_abs = 1e-14, xtol_rel = 1e-12, ftol_rel = 1e-15,
                 maxeval = 100000),
  check.conv.singular = "ignore", check.conv.grad = "ignore", check.conv.hess = "ignore"
)

if (length(args) >= 1 && args[1] == "--bench") {
  runs <- as.integer(args[2])
  cases <- fromJSON(args[3], simplifyVector = FALSE)$cases
  out <- list()
  for (case in cases) {
    d <- as.data.frame(lapply(case$columns, unlist), stringsAsFactors = FALSE)
    resp <- all.vars(as.formula(case$formula))[1]
    for (f in setdiff(names(d), resp)) d[[f]] <- factor(d[[f]], levels = sort(unique(d[[f]])))
    options(contrasts = c(if (case$contrasts == "sum") "contr.sum" else "contr.treatment",
                          "contr.poly"))
    fml <- as.formula(case$formula)
    time_fits <- function(control) {
      invisible(lmer(fml, data = d, REML = case$reml, control = control))
      t <- vapply(seq_len(runs), function(r) {
        t0 <- proc.time()[["elapsed"]]
        invisible(lmer(fml, data = d, REML = case$reml, control = control))
        proc.time()[["elapsed"]] - t0
      }, 0)
      list(best = min(t), median = median(t))
    }
    quiet_ctl <- lmerControl(check.conv.singular = "ignore")
    out[[case$name]] <- list(default = time_fits(quiet_ctl), tight = time_fits(tight))
  }
  cat(toJSON(list(runs = runs, r = R.version.string,
                  lme4 = as.character(packageVersion("lme4")), cases = out),
             digits = NA, auto_unbox = TRUE))
  quit(save = "no")
}

out_dir <- if (length(args) >= 1) args[1] else "services/assessment/tests/fixtures"
dir.create(out_dir, showWarnings = FALSE, recursive = TRUE)

quiet <- lmerControl(check.conv.singular = "ignore", check.conv.grad = "ignore",
                     check.conv.hess = "ignore")

subjects <- sprintf("P%02d", 1:13)
arms <- c("nonparetic", "paretic")
loadings <- c("0", "35")
resonances <- c("0.5", "1", "1.5", "2.5")

# Every combination of the factors, `trials` times, with a share of rows dropped at random.
grid <- function(subj, factors, trials, drop) {
  g <- do.call(expand.grid, c(list(Trial = seq_len(trials)), factors,
                              list(Subject = subj, stringsAsFactors = FALSE)))
  g <- g[, c("Subject", names(factors), "Trial")]
  keep <- runif(nrow(g)) >= drop
  g[keep, , drop = FALSE]
}

# Random effects per subject: a vector of size k with covariance S, one draw per subject.
draws <- function(n, sds, corr) {
  S <- diag(sds) %*% corr %*% diag(sds)
  z <- matrix(rnorm(n * length(sds)), n)
  z %*% chol(S)
}

# +1/-1 codes of a two-level factor (first level +1, as contr.sum).
pm <- function(x, levels) ifelse(x == levels[1], 1, -1)

fit_case <- function(name, formula, data, reml = TRUE, contrasts = "sum") {
  data <- as.data.frame(data)
  factors <- setdiff(all.vars(formula), all.vars(formula)[1])
  for (f in factors) data[[f]] <- factor(data[[f]], levels = sort(unique(data[[f]])))
  old <- options(contrasts = c(if (contrasts == "sum") "contr.sum" else "contr.treatment",
                               "contr.poly"))
  on.exit(options(old))
  m <- lmer(formula, data = data, REML = reml, control = tight)
  m0 <- lmer(formula, data = data, REML = reml, control = quiet)
  crit <- function(m) if (reml) REMLcrit(m) else deviance(m)
  wald <- function(m) {
    a <- Anova(m, type = "II")
    lapply(seq_len(nrow(a)), function(i) list(
      term = rownames(a)[i], chisq = a[i, "Chisq"], df = a[i, "Df"],
      p = a[i, "Pr(>Chisq)"]))
  }
  fe <- fixef(m)
  se <- sqrt(diag(as.matrix(vcov(m))))
  vc <- VarCorr(m)
  random <- lapply(names(vc), function(g) {
    v <- vc[[g]]
    list(group = g, terms = colnames(v), sd = unname(attr(v, "stddev")),
         corr = if (ncol(v) > 1) unname(as.vector(attr(v, "correlation"))) else numeric(0))
  })
  cols <- lapply(c("Subject", factors[factors != "Subject"], all.vars(formula)[1]),
                 function(c) as.vector(if (is.factor(data[[c]])) as.character(data[[c]]) else data[[c]]))
  names(cols) <- c("Subject", factors[factors != "Subject"], all.vars(formula)[1])
  message(sprintf("%-16s n=%d crit=%.10f singular=%s (default crit %.10f)", name, nrow(data),
                  crit(m), isSingular(m), crit(m0)))
  list(
    name = name, formula = paste(deparse(formula), collapse = " "), reml = reml,
    contrasts = contrasts, columns = cols,
    r = list(
      criterion = crit(m), singular = isSingular(m), sigma = sigma(m),
      theta = unname(getME(m, "theta")), nobs = nobs(m),
      fixed = lapply(seq_along(fe), function(i) list(term = names(fe)[i],
                                                        estimate = unname(fe[i]),
                                                        std_error = unname(se[i]))),
      wald = wald(m), random = random
    ),
    default_fit = list(criterion = crit(m0), singular = isSingular(m0), wald = wald(m0))
  )
}

set.seed(20261215)
cases <- list()

# 1. Random intercepts only, the full four-factor design of the lab.
d <- grid(subjects, list(Arm = arms, Loading = loadings, Resonance = resonances), 2, 0.1)
b <- rnorm(length(subjects), 0, 0.08)
names(b) <- subjects
res_eff <- c("0.5" = 0.10, "1" = 0.05, "1.5" = -0.02, "2.5" = -0.12)
d$E <- round(0.45 + b[d$Subject] - 0.06 * pm(d$Arm, arms) + 0.03 * pm(d$Loading, loadings) +
               res_eff[d$Resonance] + 0.02 * pm(d$Arm, arms) * (d$Resonance == "2.5") +
               rnorm(nrow(d), 0, 0.05), 6)
cases[[length(cases) + 1]] <- fit_case("intercepts", E ~ Arm * Loading * Resonance + (1 | Subject), d)

# 2. Correlated intercepts and slopes, 2x2 within (thesis H3's model at one frequency).
d <- grid(subjects, list(Arm = arms, Loading = loadings), 6, 0.12)
u <- draws(length(subjects), c(0.09, 0.05, 0.04, 0.03),
           matrix(c(1, 0.4, -0.3, 0.1, 0.4, 1, 0.2, -0.2, -0.3, 0.2, 1, 0.3, 0.1, -0.2, 0.3, 1), 4))
rownames(u) <- subjects
a <- pm(d$Arm, arms)
l <- pm(d$Loading, loadings)
d$E <- round(0.5 + u[d$Subject, 1] + (0.07 + u[d$Subject, 2]) * a +
               (0.02 + u[d$Subject, 3]) * l + (0.015 + u[d$Subject, 4]) * a * l +
               rnorm(nrow(d), 0, 0.03), 6)
slopes <- d
cases[[length(cases) + 1]] <- fit_case("slopes_2x2", E ~ Arm * Loading + (1 + Arm * Loading | Subject), d)
cases[[length(cases) + 1]] <- fit_case("slopes_2x2_treatment", E ~ Arm * Loading + (1 + Arm * Loading | Subject), d,
                                       contrasts = "treatment")

# 3. A 2x4 design: arm by resonance, random intercepts and arm slopes.
d <- grid(subjects, list(Arm = arms, Resonance = resonances), 3, 0.1)
u <- draws(length(subjects), c(0.08, 0.05), matrix(c(1, 0.5, 0.5, 1), 2))
rownames(u) <- subjects
a <- pm(d$Arm, arms)
sr <- rnorm(length(subjects) * 4, 0, 0.03)
names(sr) <- paste(rep(subjects, each = 4), resonances)
d$E <- round(0.4 + u[d$Subject, 1] + (0.05 + u[d$Subject, 2]) * a + res_eff[d$Resonance] +
               sr[paste(d$Subject, d$Resonance)] + 0.03 * a * (d$Resonance == "2.5") +
               rnorm(nrow(d), 0, 0.04), 6)
cases[[length(cases) + 1]] <- fit_case("arm_by_resonance", E ~ Arm * Resonance + (1 + Arm | Subject), d)
cases[[length(cases) + 1]] <- fit_case("arm_by_resonance_ml", E ~ Arm * Resonance + (1 + Arm | Subject), d,
                                       reml = FALSE)
# Two random terms: subject intercepts and subject-by-resonance intercepts.
cases[[length(cases) + 1]] <- fit_case("nested_terms", E ~ Arm * Resonance + (1 | Subject) + (1 | Subject:Resonance), d)

# 4. Thesis H4's model: loading (three levels) with intercepts and loading slopes.
d <- grid(subjects, list(Loading = c("0", "35", "70")), 5, 0.1)
u <- draws(13, c(0.07, 0.05, 0.05), matrix(c(1, 0.3, 0, 0.3, 1, 0.4, 0, 0.4, 1), 3))
rownames(u) <- subjects
lo <- as.numeric(d$Loading) / 70
d$E <- round(0.35 + u[d$Subject, 1] + (-0.06 + u[d$Subject, 2]) * lo +
               4 * u[d$Subject, 3] * (lo - 0.5)^2 + rnorm(nrow(d), 0, 0.03), 6)
cases[[length(cases) + 1]] <- fit_case("loading_3", E ~ Loading + (1 + Loading | Subject), d)

# 5. A singular fit: the 2x2 model with slopes on data that has only random intercepts.
d <- grid(subjects[1:8], list(Arm = arms, Loading = loadings), 3, 0.15)
b <- rnorm(8, 0, 0.06)
names(b) <- subjects[1:8]
d$E <- round(0.5 + b[d$Subject] + 0.05 * pm(d$Arm, arms) + rnorm(nrow(d), 0, 0.05), 6)
cases[[length(cases) + 1]] <- fit_case("singular", E ~ Arm * Loading + (1 + Arm * Loading | Subject), d)

writeLines(toJSON(list(generated_with = list(R = R.version.string,
                                             lme4 = as.character(packageVersion("lme4")),
                                             car = as.character(packageVersion("car"))),
                       cases = cases),
                  digits = NA, auto_unbox = TRUE, pretty = TRUE),
           file.path(out_dir, "lmm_r.json"))
write.csv(slopes[, c("Subject", "Arm", "Loading", "Trial", "E")],
          file.path(out_dir, "lmm_slopes_2x2.csv"), row.names = FALSE, quote = FALSE)
