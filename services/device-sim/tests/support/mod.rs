pub mod cohort_eval;
