//! The run's CSV logs and their plots: `losses.csv` (one row per step),
//! `val.csv` (one row per validation sequence and validation), how `--resume`
//! cuts them back to the checkpoint's step, and `losses.png` / `val.png`.

use std::fs;
use std::io::Write;
use std::path::Path;

use anyhow::Context;

use super::plot;
use super::step::TERMS;
use super::validate::ValMetrics;
use crate::atomic_write::write_atomic;

/// `val.csv`'s columns after `step` and `sequence`, in [`ValMetrics`] order.
const VAL_COLUMNS: [&str; 7] = ["abs_rel", "rmse", "a1", "t_err_pct", "r_err_deg_per_100m", "ate_rmse_m", "cv_t_err_pct"];

/// `losses.csv`'s header line (no newline): `step`, then [`TERMS`].
pub fn losses_header() -> String {
    format!("step,{}", TERMS.join(","))
}

/// Starts a fresh run's logs in `run`: a `losses.csv` holding only its
/// header, and no `val.csv`.
pub fn start(run: &Path) -> anyhow::Result<()> {
    write_atomic(&run.join("losses.csv"), format!("{}\n", losses_header()).as_bytes())?;
    match fs::remove_file(run.join("val.csv")) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(e).context(format!("removing {}", run.join("val.csv").display())),
        _ => Ok(()),
    }
}

/// Cuts a resumed run's logs back to the checkpoint at `step`: the losses of
/// steps before it and the validations at or before it stay. A run without a
/// `losses.csv` gets one with only the header.
pub fn resume_at(run: &Path, step: u64) -> anyhow::Result<()> {
    let losses = run.join("losses.csv");
    if !losses.exists() {
        write_atomic(&losses, format!("{}\n", losses_header()).as_bytes())?;
    }
    truncate_csv(&losses, |s| s < step)?;
    extend_losses_header(&losses)?;
    truncate_csv(&run.join("val.csv"), |s| s <= step)
}

/// Appends one row per sequence of `ms` to `run/val.csv` (created with its
/// header when missing).
pub fn append_validation(run: &Path, step: u64, ms: &[ValMetrics]) -> anyhow::Result<()> {
    let path = run.join("val.csv");
    let new = !path.exists();
    let mut f = fs::OpenOptions::new().create(true).append(true).open(&path).with_context(|| format!("opening {}", path.display()))?;
    if new {
        writeln!(f, "step,sequence,{}", VAL_COLUMNS.join(",")).context("writing val.csv")?;
    }
    for m in ms {
        writeln!(
            f,
            "{},{},{},{},{},{},{},{},{}",
            step, m.sequence, m.abs_rel, m.rmse, m.a1, m.t_err_pct, m.r_err_deg_per_100m, m.ate_rmse_m, m.cv_t_err_pct
        )
        .context("writing val.csv")?;
    }
    Ok(())
}

/// `run/losses.png` from `losses.csv` (one panel per term), and
/// `run/val.png` from `val.csv` (one curve per metric and sequence of
/// `sequences`), when those files exist.
pub fn write_plots(run: &Path, sequences: &[String]) -> anyhow::Result<()> {
    let text = fs::read_to_string(run.join("losses.csv"))?;
    let rows: Vec<Vec<f64>> = text.lines().skip(1).map(|l| l.split(',').map(|v| v.parse().unwrap_or(f64::NAN)).collect()).collect();
    let curves: Vec<plot::Curve> = TERMS
        .iter()
        .enumerate()
        .map(|(k, n)| plot::Curve {
            name: n.to_string(),
            points: rows.iter().filter(|r| r.len() > k + 1).map(|r| (r[0], r[k + 1])).collect(),
        })
        .collect();
    if !rows.is_empty() {
        plot::plot_curves(&run.join("losses.png"), &curves)?;
    }
    if let Ok(text) = fs::read_to_string(run.join("val.csv")) {
        let mut curves = Vec::new();
        // The constant-velocity column is a baseline, not a curve of the run.
        for (k, n) in VAL_COLUMNS[..6].iter().enumerate() {
            for seq in sequences {
                let points: Vec<(f64, f64)> = text
                    .lines()
                    .skip(1)
                    .map(|l| l.split(',').collect::<Vec<_>>())
                    .filter(|c| c.len() > k + 2 && c[1] == seq)
                    .map(|c| (c[0].parse().unwrap_or(f64::NAN), c[k + 2].parse().unwrap_or(f64::NAN)))
                    .collect();
                curves.push(plot::Curve { name: format!("{n} ({seq})"), points });
            }
        }
        if !curves.is_empty() {
            plot::plot_curves(&run.join("val.png"), &curves)?;
        }
    }
    Ok(())
}

/// Keeps the header and the rows whose first column (a step) satisfies `keep`.
fn truncate_csv(path: &Path, keep: impl Fn(u64) -> bool) -> anyhow::Result<()> {
    let Ok(text) = fs::read_to_string(path) else {
        return Ok(());
    };
    let mut out = String::new();
    for (i, line) in text.lines().enumerate() {
        let step = line.split(',').next().and_then(|s| s.parse::<u64>().ok());
        if i == 0 || step.is_some_and(&keep) {
            out.push_str(line);
            out.push('\n');
        }
    }
    write_atomic(path, out.as_bytes())
}

/// A run written before the last terms of [`TERMS`] existed gets the current
/// header; its old rows keep their (fewer) columns, which the plot reads.
fn extend_losses_header(path: &Path) -> anyhow::Result<()> {
    let Ok(text) = fs::read_to_string(path) else {
        return Ok(());
    };
    let header = losses_header();
    let (first, rest) = text.split_once('\n').unwrap_or((text.as_str(), ""));
    if first == header || !header.starts_with(&format!("{first},")) {
        return Ok(());
    }
    write_atomic(path, format!("{header}\n{rest}").as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn metrics(seq: &str) -> ValMetrics {
        ValMetrics {
            sequence: seq.to_string(),
            abs_rel: 0.25,
            rmse: 3.0,
            a1: 0.7,
            t_err_pct: 12.0,
            r_err_deg_per_100m: 4.0,
            ate_rmse_m: 1.5,
            cv_t_err_pct: 30.0,
        }
    }

    /// `--resume` at step 3 keeps the losses of steps 0–2 and the validations
    /// of steps up to 3, and an old, shorter `losses.csv` header grows to the
    /// current one.
    #[test]
    fn resume_cuts_the_logs_back_to_the_checkpoint() {
        let dir = tempfile::tempdir().unwrap();
        let run = dir.path();
        start(run).unwrap();
        let mut losses = fs::read_to_string(run.join("losses.csv")).unwrap();
        assert_eq!(losses, format!("{}\n", losses_header()));
        for s in 0..6 {
            losses.push_str(&format!("{s},{}\n", vec!["0.5"; TERMS.len()].join(",")));
        }
        fs::write(run.join("losses.csv"), &losses).unwrap();
        for s in [2, 3, 4] {
            append_validation(run, s, &[metrics("12"), metrics("22")]).unwrap();
        }
        resume_at(run, 3).unwrap();
        let steps = |name: &str| -> Vec<String> {
            fs::read_to_string(run.join(name)).unwrap().lines().skip(1).map(|l| l.split(',').next().unwrap().to_string()).collect()
        };
        assert_eq!(steps("losses.csv"), ["0", "1", "2"]);
        assert_eq!(steps("val.csv"), ["2", "2", "3", "3"]);

        let old = format!("step,{}\n0,1\n", TERMS[0]);
        fs::write(run.join("losses.csv"), old).unwrap();
        resume_at(run, 1).unwrap();
        assert_eq!(fs::read_to_string(run.join("losses.csv")).unwrap(), format!("{}\n0,1\n", losses_header()));
    }

    /// A resumed run without logs (a run directory copied by hand) gets a
    /// `losses.csv` with only the header, and no `val.csv`.
    #[test]
    fn resume_without_logs_starts_them() {
        let dir = tempfile::tempdir().unwrap();
        resume_at(dir.path(), 5).unwrap();
        assert_eq!(fs::read_to_string(dir.path().join("losses.csv")).unwrap(), format!("{}\n", losses_header()));
        assert!(!dir.path().join("val.csv").exists());
    }

    /// A fresh start removes an earlier run's `val.csv`; the rows written
    /// after it carry the header and every metric.
    #[test]
    fn a_fresh_start_drops_old_validations() {
        let dir = tempfile::tempdir().unwrap();
        append_validation(dir.path(), 7, &[metrics("12")]).unwrap();
        start(dir.path()).unwrap();
        assert!(!dir.path().join("val.csv").exists());
        append_validation(dir.path(), 1, &[metrics("22")]).unwrap();
        let text = fs::read_to_string(dir.path().join("val.csv")).unwrap();
        assert_eq!(text, format!("step,sequence,{}\n1,22,0.25,3,0.7,12,4,1.5,30\n", VAL_COLUMNS.join(",")));
    }
}
