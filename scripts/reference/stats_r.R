#!/usr/bin/env Rscript
# Reference values for Dyad's study statistics (services/assessment/src/stats), computed
# with R itself: stats::cor.test, stats::t.test, stats::pairwise.t.test, the p/q distribution
# functions, and rstatix::anova_test (car::Anova on a multivariate lm, the same quantities
# ez::ezANOVA prints) for fully within-subject designs.
#
# Usage (from the workspace root):
#   Rscript scripts/reference/stats_r.R [OUT_DIR]
# OUT_DIR defaults to services/assessment/tests/fixtures. It writes
#   stats_r.json           every case: inputs, R's full-precision outputs (%.17g) and, for
#                          the ANOVAs, the values rstatix prints (rounded to 3 digits)
#   stats_r_anova_2x4.csv  one long-format table, for the CLI path of the parity test
#   stats_r_corr.csv       one x/y table, for the CLI path of the parity test
#
# R from Debian: apt-get install r-base-core r-cran-rstatix r-cran-car (CRAN is not needed;
# ez is not packaged in Debian, and rstatix reports the same quantities). Generated with
# R 4.2.2, car 3.1-1, rstatix 0.7.2. Every data set is seeded; values are rounded to 6
# decimals before any statistic is computed, so the JSON text of an input is exactly the
# double R used and the Rust test parses the same numbers.

suppressPackageStartupMessages({
  library(car)
  library(rstatix)
})

args <- commandArgs(trailingOnly = TRUE)
out_dir <- if (length(args) >= 1) args[1] else "services/assessment/tests/fixtures"
dir.create(out_dir, showWarnings = FALSE, recursive = TRUE)

# ---------------------------------------------------------------------------------------
# A small JSON writer: jsonlite prints at most 15 significant digits, and we want 17 so
# that every double round-trips. Vectors of length != 1 become arrays; wrap a length-1
# vector in arr() to force an array.
arr <- function(x) structure(x, json_array = TRUE)
json_str <- function(s) {
  s <- gsub("\\\\", "\\\\\\\\", s)
  s <- gsub("\"", "\\\\\"", s)
  paste0("\"", s, "\"")
}
json_num <- function(x) {
  ifelse(is.na(x), "null",
         ifelse(is.infinite(x), ifelse(x > 0, "1e999", "-1e999"), sprintf("%.17g", x)))
}
to_json <- function(x, ind = "") {
  nxt <- paste0(ind, "  ")
  if (is.null(x)) return("null")
  if (is.list(x)) {
    if (length(x) == 0) return(if (is.null(names(x))) "[]" else "{}")
    if (!is.null(names(x))) {
      items <- vapply(seq_along(x), function(i) {
        paste0(nxt, json_str(names(x)[i]), ": ", to_json(x[[i]], nxt))
      }, "")
      return(paste0("{\n", paste(items, collapse = ",\n"), "\n", ind, "}"))
    }
    items <- vapply(x, function(e) paste0(nxt, to_json(e, nxt)), "")
    return(paste0("[\n", paste(items, collapse = ",\n"), "\n", ind, "]"))
  }
  force_array <- isTRUE(attr(x, "json_array"))
  if (is.factor(x)) x <- as.character(x)
  vals <- if (is.character(x)) {
    json_str(x)
  } else if (is.logical(x)) {
    ifelse(is.na(x), "null", ifelse(x, "true", "false"))
  } else {
    json_num(as.numeric(x))
  }
  if (length(vals) == 1 && !force_array) return(vals)
  paste0("[", paste(vals, collapse = ", "), "]")
}

r6 <- function(x) round(x, 6)

# ---------------------------------------------------------------------------------------
# Distribution functions, so the special functions are checked on their own.
dist <- list(pt = list(), pf = list(), pchisq = list(), pnorm = list(), qt = list(),
             qnorm = list())
for (df in c(1, 2, 3.5, 7, 11.3, 30, 120, 1000, 1e5)) {
  for (t in c(-40, -5, -2.5, -1, -0.1, 0, 0.3, 1.7, 3, 8, 30)) {
    dist$pt[[length(dist$pt) + 1]] <- list(
      x = t, df = df, lower = pt(t, df), upper = pt(t, df, lower.tail = FALSE))
  }
}
for (d in list(c(1, 5), c(2, 18), c(3, 27), c(2.37, 14.2), c(6, 60), c(4, 400),
               c(1.4, 3.1), c(12, 7))) {
  for (f in c(0.01, 0.5, 1, 2.2, 4.7, 9, 30, 150)) {
    dist$pf[[length(dist$pf) + 1]] <- list(
      x = f, df1 = d[1], df2 = d[2], upper = pf(f, d[1], d[2], lower.tail = FALSE))
  }
}
for (k in c(1, 2, 5, 9, 14, 30)) {
  for (x in c(0.01, 0.5, 2, 5, 11, 25, 60, 200)) {
    dist$pchisq[[length(dist$pchisq) + 1]] <- list(
      x = x, df = k, upper = pchisq(x, k, lower.tail = FALSE))
  }
}
for (x in c(-37, -12, -5, -1.96, -0.5, 0, 0.2, 1, 3, 8.5)) {
  dist$pnorm[[length(dist$pnorm) + 1]] <- list(x = x, lower = pnorm(x))
}
for (df in c(1, 2, 4.7, 9, 29, 250)) {
  for (p in c(0.0005, 0.025, 0.3, 0.5, 0.9, 0.975, 0.9995)) {
    dist$qt[[length(dist$qt) + 1]] <- list(p = p, df = df, q = qt(p, df))
  }
}
for (p in c(1e-12, 1e-4, 0.025, 0.2, 0.5, 0.8, 0.975, 0.99999)) {
  dist$qnorm[[length(dist$qnorm) + 1]] <- list(p = p, q = qnorm(p))
}

# ---------------------------------------------------------------------------------------
# Correlations: cor.test, Pearson and Spearman. Spearman's p is exact (AS 89 by
# enumeration) for n <= 9 without ties, the AS 89 Edgeworth series for 10 <= n <= 1290
# without ties, and the t approximation with ties or n > 1290.
corr_case <- function(name, x, y) {
  x <- r6(x); y <- r6(y)
  p <- cor.test(x, y)
  s <- suppressWarnings(cor.test(x, y, method = "spearman"))
  n <- length(x)
  ties <- min(length(unique(x)), length(unique(y))) < n
  list(name = name, x = arr(x), y = arr(y),
       pearson = list(r = unname(p$estimate), t = unname(p$statistic),
                      df = unname(p$parameter), p = p$p.value,
                      conf_int = arr(if (is.null(p$conf.int)) NA else as.numeric(p$conf.int))),
       spearman = list(rho = unname(s$estimate), s = unname(s$statistic), p = s$p.value,
                       ties = ties, exact = !ties && n <= 1290))
}
set.seed(101)
corrs <- list()
x <- rnorm(5); corrs[[1]] <- corr_case("n5_exact", x, x + rnorm(5, sd = 0.8))
x <- rnorm(7); corrs[[2]] <- corr_case("n7_exact_negative", x, -x + rnorm(7, sd = 1.5))
x <- rnorm(9); corrs[[3]] <- corr_case("n9_exact", x, rnorm(9))
x <- rnorm(10); corrs[[4]] <- corr_case("n10_edgeworth", x, x + rnorm(10))
x <- rnorm(24); corrs[[5]] <- corr_case("n24_edgeworth", x, 0.3 * x + rnorm(24))
x <- round(runif(15) * 5); y <- round(x + runif(15) * 4)
corrs[[6]] <- corr_case("n15_ties", x, y)
x <- rnorm(1300); corrs[[7]] <- corr_case("n1300_asymptotic", x, 0.05 * x + rnorm(1300))
x <- rnorm(3); corrs[[8]] <- corr_case("n3_minimal", x, c(0.2, -1.1, 0.4))
x <- rnorm(40); corrs[[9]] <- corr_case("n40_strong", x, exp(x) + rnorm(40, sd = 0.05))

# ---------------------------------------------------------------------------------------
# t-tests: stats::t.test paired, Welch, and var.equal = TRUE.
tt_case <- function(name, x, y, paired, var_equal) {
  x <- r6(x); y <- r6(y)
  r <- t.test(x, y, paired = paired, var.equal = var_equal)
  list(name = name, x = arr(x), y = arr(y), paired = paired, var_equal = var_equal,
       t = unname(r$statistic), df = unname(r$parameter), p = r$p.value,
       conf_int = arr(as.numeric(r$conf.int)), estimate = arr(unname(r$estimate)),
       stderr = r$stderr)
}
set.seed(202)
tts <- list()
x <- rnorm(12, 10, 2); y <- x + rnorm(12, 0.8, 1)
tts[[1]] <- tt_case("paired_n12", x, y, TRUE, FALSE)
tts[[2]] <- tt_case("welch_n12_n12", x, y, FALSE, FALSE)
x <- rnorm(8, 3, 1); y <- rnorm(15, 4, 3)
tts[[3]] <- tt_case("welch_n8_n15", x, y, FALSE, FALSE)
tts[[4]] <- tt_case("pooled_n8_n15", x, y, FALSE, TRUE)
x <- rnorm(4); y <- x + c(0.1, -0.05, 0.3, 0.02)
tts[[5]] <- tt_case("paired_n4_small_diff", x, y, TRUE, FALSE)

# ---------------------------------------------------------------------------------------
# Repeated-measures ANOVA designs, long format. Cells are the Cartesian product of the
# factors' levels (first factor slowest); `mu` is the cell mean vector, `sigma` the
# within-subject covariance of the cell errors (its Cholesky factor makes them).
make_design <- function(seed, n, factors, mu, sigma, subject_sd) {
  set.seed(seed)
  grid <- expand.grid(rev(factors), stringsAsFactors = FALSE)[, rev(names(factors)),
                                                               drop = FALSE]
  cells <- nrow(grid)
  L <- chol(sigma)
  rows <- list()
  for (i in seq_len(n)) {
    e <- as.numeric(rnorm(cells) %*% L)
    v <- r6(mu + rnorm(1, sd = subject_sd) + e)
    d <- grid
    d$subject <- sprintf("s%02d", i)
    d$value <- v
    rows[[i]] <- d
  }
  out <- do.call(rbind, rows)
  out[, c("subject", names(factors), "value")]
}
ar1 <- function(k, rho, sds) diag(sds) %*% outer(1:k, 1:k, function(i, j) rho^abs(i - j)) %*% diag(sds)

anova_full <- function(df, within) {
  .args <- list(data = df, dv = "value", wid = "subject", within = within,
                between = NULL, covariate = NULL, type = NULL, white.adjust = FALSE,
                method = "anova_test")
  .args <- rstatix:::check_anova_arguments(.args)
  res <- rstatix:::car_anova(.args)
  s <- rstatix:::repeated_anova_summary(res)
  s <- rstatix:::add_anova_effect_size(s, "ges")
  a <- s$ANOVA
  effects <- lapply(seq_len(nrow(a)), function(i) list(
    effect = a$Effect[i], dfn = a$DFn[i], dfd = a$DFd[i], ssn = a$SSn[i], ssd = a$SSd[i],
    f = a$F[i], p = a$p[i], ges = a$ges[i]))
  mauchly <- list(); sph <- list()
  m <- s$`Mauchly's Test for Sphericity`
  if (!is.null(m)) {
    mauchly <- lapply(seq_len(nrow(m)), function(i) list(effect = m$Effect[i], w = m$W[i],
                                                          p = m$p[i]))
    cr <- s$`Sphericity Corrections`
    sph <- lapply(seq_len(nrow(cr)), function(i) list(
      effect = cr$Effect[i], gg_epsilon = cr$GGe[i], p_gg = cr$`p[GG]`[i],
      hf_epsilon = cr$HFe[i], p_hf = cr$`p[HF]`[i]))
  }
  # What rstatix prints (3 digits), straight from anova_test, for the "printed digits" check.
  printed <- suppressWarnings(anova_test(df, dv = value, wid = subject, within = all_of(within)))
  pa <- if (is.data.frame(printed)) printed else printed$ANOVA
  pe <- lapply(seq_len(nrow(pa)), function(i) list(
    effect = pa$Effect[i], dfn = pa$DFn[i], dfd = pa$DFd[i], f = pa$F[i], p = pa$p[i],
    ges = pa$ges[i]))
  pm <- list(); ps <- list()
  if (!is.data.frame(printed)) {
    mm <- printed$`Mauchly's Test for Sphericity`
    pm <- lapply(seq_len(nrow(mm)), function(i) list(effect = mm$Effect[i], w = mm$W[i],
                                                      p = mm$p[i]))
    cc <- printed$`Sphericity Corrections`
    ps <- lapply(seq_len(nrow(cc)), function(i) list(
      effect = cc$Effect[i], gg_epsilon = cc$GGe[i], p_gg = cc$`p[GG]`[i],
      hf_epsilon = cc$HFe[i], p_hf = cc$`p[HF]`[i]))
  }
  list(effects = effects, mauchly = mauchly, sphericity = sph,
       printed = list(effects = pe, mauchly = pm, sphericity = ps))
}

design_case <- function(name, df, within, note) {
  r <- anova_full(df, within)
  c(list(name = name, note = note, within = arr(within),
         rows = lapply(seq_len(nrow(df)), function(i) {
           row <- list(subject = df$subject[i])
           for (w in within) row[[w]] <- df[[w]][i]
           row$value <- df$value[i]
           row
         })), r)
}

res3 <- c("0.5", "1", "1.5")
res4 <- c("0.5", "1", "1.5", "2.5")
arm2 <- c("nonparetic", "paretic")
designs <- list()

d1 <- make_design(11, 10, list(resonance = res3), c(1, 1.4, 2.1), ar1(3, 0.5, c(1, 1, 1)), 1)
designs[[1]] <- design_case("oneway3", d1, "resonance", "3 levels, n = 10")

# Strongly non-spherical errors (AR(1), rising variance); seed chosen so Mauchly's p < 0.01.
for (seed in 1:500) {
  d2 <- make_design(seed, 12, list(resonance = res4), c(0, 0.3, 0.5, 1.2),
                    ar1(4, 0.9, c(0.5, 1, 2.5, 5)), 1)
  r <- anova_full(d2, "resonance")
  if (r$mauchly[[1]]$p < 0.01) break
}
designs[[2]] <- design_case("oneway4_nonspherical", d2, "resonance",
                            sprintf("4 levels, n = 12, sphericity violated (seed %d)", seed))

# Spherical errors and few subjects: seed chosen so the HF epsilon exceeds 1
# (car prints it as is and uses min(1, eps) for p[HF]).
for (seed in 1:500) {
  d3 <- make_design(1000 + seed, 7, list(resonance = res4), c(0, 0.2, 0.5, 0.6),
                    diag(4) * 0.5, 1)
  r <- anova_full(d3, "resonance")
  if (r$sphericity[[1]]$hf_epsilon > 1.02) break
}
designs[[3]] <- design_case("oneway4_hf_above_1", d3, "resonance",
                            sprintf("4 levels, n = 7, HF epsilon > 1 (seed %d)", 1000 + seed))

d4 <- make_design(44, 10, list(arm = arm2, resonance = res4),
                  c(2, 2.1, 2.3, 2.8, 1.5, 1.5, 1.4, 1.2),
                  ar1(8, 0.6, c(1, 1, 1.2, 1.5, 1, 1.3, 1.8, 2.5)) * 0.4, 0.8)
designs[[4]] <- design_case("twoway_2x4", d4, c("arm", "resonance"), "2 x 4, n = 10")

d5 <- make_design(55, 9, list(resonance = res3, haptics = c("off", "on", "tuned")),
                  c(1, 1.2, 1.1, 1.5, 1.9, 1.6, 2, 2.9, 2.2),
                  ar1(9, 0.4, seq(0.6, 1.4, length.out = 9)), 0.5)
designs[[5]] <- design_case("twoway_3x3", d5, c("resonance", "haptics"), "3 x 3, n = 9")

d6 <- make_design(66, 6, list(arm = arm2, haptics = c("off", "on"), resonance = res3),
                  seq(1, 2.1, length.out = 12), diag(12) * 0.3 + 0.1, 0.7)
designs[[6]] <- design_case("threeway_2x2x3", d6, c("arm", "haptics", "resonance"),
                            "2 x 2 x 3, n = 6 (general k-way within)")

# ---------------------------------------------------------------------------------------
# pairwise.t.test on long tables (rows sorted by subject within each level, which is how
# pairwise.t.test pairs observations when paired = TRUE).
pw_case <- function(name, df, factor, levels, paired, pool_sd, adjust) {
  df <- df[order(df[[factor]], df$subject), ]
  g <- factor(df[[factor]], levels = levels)
  r <- pairwise.t.test(df$value, g, p.adjust.method = adjust, paired = paired,
                       pool.sd = pool_sd)
  pv <- r$p.value
  comps <- list()
  for (j in seq_len(ncol(pv))) for (i in seq_len(nrow(pv))) {
    if (!is.na(pv[i, j])) {
      comps[[length(comps) + 1]] <- list(a = colnames(pv)[j], b = rownames(pv)[i],
                                         p = pv[i, j])
    }
  }
  list(name = name, factor = factor, levels = arr(levels), paired = paired,
       pool_sd = pool_sd, adjust = adjust,
       rows = lapply(seq_len(nrow(df)), function(i) list(
         subject = df$subject[i], level = df[[factor]][i], value = df$value[i])),
       comparisons = comps)
}
pws <- list(
  pw_case("oneway4_paired_bonferroni", d2, "resonance", res4, TRUE, FALSE, "bonferroni"),
  pw_case("oneway4_pooled_bonferroni", d2, "resonance", res4, FALSE, TRUE, "bonferroni"),
  pw_case("oneway4_unpooled_bonferroni", d2, "resonance", res4, FALSE, FALSE, "bonferroni"),
  pw_case("oneway3_paired_holm", d1, "resonance", res3, TRUE, FALSE, "holm"),
  pw_case("oneway3_pooled_none", d1, "resonance", res3, FALSE, TRUE, "none"),
  pw_case("oneway4_hf_paired_bonferroni", d3, "resonance", res4, TRUE, FALSE, "bonferroni")
)

fixture <- list(
  generated_by = "scripts/reference/stats_r.R",
  r_version = R.version.string,
  car_version = as.character(packageVersion("car")),
  rstatix_version = as.character(packageVersion("rstatix")),
  distributions = dist,
  correlations = corrs,
  t_tests = tts,
  anova = designs,
  pairwise = pws
)
writeLines(to_json(fixture), file.path(out_dir, "stats_r.json"))

# CSV inputs for the CLI path: the 2 x 4 design and the n = 24 correlation.
write.csv(d4, file.path(out_dir, "stats_r_anova_2x4.csv"), row.names = FALSE, quote = FALSE)
c5 <- corrs[[5]]
write.csv(data.frame(x = as.numeric(c5$x), y = as.numeric(c5$y)),
          file.path(out_dir, "stats_r_corr.csv"), row.names = FALSE, quote = FALSE)
cat("wrote", file.path(out_dir, "stats_r.json"), "\n")
