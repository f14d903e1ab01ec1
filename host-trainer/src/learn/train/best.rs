//! `RUN/best/`: the checkpoint of the best validation so far, as a run
//! directory of its own (`config.json`, `checkpoint.bin`, `best.json`), so
//! that `dpvo export --run RUN/best`, `dpvo check --run RUN/best` and
//! `dpvo train --continue-from RUN/best` take it as they take any run.
//!
//! Why: between two validations one run's depth AbsRel moves by up to 0.11
//! at the `tiny` recipe's constant rate (docs/training.md, section
//! "Run-to-run spread"), so the last checkpoint is often not the best one.
//! SC-SfMLearner keeps its best model by validation error the same way.
//!
//! The score of a validation is the mean depth AbsRel over the validation
//! sequences when all of them have depth ground truth, else the mean t_err
//! when all have poses; lower is better. A run with DepthNet frozen
//! (`freeze_depth`, a PoseNet stage) is scored by t_err alone, since its
//! AbsRel cannot change. A validation with neither writes
//! nothing. The directory is replaced when a validation scores strictly
//! lower than `best.json`'s. A fresh run removes a `RUN/best/` left in its
//! directory; a resumed run keeps it only if it was written at or before the
//! step it resumes from (later steps are trained again), and
//! `--continue-from` starts without one (its validations may differ).

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::Context;
use serde::{Deserialize, Serialize};

use super::validate::ValMetrics;
use crate::atomic_write::write_atomic;

/// The directory under a run.
pub const BEST_DIR: &str = "best";

/// `RUN/best/best.json`: which validation the checkpoint beside it is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BestRecord {
    /// The step of the checkpoint (training steps done).
    pub step: u64,
    /// The score (see the module docs).
    pub score: f64,
    /// `"abs_rel"` or `"t_err_pct"`: what `score` is the mean of.
    pub metric: String,
    /// The validation sequences.
    pub sequences: Vec<String>,
}

/// `RUN/best`.
pub fn best_dir(run: &Path) -> PathBuf {
    run.join(BEST_DIR)
}

/// The score of one validation: `(metric, mean)`, or `None` when no metric
/// is finite on every sequence; `depth_frozen` skips AbsRel.
pub fn score(ms: &[ValMetrics], depth_frozen: bool) -> Option<(&'static str, f64)> {
    if ms.is_empty() {
        return None;
    }
    let mean = |f: fn(&ValMetrics) -> f64| -> Option<f64> {
        ms.iter().all(|m| f(m).is_finite()).then(|| ms.iter().map(f).sum::<f64>() / ms.len() as f64)
    };
    let depth = if depth_frozen { None } else { mean(|m| m.abs_rel) };
    depth.map(|s| ("abs_rel", s)).or_else(|| mean(|m| m.t_err_pct).map(|s| ("t_err_pct", s)))
}

/// Reads `RUN/best/best.json`; `None` if there is none or it does not parse.
pub fn read(run: &Path) -> Option<BestRecord> {
    let text = fs::read_to_string(best_dir(run).join("best.json")).ok()?;
    serde_json::from_str(&text).ok()
}

/// Whether a validation scoring `(metric, score)` replaces `current`.
pub fn improves(current: Option<&BestRecord>, metric: &str, score: f64) -> bool {
    match current {
        None => true,
        Some(b) => b.metric != metric || score < b.score,
    }
}

/// The best record a run opened at `step` goes on from: a fresh run
/// (`resume` false) removes `RUN/best/`; a resumed one keeps it if it was
/// written at or before `step` and `checkpoint_step` (the step stored in its
/// checkpoint) agrees with `best.json`, and removes it otherwise.
pub fn on_open(run: &Path, resume: bool, step: u64, checkpoint_step: impl Fn(&Path) -> Option<u64>) -> anyhow::Result<Option<BestRecord>> {
    let dir = best_dir(run);
    let keep =
        if resume { read(run).filter(|b| b.step <= step && checkpoint_step(&dir.join("checkpoint.bin")) == Some(b.step)) } else { None };
    if keep.is_none() && dir.exists() {
        fs::remove_dir_all(&dir).with_context(|| format!("removing {}", dir.display()))?;
    }
    Ok(keep)
}

/// Writes `RUN/best/` for `record`: `config.json`, then `checkpoint.bin`, then
/// `best.json`, each atomically. An interruption between the last two leaves
/// a checkpoint whose step differs from `best.json`'s, which [`on_open`]
/// refuses.
pub fn write(run: &Path, config_json: &[u8], checkpoint: &[u8], record: &BestRecord) -> anyhow::Result<()> {
    let dir = best_dir(run);
    write_atomic(&dir.join("config.json"), config_json)?;
    write_atomic(&dir.join("checkpoint.bin"), checkpoint)?;
    let json = serde_json::to_string_pretty(record).context("best.json")?;
    write_atomic(&dir.join("best.json"), json.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(abs_rel: f64, t_err: f64) -> ValMetrics {
        ValMetrics {
            sequence: "00".into(),
            abs_rel,
            rmse: f64::NAN,
            a1: f64::NAN,
            t_err_pct: t_err,
            r_err_deg_per_100m: f64::NAN,
            ate_rmse_m: f64::NAN,
            cv_t_err_pct: f64::NAN,
        }
    }

    #[test]
    fn the_score_is_the_mean_abs_rel_else_the_mean_t_err() {
        assert_eq!(score(&[m(0.2, 5.0), m(0.4, 7.0)], false), Some(("abs_rel", 0.30000000000000004)));
        // One sequence without depth: AbsRel is not comparable across sequences, t_err is.
        assert_eq!(score(&[m(0.2, 5.0), m(f64::NAN, 7.0)], false), Some(("t_err_pct", 6.0)));
        assert_eq!(score(&[m(f64::NAN, f64::NAN)], false), None);
        assert_eq!(score(&[], false), None);
        // DepthNet frozen: its AbsRel cannot move, the trajectory can.
        assert_eq!(score(&[m(0.2, 5.0), m(0.4, 7.0)], true), Some(("t_err_pct", 6.0)));
    }

    #[test]
    fn only_a_strictly_lower_score_of_the_same_metric_improves() {
        let b = BestRecord { step: 10, score: 0.3, metric: "abs_rel".into(), sequences: vec![] };
        assert!(improves(None, "abs_rel", 9.0));
        assert!(improves(Some(&b), "abs_rel", 0.29));
        assert!(!improves(Some(&b), "abs_rel", 0.3));
        assert!(!improves(Some(&b), "abs_rel", 0.31));
        assert!(improves(Some(&b), "t_err_pct", 50.0), "another metric starts again");
    }
}
