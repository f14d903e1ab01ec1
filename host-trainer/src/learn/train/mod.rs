//! `dpvo train`: unsupervised training of DepthNet and PoseNet (Burn, Adam),
//! resumable, with per-step loss logging, validation and plots.
//!
//! # A run directory `RUN/`
//! - `config.json`: the [`TrainConfig`] (written when the run starts; `--resume`
//!   reads it back, and only the run length comes from the command line);
//! - `losses.csv`: one row per step, `step` then one column per term of
//!   [`step::TERMS`] (unweighted terms, `total` weighted), values printed as
//!   shortest round-trip decimals;
//! - `val.csv`: validation metrics per sequence at every validation (both
//!   logs in [`logs`]);
//! - `checkpoint.bin`: the latest checkpoint, replaced atomically (temporary
//!   file, then rename; format in [`checkpoint`]): both networks, the Adam
//!   state and the step counter; data order and augmentation are functions of
//!   `(seed, step)` (see [`data`]), so this is all a resumed run needs to give the
//!   same losses as an uninterrupted one;
//! - `checkpoints/step-NNNNNN.bin`: every checkpoint, with `keep_checkpoints`
//!   (for `dpvo average`; a fresh run removes the directory);
//! - `best/`: the checkpoint of the best validation so far, a run directory
//!   of its own ([`best`]);
//! - `losses.png`, `val.png`, `summary.json` at the end.
//!
//! Ctrl-C stops after the current step, saves a checkpoint and exits cleanly.
//! The command line is in [`command`].

pub mod best;
pub mod checkpoint;
pub mod command;
pub mod config;
pub mod continuation;
pub mod data;
pub mod logs;
pub mod plot;
pub mod rotation_aug;
pub mod step;
pub mod validate;

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::Context;
use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::store::ModuleRecord;
use burn::tensor::{Bytes, Device};
use dpvo_core::NetSpec;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use checkpoint::CkptState;
pub use command::{make_device, run, TrainArgs};
pub use config::{LossConfig, TrainConfig};
use data::{Augmentation, LoadedSequence, SnippetSet};
pub use step::{compute_losses, LossTerms, Nets, TERMS};
use validate::{validate_sequence, ValMetrics};

use crate::atomic_write::write_atomic;
use crate::cli_error::{CliError, CliResult};

/// When a run stops.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StopRule {
    /// At this total step count.
    Steps(u64),
    /// After this many seconds of this invocation.
    Seconds(f64),
}

/// What a finished (or interrupted) run reports.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RunSummary {
    /// Total steps done.
    pub steps: u64,
    /// Steps done by this invocation.
    pub steps_this_run: u64,
    /// Wall seconds of this invocation's training steps.
    pub train_seconds: f64,
    /// Steps per second of this invocation.
    pub steps_per_s: f64,
    /// Mean of each term over the first and the last 10 % of this invocation's steps.
    pub first_losses: Vec<(String, f64)>,
    /// See `first_losses`.
    pub last_losses: Vec<(String, f64)>,
    /// The last validation.
    pub validation: Vec<ValMetrics>,
    /// Whether Ctrl-C stopped it.
    pub interrupted: bool,
    /// The best validation so far (`RUN/best/`), if any scored.
    pub best: Option<best::BestRecord>,
}

static STOP: AtomicBool = AtomicBool::new(false);
static HANDLER: std::sync::Once = std::sync::Once::new();

/// The Adam optimizer of `config` (its betas and ε).
pub fn adam(config: &TrainConfig) -> ModuleOptimizer {
    AdamConfig::new().with_beta_1(config.beta1).with_beta_2(config.beta2).with_epsilon(config.adam_eps).init()
}

/// A training session over one run directory.
pub struct Trainer {
    /// The configuration.
    pub config: TrainConfig,
    /// The networks.
    pub nets: Nets,
    optim: ModuleOptimizer,
    /// Steps done.
    pub step: u64,
    data: SnippetSet,
    val: Vec<(String, LoadedSequence)>,
    device: Device,
    run: PathBuf,
    csv: Option<fs::File>,
    /// Losses of this session's steps.
    pub history: Vec<Vec<f32>>,
    last_val: Vec<ValMetrics>,
    best: Option<best::BestRecord>,
}

impl std::fmt::Debug for Trainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trainer").field("run", &self.run).field("step", &self.step).field("config", &self.config).finish_non_exhaustive()
    }
}

fn data_err(e: crate::datasets::DataError) -> CliError {
    CliError::Input(e.to_string())
}

impl Trainer {
    /// Starts a new run in `run` with `config` (fails if `run` already holds a
    /// checkpoint), or resumes it (`resume`: the config is read from
    /// `run/config.json`).
    pub fn open(config: TrainConfig, run: &Path, resume: bool, device: Device) -> CliResult<Trainer> {
        let ckpt = run.join("checkpoint.bin");
        let config = if resume {
            read_run_config(run)?.0
        } else {
            if ckpt.exists() {
                return Err(CliError::input(run, "already holds a run (checkpoint.bin); pass --resume or choose another --out"));
            }
            config
        };
        let spec = config.validate().map_err(CliError::usage)?;
        let size = (spec.width as u32, spec.height as u32);
        let load = |names: &[String]| -> CliResult<Vec<(String, LoadedSequence)>> {
            names.iter().map(|n| Ok((n.clone(), LoadedSequence::load(&config.data, n, size).map_err(data_err)?))).collect()
        };
        let train = load(&config.sequences)?;
        let val = load(&config.val_sequences)?;
        let data = SnippetSet::new(
            train.into_iter().map(|(_, s)| s).collect(),
            config.snippet_stride,
            (size.0 as usize, size.1 as usize),
            config.seed,
            Augmentation {
                flip_prob: config.flip_prob,
                brightness: config.brightness,
                rotation_deg: config.rotation_deg,
                rotation_share: config.rotation_share,
            },
        );
        if data.is_empty() {
            return Err(CliError::input(
                config.data.join("sequences"),
                format!("sequences {:?} hold no snippet of stride {} (too few frames)", config.sequences, config.snippet_stride),
            ));
        }
        let mut nets = Nets::init(&config, &spec, &device);
        let mut optim = adam(&config);
        let mut step = 0;
        fs::create_dir_all(run).map_err(|e| CliError::input(run, format!("cannot create the run directory: {e}")))?;
        if resume {
            let bytes = fs::read(&ckpt).map_err(|e| CliError::input(&ckpt, format!("cannot read the checkpoint: {e}")))?;
            let state;
            (state, nets, optim) = restore_checkpoint(nets, optim, &bytes, &ckpt)?;
            step = state.step;
            logs::resume_at(run, step).map_err(CliError::Internal)?;
        } else {
            let json = serde_json::to_string_pretty(&config).map_err(CliError::internal)?;
            write_atomic(&run.join("config.json"), json.as_bytes())?;
            logs::start(run).map_err(CliError::Internal)?;
            let kept = run.join(checkpoint::KEPT_DIR);
            if kept.is_dir() {
                fs::remove_dir_all(&kept).map_err(|e| CliError::input(&kept, format!("cannot remove the last run's checkpoints: {e}")))?;
            }
        }
        let best = best::on_open(run, resume, step, |p| fs::read(p).ok().and_then(|b| checkpoint::state(&b).ok()).map(|state| state.step))
            .map_err(CliError::Internal)?;
        // `Module::freeze` also stops batch norm's running statistics, which a
        // plain gradient filter would leave following the batches. Unfreezing
        // otherwise undoes a frozen stage restored from its checkpoint.
        nets.depth = if config.freeze_depth { nets.depth.freeze() } else { nets.depth.unfreeze() };
        let csv = fs::OpenOptions::new()
            .append(true)
            .open(run.join("losses.csv"))
            .with_context(|| format!("opening {}", run.join("losses.csv").display()))?;
        Ok(Trainer {
            config,
            nets,
            optim,
            step,
            data,
            val,
            device,
            run: run.to_path_buf(),
            csv: Some(csv),
            history: Vec::new(),
            last_val: Vec::new(),
            best,
        })
    }

    /// The spec the networks were built from.
    pub fn spec(&self) -> NetSpec {
        self.nets.depth.spec
    }

    /// The batch of step `step` (what [`Trainer::train_step`] uses at that step).
    pub fn batch(&mut self, step: u64) -> data::Batch {
        self.data.batch(step, self.config.batch, &self.device)
    }

    /// One optimisation step; returns the loss terms (in [`TERMS`] order) and
    /// appends them to `losses.csv`.
    pub fn train_step(&mut self) -> CliResult<Vec<f32>> {
        let batch = self.batch(self.step);
        let terms = compute_losses(&self.nets, &batch, &self.config.loss);
        let values = terms.values();
        if values.iter().any(|v| !v.is_finite()) {
            return Err(CliError::Internal(anyhow::anyhow!("non-finite loss at step {}: {values:?}", self.step)));
        }
        let grads = terms.total.backward();
        // A frozen DepthNet (`freeze_depth`, see `open`) has no gradients, so
        // Adam leaves it as it is.
        let grads = GradientsParams::from_grads(grads, &self.nets);
        let nets = self.nets.clone();
        self.nets = self.optim.step(self.config.lr_at(self.step), nets, grads);
        if let Some(f) = &mut self.csv {
            let row: Vec<String> = values.iter().map(|v| v.to_string()).collect();
            writeln!(f, "{},{}", self.step, row.join(",")).context("writing losses.csv")?;
        }
        self.step += 1;
        self.history.push(values.clone());
        Ok(values)
    }

    /// Writes the checkpoint atomically.
    pub fn save_checkpoint(&mut self) -> CliResult {
        if let Some(f) = &mut self.csv {
            f.flush().context("flushing losses.csv")?;
            f.sync_all().context("syncing losses.csv")?;
        }
        let out = self.checkpoint_bytes()?;
        write_atomic(&self.run.join("checkpoint.bin"), &out)?;
        if self.config.keep_checkpoints {
            write_atomic(&checkpoint::kept_path(&self.run, self.step), &out)?;
        }
        Ok(())
    }

    /// The checkpoint of the current state ([`checkpoint`]).
    fn checkpoint_bytes(&self) -> CliResult<Vec<u8>> {
        // From the `valid` networks: making them valid commits batch norm's
        // last running-statistics update, which Burn holds back until the
        // next update and a record of the training networks would miss.
        let model = self.nets.valid().into_record().into_bytes().map_err(CliError::internal)?;
        let opt = self.optim.into_bytes().map_err(CliError::internal)?;
        let state = CkptState { step: self.step, seed: self.config.seed };
        checkpoint::encode(&state, &model, &opt).map_err(CliError::internal)
    }

    /// The best validation so far (`RUN/best/`).
    pub fn best(&self) -> Option<&best::BestRecord> {
        self.best.as_ref()
    }

    /// `losses.png` and `val.png` from the run's logs ([`logs::write_plots`]).
    pub fn write_plots(&self) -> anyhow::Result<()> {
        let names: Vec<String> = self.val.iter().map(|(n, _)| n.clone()).collect();
        logs::write_plots(&self.run, &names)
    }

    /// Replaces `RUN/best/` with the current state if `ms` scores better.
    fn keep_if_best(&mut self, ms: &[ValMetrics]) -> CliResult {
        let Some((metric, score)) = best::score(ms, self.config.freeze_depth) else { return Ok(()) };
        if !best::improves(self.best.as_ref(), metric, score) {
            return Ok(());
        }
        let record = best::BestRecord {
            step: self.step,
            score,
            metric: metric.to_string(),
            sequences: ms.iter().map(|m| m.sequence.clone()).collect(),
        };
        let config = serde_json::to_string_pretty(&self.config).map_err(CliError::internal)?;
        best::write(&self.run, config.as_bytes(), &self.checkpoint_bytes()?, &record).map_err(CliError::Internal)?;
        self.best = Some(record);
        Ok(())
    }

    /// Validates on the held-out sequences (inference mode) and appends to `val.csv`.
    pub fn validate(&mut self) -> CliResult<Vec<ValMetrics>> {
        if self.val.is_empty() {
            return Ok(Vec::new());
        }
        let eval = self.nets.valid();
        let device = self.device.clone().without_autodiff();
        let ms: Vec<ValMetrics> = self
            .val
            .iter()
            .map(|(n, s)| validate_sequence(&eval, s, n, self.config.val_depth_frames, self.config.pose_mirror_average, &device))
            .collect();
        logs::append_validation(&self.run, self.step, &ms).map_err(CliError::Internal)?;
        self.keep_if_best(&ms)?;
        self.last_val = ms.clone();
        Ok(ms)
    }

    /// Trains until `stop` (or Ctrl-C when `ctrl_c`), checkpointing and
    /// validating on the way; plots and `summary.json` at the end.
    pub fn run(&mut self, stop: StopRule, progress: bool, ctrl_c: bool) -> CliResult<RunSummary> {
        if ctrl_c {
            HANDLER.call_once(|| {
                let _ = ctrlc::set_handler(|| STOP.store(true, Ordering::SeqCst));
            });
        }
        let start_step = self.step;
        let started = Instant::now();
        let bar = if progress { ProgressBar::with_draw_target(None, ProgressDrawTarget::stderr()) } else { ProgressBar::hidden() };
        match stop {
            StopRule::Steps(n) => {
                bar.set_length(n.saturating_sub(start_step));
                bar.set_style(
                    ProgressStyle::with_template("{elapsed_precise} {bar:30} {pos}/{len} steps {per_sec} ETA {eta} {msg}")
                        .expect("template"),
                );
            }
            StopRule::Seconds(s) => {
                bar.set_length(s.ceil() as u64);
                bar.set_style(ProgressStyle::with_template("{elapsed_precise} {bar:30} {pos}/{len} s ETA {eta} {msg}").expect("template"));
            }
        }
        let mut interrupted = false;
        loop {
            let done = match stop {
                StopRule::Steps(n) => self.step >= n,
                StopRule::Seconds(s) => started.elapsed().as_secs_f64() >= s,
            };
            if done {
                break;
            }
            if ctrl_c && STOP.load(Ordering::SeqCst) {
                interrupted = true;
                break;
            }
            let v = self.train_step()?;
            let ran = self.step - start_step;
            let secs = started.elapsed().as_secs_f64();
            match stop {
                StopRule::Steps(_) => bar.set_position(ran),
                StopRule::Seconds(_) => bar.set_position(secs as u64),
            }
            bar.set_message(format!("step {} loss {:.4} photo {:.4} ({:.2} steps/s)", self.step, v[0], v[1], ran as f64 / secs.max(1e-9)));
            if self.config.val_every > 0 && self.step % self.config.val_every == 0 {
                let ms = self.validate()?;
                for m in &ms {
                    bar.println(format!(
                        "step {}: val {} AbsRel {:.3} t_err {:.2}% (constant velocity {:.2}%)",
                        self.step, m.sequence, m.abs_rel, m.t_err_pct, m.cv_t_err_pct
                    ));
                }
            }
            if self.config.checkpoint_every > 0 && self.step % self.config.checkpoint_every == 0 {
                self.save_checkpoint()?;
            }
        }
        let train_seconds = started.elapsed().as_secs_f64();
        bar.finish_and_clear();
        self.save_checkpoint()?;
        let steps_this_run = self.step - start_step;
        if interrupted {
            eprintln!("dpvo train: interrupted at step {}; checkpoint saved, continue with --resume", self.step);
        } else {
            let validated_now = self.config.val_every > 0 && self.step % self.config.val_every == 0 && steps_this_run > 0;
            if !validated_now {
                self.validate()?;
            }
        }
        self.write_plots().map_err(CliError::Internal)?;
        let means = |rows: &[Vec<f32>]| -> Vec<(String, f64)> {
            TERMS
                .iter()
                .enumerate()
                .map(|(k, n)| (n.to_string(), rows.iter().map(|r| r[k] as f64).sum::<f64>() / rows.len().max(1) as f64))
                .collect()
        };
        let tenth = (self.history.len() / 10).max(1).min(self.history.len());
        let summary = RunSummary {
            steps: self.step,
            steps_this_run,
            train_seconds,
            steps_per_s: steps_this_run as f64 / train_seconds.max(1e-9),
            first_losses: means(&self.history[..tenth]),
            last_losses: means(&self.history[self.history.len() - tenth..]),
            validation: self.last_val.clone(),
            interrupted,
            best: self.best.clone(),
        };
        let json = serde_json::to_string_pretty(&summary).map_err(CliError::internal)?;
        write_atomic(&self.run.join("summary.json"), json.as_bytes())?;
        Ok(summary)
    }
}

/// Loads the networks of a run (for export and checks): `(config, nets)` on `device`.
pub fn load_run(run: &Path, device: &Device) -> CliResult<(TrainConfig, Nets)> {
    let (config, spec) = read_run_config(run)?;
    let (_, nets, _) = load_checkpoint(&config, &spec, &run.join("checkpoint.bin"), device)?;
    Ok((config, nets))
}

/// `RUN/config.json` and the spec it names; errors name the file.
pub fn read_run_config(run: &Path) -> CliResult<(TrainConfig, NetSpec)> {
    let p = run.join("config.json");
    let text = fs::read_to_string(&p).map_err(|e| CliError::input(&p, format!("cannot read ({e}); is this a run directory?")))?;
    let config: TrainConfig = serde_json::from_str(&text).map_err(|e| CliError::input(&p, e))?;
    let spec = config.net_spec().map_err(|e| CliError::input(&p, e))?;
    Ok((config, spec))
}

/// Loads checkpoint file `ckpt` of a run with `config` (whose spec is
/// `spec`): its state, its networks on `device`, and Adam's state as stored
/// (burnpack bytes).
pub fn load_checkpoint(config: &TrainConfig, spec: &NetSpec, ckpt: &Path, device: &Device) -> CliResult<(CkptState, Nets, Vec<u8>)> {
    let bytes = fs::read(ckpt).map_err(|e| CliError::input(ckpt, format!("cannot read: {e}")))?;
    let (state, model, opt) = checkpoint::parse(&bytes).map_err(|e| CliError::input(ckpt, e))?;
    // Drawn as a run draws them (under `Nets::init`'s lock on the seeded
    // generator), so that loading never shifts a concurrent run's weights.
    let nets = load_nets(Nets::init(config, spec, device), model, ckpt)?;
    Ok((state, nets, opt))
}

/// Checkpoint `bytes` (read from `ckpt`, named in errors) restored into
/// `nets` and `optim`, which give the shapes: its state, the networks and
/// Adam. A checkpoint of other networks, or any damage, is an input error.
pub fn restore_checkpoint(nets: Nets, optim: ModuleOptimizer, bytes: &[u8], ckpt: &Path) -> CliResult<(CkptState, Nets, ModuleOptimizer)> {
    let (state, model, opt) = checkpoint::parse(bytes).map_err(|e| CliError::input(ckpt, e))?;
    let nets = load_nets(nets, model, ckpt)?;
    check_optimizer_record(&opt).map_err(|e| CliError::input(ckpt, format!("optimizer state: {e}")))?;
    let optim = optim.from_bytes(Bytes::from_bytes_vec(opt)).map_err(|e| CliError::input(ckpt, e))?;
    Ok((state, nets, optim))
}

/// Refuses an optimizer record (burnpack bytes) that Burn's loader would
/// panic on rather than refuse: a state tensor that names no parameter.
fn check_optimizer_record(opt: &[u8]) -> Result<(), String> {
    let reader = burn_pack::Reader::from_bytes(Bytes::from_bytes_vec(opt.to_vec())).map_err(|e| e.to_string())?;
    for t in reader.into_tensors().map_err(|e| e.to_string())? {
        if t.param_id.is_none() {
            return Err(format!("tensor {:?} names no parameter", t.name));
        }
    }
    Ok(())
}

/// `nets` with the weights of burnpack record `model` from checkpoint `ckpt`.
fn load_nets(nets: Nets, model: Vec<u8>, ckpt: &Path) -> CliResult<Nets> {
    let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(model)).map_err(|e| CliError::input(ckpt, e))?;
    nets.try_load_record(record).map_err(|e| CliError::input(ckpt, e))
}
