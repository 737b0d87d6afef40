# Reference values for the object-hit analysis (services/assessment/src/stats/object_hit.rs,
# test `the_anova_matches_r_aov_with_error_strata`): a repeated-measures ANOVA of the
# median frequency with arm and trial half as within-subject factors, as thesis chapter 3
# runs it, by R's own aov with error strata.
#
#   Rscript scripts/reference/object_hit_r.R
#
# prints F and p of Arm, Half and Arm:Half with 15 digits (R 4.2.2, base R only).
d <- data.frame(
  Subject = rep(paste0("S", 1:6), each = 4),
  Arm = rep(rep(c("nonparetic", "paretic"), each = 2), 6),
  Half = rep(c("first", "second"), 12),
  mf = c(1.10, 1.62, 1.02, 1.41,
         0.95, 1.55, 0.91, 1.30,
         1.21, 1.80, 1.05, 1.52,
         1.03, 1.49, 1.00, 1.38,
         0.88, 1.71, 0.90, 1.44,
         1.15, 1.66, 0.97, 1.29),
  stringsAsFactors = TRUE
)
fit <- summary(aov(mf ~ Arm * Half + Error(Subject / (Arm * Half)), data = d))
for (stratum in names(fit)[-1]) {
  tab <- fit[[stratum]][[1]]
  term <- trimws(rownames(tab)[1])
  cat(sprintf("%s F %.15g p %.15g df %d %d\n", term, tab[1, "F value"], tab[1, "Pr(>F)"],
              tab[1, "Df"], tab[2, "Df"]))
}
