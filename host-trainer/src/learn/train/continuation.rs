//! `dpvo train --continue-from RUN`: a second training stage in a new run
//! directory, from another run's last checkpoint, with changed settings.
//!
//! The new run starts as a copy of `RUN` — its checkpoint (weights, Adam's
//! state, the step counter), `losses.csv` and `val.csv` — with the keys of
//! `--config FILE` laid over `RUN/config.json`, and then resumes. `--data`,
//! `--sequences` and (when given) `--val-sequences` replace the source's, so
//! a stage may train on other footage. `RUN` is left as it was. `RUN` may be
//! a run's `best/`: its logs are then the run's, which the resume cuts back to
//! the best step. Used for
//! PoseNet-only stages (`freeze_depth`, `rotation_deg`) after a joint run;
//! see `docs/training.md`, sections "Rotation: PoseNet under-turns" and
//! "Rotation equivariance".

use std::fs;
use std::path::{Path, PathBuf};

use super::config::{apply_config_file, TrainConfig};
use crate::atomic_write::write_atomic;
use crate::cli_error::{CliError, CliResult};

/// The training data named on the command line.
#[derive(Debug, Clone)]
pub struct Data {
    /// Dataset root (absolute).
    pub root: PathBuf,
    /// Training sequences.
    pub sequences: Vec<String>,
    /// Validation sequences (empty: the source run's).
    pub val_sequences: Vec<String>,
}

/// Files copied from the source run besides `config.json` (the last two only
/// if present).
const COPIED: [&str; 3] = ["checkpoint.bin", "losses.csv", "val.csv"];

/// Prepares `out` as the continuation of run `src`, its config overlaid by
/// the JSON object in `patch` and given `data` (see the module doc). Fails,
/// with nothing written, if `out` already holds a run, `src` is not a run
/// with a checkpoint, or the patch names a key the config does not have.
/// Returns the new config.
pub fn prepare(src: &Path, out: &Path, patch: Option<&Path>, data: &Data) -> CliResult<TrainConfig> {
    if out.join("checkpoint.bin").exists() {
        return Err(CliError::input(out, "already holds a run (checkpoint.bin); choose another --out"));
    }
    if same_dir(src, out) {
        return Err(CliError::usage("--continue-from and --out name the same directory; use --resume to continue a run in place"));
    }
    let cfg_path = src.join("config.json");
    let text = fs::read_to_string(&cfg_path)
        .map_err(|e| CliError::input(&cfg_path, format!("cannot read the run's config ({e}); is this a run directory?")))?;
    // A config written before a key existed lacks it: parsing completes it
    // with the defaults, so that the patch may set any current key.
    let parsed: TrainConfig = serde_json::from_str(&text).map_err(|e| CliError::input(&cfg_path, e))?;
    let mut new = match patch {
        Some(p) => apply_config_file(parsed, p)?,
        None => parsed,
    };
    new.data = data.root.clone();
    new.sequences = data.sequences.clone();
    if !data.val_sequences.is_empty() {
        new.val_sequences = data.val_sequences.clone();
    }
    let ckpt = src.join(COPIED[0]);
    if !ckpt.is_file() {
        return Err(CliError::input(&ckpt, "no checkpoint to continue from"));
    }
    // A `RUN/best/` keeps no logs (see [`super::best`]): its run's are
    // copied whole, and the resume that follows cuts them back to the best
    // step as it cuts any run's logs to its checkpoint.
    let logs = if !src.join(COPIED[1]).is_file() && src.join("best.json").is_file() { src.parent().unwrap_or(src) } else { src };
    let read = |p: &Path| fs::read(p).map_err(|e| CliError::input(p, format!("cannot read: {e}")));
    let mut files = vec![(COPIED[0], read(&ckpt)?)];
    for &name in &COPIED[1..] {
        let p = logs.join(name);
        if p.is_file() {
            files.push((name, read(&p)?));
        }
    }
    fs::create_dir_all(out).map_err(|e| CliError::input(out, format!("cannot create the run directory: {e}")))?;
    // The checkpoint goes last: until it is in place, `out` holds no run.
    let json = serde_json::to_string_pretty(&new).map_err(|e| CliError::Internal(e.into()))?;
    write_atomic(&out.join("config.json"), json.as_bytes())?;
    for (name, bytes) in files.iter().rev() {
        write_atomic(&out.join(name), bytes)?;
    }
    Ok(new)
}

/// Whether `a` and `b` are the same existing directory.
fn same_dir(a: &Path, b: &Path) -> bool {
    matches!((fs::canonicalize(a), fs::canonicalize(b)), (Ok(x), Ok(y)) if x == y)
}
