//! `dpvo train`: unsupervised training of DepthNet and PoseNet (Burn, Adam),
//! resumable, with per-step loss logging, validation and plots.
//!
//! # A run directory `RUN/`
//! - `config.json`: the [`TrainConfig`] (written when the run starts; `--resume`
//!   reads it back, and only the run length comes from the command line);
//! - `losses.csv`: one row per step, `step` then one column per term of
//!   [`step::TERMS`] (unweighted terms, `total` weighted), values printed as
//!   shortest round-trip decimals;
//! - `val.csv`: validation metrics per sequence at every validation;
//! - `checkpoint.bin`: the latest checkpoint, replaced atomically (temporary
//!   file, then rename; format in [`checkpoint`]): both networks, the Adam
//!   state and the step counter; data order and augmentation are functions of
//!   `(seed, step)` (see [`data`]), so this is all a resumed run needs to give the
//!   same losses as an uninterrupted one;
//! - `best/`: the checkpoint of the best validation so far, a run directory
//!   of its own ([`best`]);
//! - `losses.png`, `val.png`, `summary.json` at the end.
//!
//! Ctrl-C stops after the current step, saves a checkpoint and exits cleanly.

pub mod best;
pub mod checkpoint;
pub mod config;
pub mod continuation;
pub mod data;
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
use dpvo_core::spec::Preset;
use dpvo_core::NetSpec;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use checkpoint::CkptState;
pub use config::{LossConfig, SpecConfig, TrainConfig};
use data::{Augmentation, LoadedSequence, SnippetSet};
pub use step::{compute_losses, LossTerms, Nets, TERMS};
use validate::{validate_sequence, ValMetrics};

use crate::atomic_write::write_atomic;
use crate::cli_error::{CliError, CliResult};
use crate::model::{DepthNet, PoseNet};

/// `dpvo train` arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct TrainArgs {
    /// Dataset root in KITTI layout (DIR/sequences/NN/...).
    #[arg(long)]
    pub data: PathBuf,
    /// Training sequences, comma-separated (e.g. 00,01).
    #[arg(long, value_delimiter = ',', required = true)]
    pub sequences: Vec<String>,
    /// Held-out validation sequences, comma-separated.
    #[arg(long, value_delimiter = ',')]
    pub val_sequences: Vec<String>,
    /// Network preset: paper, edge or tiny.
    #[arg(long, default_value = "tiny")]
    pub preset: String,
    /// Run directory (config, losses, checkpoints, plots; RUN/best/ holds the
    /// checkpoint of the best validation, a run directory of its own).
    #[arg(long)]
    pub out: PathBuf,
    /// Train until this many steps in total (default 1000 without --minutes).
    #[arg(long, conflicts_with = "minutes")]
    pub steps: Option<u64>,
    /// Train for this many minutes of wall time (this invocation).
    #[arg(long)]
    pub minutes: Option<f64>,
    /// Continue the run in --out from its last checkpoint (with its own
    /// config: the flags that set training options are ignored).
    #[arg(long)]
    pub resume: bool,
    /// Start --out as a copy of run RUN at its last checkpoint (weights,
    /// Adam's state, step, logs) and continue it there, with --config's keys
    /// laid over RUN's config and --data, --sequences and --val-sequences
    /// replacing RUN's (the other flags are ignored): a second training
    /// stage, e.g. PoseNet alone. RUN is not modified.
    #[arg(long, value_name = "RUN", conflicts_with = "resume")]
    pub continue_from: Option<PathBuf>,
    /// Snippets per step (default 4).
    #[arg(long)]
    pub batch: Option<usize>,
    /// Adam learning rate (default 1e-3).
    #[arg(long)]
    pub lr: Option<f64>,
    /// Seed of weights, data order and augmentation (default 1).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Ablation: no-occlusion, no-geometry or no-de.
    #[arg(long)]
    pub ablation: Option<String>,
    /// Compute device: flex (CPU), or wgpu / cuda when built with those features.
    #[arg(long, default_value = "flex")]
    pub device: String,
    /// Steps between checkpoints (default 200).
    #[arg(long)]
    pub checkpoint_every: Option<u64>,
    /// Steps between validations (default 500; 0: only at the end).
    #[arg(long)]
    pub val_every: Option<u64>,
    /// JSON file whose keys override the default config (the keys of
    /// `RUN/config.json`, e.g. `{"loss": {"smoothness": 0.01}, "init": {"depth_bias": -1.5}}`);
    /// the flags above override it in turn, except --preset, whose spec a
    /// `spec` key in the file replaces.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// Overlays the JSON object `over` on `base`, key by key (nested objects
/// merge); a key `base` does not have is refused, named by its dotted path.
fn overlay(base: &mut serde_json::Value, over: serde_json::Value, prefix: &str) -> Result<(), String> {
    match (base, over) {
        (serde_json::Value::Object(b), serde_json::Value::Object(o)) => {
            for (k, v) in o {
                let path = format!("{prefix}{k}");
                let slot = b.get_mut(&k).ok_or_else(|| path.clone())?;
                overlay(slot, v, &format!("{path}."))?;
            }
            Ok(())
        }
        (slot, v) => {
            *slot = v;
            Ok(())
        }
    }
}

/// `config` with the overrides of the JSON file `path` (unknown keys refused).
pub(crate) fn apply_config_file(config: TrainConfig, path: &Path) -> CliResult<TrainConfig> {
    let text = fs::read_to_string(path).map_err(|e| CliError::input(path, format!("cannot read the config file: {e}")))?;
    let over: serde_json::Value = serde_json::from_str(&text).map_err(|e| CliError::input(path, e))?;
    if !over.is_object() {
        return Err(CliError::input(path, "expected a JSON object of config keys"));
    }
    let mut base = serde_json::to_value(&config).map_err(internal)?;
    overlay(&mut base, over, "").map_err(|k| CliError::input(path, format!("unknown config key {k:?}")))?;
    serde_json::from_value(base).map_err(|e| CliError::input(path, e))
}

/// Makes the compute device named `name` (with autodiff).
pub fn make_device(name: &str) -> CliResult<Device> {
    let d = match name {
        "flex" | "cpu" => Device::flex(),
        #[cfg(feature = "wgpu")]
        "wgpu" => Device::wgpu(burn::tensor::DeviceKind::DefaultDevice),
        #[cfg(feature = "cuda")]
        "cuda" => Device::cuda(0),
        "wgpu" | "cuda" => {
            return Err(CliError::usage(format!(
                "--device {name}: this dpvo was built without GPU support (rebuild with --features {name})"
            )))
        }
        other => return Err(CliError::usage(format!("--device {other:?}: expected flex, wgpu or cuda"))),
    };
    Ok(d.autodiff())
}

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

fn data_err(e: crate::data::DataError) -> CliError {
    CliError::Input(e.to_string())
}

fn internal(e: impl std::fmt::Display) -> CliError {
    CliError::Internal(anyhow::anyhow!("{e}"))
}

impl Trainer {
    /// Starts a new run in `run` with `config` (fails if `run` already holds a
    /// checkpoint), or resumes it (`resume`: the config is read from
    /// `run/config.json`).
    pub fn open(config: TrainConfig, run: &Path, resume: bool, device: Device) -> CliResult<Trainer> {
        let ckpt = run.join("checkpoint.bin");
        let config = if resume {
            let p = run.join("config.json");
            let text = fs::read_to_string(&p)
                .map_err(|e| CliError::input(&p, format!("cannot read the run's config ({e}); is this a run directory?")))?;
            serde_json::from_str::<TrainConfig>(&text).map_err(|e| CliError::input(&p, e))?
        } else {
            if ckpt.exists() {
                return Err(CliError::input(run, "already holds a run (checkpoint.bin); pass --resume or choose another --out"));
            }
            config
        };
        let spec = config.spec.to_spec().map_err(CliError::usage)?;
        if config.batch == 0 {
            return Err(CliError::usage("--batch must be at least 1"));
        }
        if !(0.0..=30.0).contains(&config.rotation_deg) {
            return Err(CliError::usage(format!("rotation_deg {}: must be between 0 and 30 degrees", config.rotation_deg)));
        }
        if !(config.lr_gamma.is_finite() && config.lr_gamma > 0.0) {
            return Err(CliError::usage(format!("lr_gamma {}: must be positive", config.lr_gamma)));
        }
        if config.lr_milestones.windows(2).any(|w| w[0] >= w[1]) {
            return Err(CliError::usage(format!("lr_milestones {:?}: must be increasing", config.lr_milestones)));
        }
        if !(0.0..=1.0).contains(&config.rotation_share) {
            return Err(CliError::usage(format!("rotation_share {}: must be between 0 and 1", config.rotation_share)));
        }
        if !(1..=2).contains(&config.loss.smoothness_order) {
            return Err(CliError::usage(format!("loss.smoothness_order {}: must be 1 or 2", config.loss.smoothness_order)));
        }
        if config.loss.coarse_depth_levels > 4 {
            return Err(CliError::usage(format!("loss.coarse_depth_levels {}: at most 4", config.loss.coarse_depth_levels)));
        }
        if let Some(k) = config.loss.photometric_blur.iter().find(|&&k| k % 2 == 0 || k >= spec.height.min(spec.width) as usize) {
            return Err(CliError::usage(format!(
                "loss.photometric_blur: {k} must be odd and smaller than the image ({}x{})",
                spec.width, spec.height
            )));
        }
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
        device.seed(config.seed);
        let init = config.init;
        let mut nets = Nets { depth: DepthNet::with_init(&spec, &init, &device), pose: PoseNet::with_init(&spec, &init, &device) };
        nets.depth = nets.depth.with_coarse_heads(config.loss.coarse_depth_levels, &init, &device);
        let mut optim = AdamConfig::new().with_beta_1(config.beta1).with_beta_2(config.beta2).with_epsilon(config.adam_eps).init();
        let mut step = 0;
        fs::create_dir_all(run).map_err(|e| CliError::input(run, format!("cannot create the run directory: {e}")))?;
        if resume {
            let bytes = fs::read(&ckpt).map_err(|e| CliError::input(&ckpt, format!("cannot read the checkpoint: {e}")))?;
            let (state, model, opt) = checkpoint::parse(&bytes).map_err(|e| CliError::input(&ckpt, e))?;
            let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(model)).map_err(|e| CliError::input(&ckpt, e))?;
            nets = nets.try_load_record(record).map_err(|e| CliError::input(&ckpt, e))?;
            optim = optim.from_bytes(Bytes::from_bytes_vec(opt)).map_err(|e| CliError::input(&ckpt, e))?;
            step = state.step;
            truncate_csv(&run.join("losses.csv"), |s| s < step).map_err(CliError::Internal)?;
            extend_losses_header(&run.join("losses.csv")).map_err(CliError::Internal)?;
            truncate_csv(&run.join("val.csv"), |s| s <= step).map_err(CliError::Internal)?;
        } else {
            let json = serde_json::to_string_pretty(&config).map_err(internal)?;
            write_atomic(&run.join("config.json"), json.as_bytes())?;
            let header = format!("step,{}\n", TERMS.join(","));
            write_atomic(&run.join("losses.csv"), header.as_bytes())?;
            let _ = fs::remove_file(run.join("val.csv"));
        }
        let best =
            best::on_open(run, resume, step, |p| fs::read(p).ok().and_then(|b| checkpoint::parse(&b).ok()).map(|(state, _, _)| state.step))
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
        Ok(())
    }

    /// The checkpoint of the current state ([`checkpoint`]).
    fn checkpoint_bytes(&self) -> CliResult<Vec<u8>> {
        let model = self.nets.clone().into_record().into_bytes().map_err(internal)?;
        let opt = self.optim.into_bytes().map_err(internal)?;
        let state = CkptState { step: self.step, seed: self.config.seed };
        checkpoint::encode(&state, &model, &opt).map_err(internal)
    }

    /// The best validation so far (`RUN/best/`).
    pub fn best(&self) -> Option<&best::BestRecord> {
        self.best.as_ref()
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
        let config = serde_json::to_string_pretty(&self.config).map_err(internal)?;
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
        let path = self.run.join("val.csv");
        let new = !path.exists();
        let mut f = fs::OpenOptions::new().create(true).append(true).open(&path).with_context(|| format!("opening {}", path.display()))?;
        if new {
            writeln!(f, "step,sequence,abs_rel,rmse,a1,t_err_pct,r_err_deg_per_100m,ate_rmse_m,cv_t_err_pct").context("writing val.csv")?;
        }
        for m in &ms {
            writeln!(
                f,
                "{},{},{},{},{},{},{},{},{}",
                self.step, m.sequence, m.abs_rel, m.rmse, m.a1, m.t_err_pct, m.r_err_deg_per_100m, m.ate_rmse_m, m.cv_t_err_pct
            )
            .context("writing val.csv")?;
        }
        drop(f);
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
        let json = serde_json::to_string_pretty(&summary).map_err(internal)?;
        write_atomic(&self.run.join("summary.json"), json.as_bytes())?;
        Ok(summary)
    }

    /// `losses.png` from `losses.csv` and `val.png` from `val.csv`.
    pub fn write_plots(&self) -> anyhow::Result<()> {
        let text = fs::read_to_string(self.run.join("losses.csv"))?;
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
            plot::plot_curves(&self.run.join("losses.png"), &curves)?;
        }
        if let Ok(text) = fs::read_to_string(self.run.join("val.csv")) {
            let mut curves = Vec::new();
            let names = ["abs_rel", "rmse", "a1", "t_err_pct", "r_err_deg_per_100m", "ate_rmse_m"];
            for (k, n) in names.iter().enumerate() {
                for (seq, _) in &self.val {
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
                plot::plot_curves(&self.run.join("val.png"), &curves)?;
            }
        }
        Ok(())
    }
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
    let header = format!("step,{}", TERMS.join(","));
    let (first, rest) = text.split_once('\n').unwrap_or((text.as_str(), ""));
    if first == header || !header.starts_with(&format!("{first},")) {
        return Ok(());
    }
    write_atomic(path, format!("{header}\n{rest}").as_bytes())
}

/// Loads the networks of a run (for export and checks): `(config, nets)` on `device`.
pub fn load_run(run: &Path, device: &Device) -> CliResult<(TrainConfig, Nets)> {
    let p = run.join("config.json");
    let text = fs::read_to_string(&p).map_err(|e| CliError::input(&p, format!("cannot read ({e}); is this a run directory?")))?;
    let config: TrainConfig = serde_json::from_str(&text).map_err(|e| CliError::input(&p, e))?;
    let spec = config.spec.to_spec().map_err(|e| CliError::input(&p, e))?;
    let ckpt = run.join("checkpoint.bin");
    let bytes = fs::read(&ckpt).map_err(|e| CliError::input(&ckpt, format!("cannot read: {e}")))?;
    let (_, model, _) = checkpoint::parse(&bytes).map_err(|e| CliError::input(&ckpt, e))?;
    let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(model)).map_err(|e| CliError::input(&ckpt, e))?;
    let depth = DepthNet::new(&spec, device).with_coarse_heads(config.loss.coarse_depth_levels, &config.init, device);
    let nets = Nets { depth, pose: PoseNet::new(&spec, device) };
    let nets = nets.try_load_record(record).map_err(|e| CliError::input(&ckpt, e))?;
    Ok((config, nets))
}

/// `dpvo train`.
pub fn run(args: &TrainArgs) -> CliResult {
    let preset = Preset::from_name(&args.preset)
        .ok_or_else(|| CliError::usage(format!("--preset {:?}: expected paper, edge or tiny", args.preset)))?;
    let spec = NetSpec::preset(preset);
    if !args.data.is_dir() {
        return Err(CliError::input(&args.data, "no such dataset directory"));
    }
    // Absolute, so that `dpvo export` finds the calibration from any directory.
    let data = std::fs::canonicalize(&args.data).map_err(|e| CliError::input(&args.data, e))?;
    let mut config = TrainConfig::new(&spec, data.clone(), args.sequences.clone());
    if let Some(path) = &args.config {
        config = apply_config_file(config, path)?;
        config.data = data.clone();
        config.sequences = args.sequences.clone();
    }
    if !args.val_sequences.is_empty() || args.config.is_none() {
        config.val_sequences = args.val_sequences.clone();
    }
    if let Some(b) = args.batch {
        config.batch = b;
    }
    if let Some(lr) = args.lr {
        if !(lr.is_finite() && lr > 0.0) {
            return Err(CliError::usage(format!("--lr {lr}: must be positive")));
        }
        config.lr = lr;
    }
    if let Some(s) = args.seed {
        config.seed = s;
    }
    if let Some(n) = args.checkpoint_every {
        config.checkpoint_every = n;
    }
    if let Some(n) = args.val_every {
        config.val_every = n;
    }
    if let Some(a) = &args.ablation {
        config.apply_ablation(a).map_err(CliError::usage)?;
    }
    config.device = args.device.clone();
    let device = make_device(&args.device)?;
    let resume = match &args.continue_from {
        Some(src) => {
            let data =
                continuation::Data { root: data.clone(), sequences: args.sequences.clone(), val_sequences: args.val_sequences.clone() };
            continuation::prepare(src, &args.out, args.config.as_deref(), &data)?;
            eprintln!("dpvo train: {} continues {} from its last checkpoint", args.out.display(), src.display());
            true
        }
        None => args.resume,
    };
    let mut trainer = Trainer::open(config, &args.out, resume, device)?;
    let stop = match (args.steps, args.minutes) {
        (_, Some(m)) if !(m.is_finite() && m > 0.0) => return Err(CliError::usage(format!("--minutes {m}: must be positive"))),
        (_, Some(m)) => StopRule::Seconds(m * 60.0),
        (Some(n), None) => StopRule::Steps(n),
        (None, None) => StopRule::Steps(1000),
    };
    eprintln!(
        "dpvo train: {} snippets from {:?}, batch {}, lr {} (this step), {}x{} ({}), starting at step {}",
        trainer.data.len(),
        trainer.config.sequences,
        trainer.config.batch,
        trainer.config.lr_at(trainer.step),
        trainer.spec().width,
        trainer.spec().height,
        trainer.config.spec.preset,
        trainer.step
    );
    let s = trainer.run(stop, true, true)?;
    let losses = match (s.steps_this_run, s.first_losses.first(), s.last_losses.first()) {
        (1.., Some(a), Some(b)) => format!("; loss {:.4} → {:.4}", a.1, b.1),
        _ => String::new(),
    };
    eprintln!("dpvo train: {} steps ({} now) in {:.0} s, {:.3} steps/s{losses}", s.steps, s.steps_this_run, s.train_seconds, s.steps_per_s);
    for m in &s.validation {
        eprintln!(
            "dpvo train: val {}: AbsRel {:.3}, t_err {:.2}% (constant velocity {:.2}%), r_err {:.2}°/100m",
            m.sequence, m.abs_rel, m.t_err_pct, m.cv_t_err_pct, m.r_err_deg_per_100m
        );
    }
    if let Some(b) = &s.best {
        eprintln!(
            "dpvo train: best validation at step {} (mean {} {:.3}): {}",
            b.step,
            b.metric,
            b.score,
            best::best_dir(&args.out).display()
        );
    }
    Ok(())
}
