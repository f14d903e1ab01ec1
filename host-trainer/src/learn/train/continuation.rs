//! `dpvo train --continue-from RUN`: a second training stage in a new run
//! directory, from another run's last checkpoint, with changed settings.
//!
//! The new run starts as a copy of `RUN` — its checkpoint (weights, Adam's
//! state, the step counter), `losses.csv` and `val.csv` — with the command
//! line's settings laid over `RUN/config.json` (`--config FILE`'s keys, the
//! data flags, then the training flags such as `--seed`), and then resumes, so
//! a stage may train on other footage or draw another seed. `RUN` is left as
//! it was. `RUN` may be a run's `best/`: its logs are then the run's, which
//! the resume cuts back to the best step. Used for PoseNet-only stages
//! (`freeze_depth`, `rotation_deg`) after a joint run; see `docs/training.md`,
//! sections "Rotation: PoseNet under-turns" and "Rotation equivariance".

use std::fs;
use std::path::Path;

use super::config::TrainConfig;
use super::read_run_config;
use crate::atomic_write::write_atomic;
use crate::cli_error::{CliError, CliResult};

/// Files copied from the source run besides `config.json` (the last two only
/// if present).
const COPIED: [&str; 3] = ["checkpoint.bin", "losses.csv", "val.csv"];

/// Prepares `out` as the continuation of run `src`, whose config `settings`
/// turns into the new run's (the command line's settings laid over it; see
/// the module doc). Fails, with nothing written, if `out` already holds a
/// run, `src` is not a run with a checkpoint, or `settings` fails. Returns the
/// new config.
pub fn prepare(src: &Path, out: &Path, settings: impl FnOnce(TrainConfig) -> CliResult<TrainConfig>) -> CliResult<TrainConfig> {
    if out.join("checkpoint.bin").exists() {
        return Err(CliError::input(out, "already holds a run (checkpoint.bin); choose another --out"));
    }
    if same_dir(src, out) {
        return Err(CliError::usage("--continue-from and --out name the same directory; use --resume to continue a run in place"));
    }
    // A config written before a key existed lacks it: reading completes it
    // with the defaults, so that the settings may set any current key.
    let (source, _) = read_run_config(src)?;
    let new = settings(source)?;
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
