#!/usr/bin/env Rscript
# Reference values for Dyad's Shapiro-Wilk test (services/assessment/src/stats/shapiro.rs):
# R's shapiro.test (Royston's 1995 algorithm AS R94) on samples this script makes (seeded):
# normal, skewed, heavy-tailed and tied samples, every small n where the algorithm changes
# branch (3, 4, 5, 6, 11, 12) and large ones up to R's limit of 5000.
#
# Usage (from the workspace root):
#   Rscript scripts/reference/shapiro_r.R [OUT_DIR]
# writes OUT_DIR/shapiro_r.json (default services/assessment/tests/fixtures). Values are
# rounded to 6 decimals before the test, so the JSON text is exactly the double R used.
# R from Debian: apt-get install r-base-core r-cran-jsonlite. Generated with R 4.2.2.

suppressPackageStartupMessages(library(jsonlite))
args <- commandArgs(trailingOnly = TRUE)
out_dir <- if (length(args) >= 1) args[1] else "services/assessment/tests/fixtures"
dir.create(out_dir, showWarnings = FALSE, recursive = TRUE)

set.seed(7130)
samples <- list(
  n3 = c(1.2, 0.4, 2.9),
  n3_near_degenerate = c(1, 1.000001, 5),
  n4 = rnorm(4),
  n5 = rexp(5),
  n6 = rnorm(6, 10, 2),
  n7_uniform = runif(7),
  n11 = rnorm(11),
  n12 = rexp(12),
  n20_normal = rnorm(20, 0.5, 0.1),
  n20_lognormal = rlnorm(20),
  n30_ties = round(rnorm(30), 1),
  n50_t3 = rt(50, 3),
  n100 = rnorm(100),
  n500_gamma = rgamma(500, 2),
  n2000 = rnorm(2000, 3, 0.5),
  n5000 = rnorm(5000)
)
cases <- lapply(names(samples), function(nm) {
  x <- round(samples[[nm]], 6)
  t <- shapiro.test(x)
  list(name = nm, x = x, w = unname(t$statistic), p = t$p.value)
})
writeLines(toJSON(list(generated_with = R.version.string, cases = cases),
                  digits = NA, auto_unbox = TRUE, pretty = TRUE),
           file.path(out_dir, "shapiro_r.json"))
