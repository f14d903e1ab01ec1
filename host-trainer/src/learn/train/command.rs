//! The `dpvo train` command: its flags, the config they make (defaults, then
//! `--config FILE`, then the flags), the device, and the run (new, `--resume`
//! or `--continue-from`), with a summary on stderr.

use std::path::{Path, PathBuf};

use burn::tensor::Device;
use dpvo_core::spec::Preset;
use dpvo_core::NetSpec;

use super::config::{apply_config_file, TrainConfig};
use super::{best, continuation, read_run_config, StopRule, Trainer};
use crate::cli_error::{CliError, CliResult};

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
    /// Network preset of a new run: paper, edge or tiny (default tiny). A
    /// resumed or continued run keeps its networks; naming another preset
    /// there is refused.
    #[arg(long)]
    pub preset: Option<String>,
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
    /// Continue the run in --out from its last checkpoint with its own
    /// config. Flags and --config keys may repeat the run's settings; one
    /// that would change them is refused (exit 2): use --continue-from.
    #[arg(long)]
    pub resume: bool,
    /// Start --out as a copy of run RUN at its last checkpoint (weights,
    /// Adam's state, step, logs) and continue it there, with --config's keys
    /// and then the flags (--seed, --lr, --batch, ...) laid over RUN's config
    /// and --data, --sequences and --val-sequences replacing RUN's: a second
    /// training stage, e.g. PoseNet alone. RUN is not modified. RUN may be a
    /// run's best/ (its logs are then the run's up to the best step).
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
    /// Keep every checkpoint as RUN/checkpoints/step-NNNNNN.bin, not only
    /// the latest (about 13 MB each at `tiny`), so that `dpvo average` can
    /// average the weights of the last ones.
    #[arg(long)]
    pub keep_checkpoints: bool,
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

/// `dpvo train`.
pub fn run(args: &TrainArgs) -> CliResult {
    let preset_name = args.preset.as_deref().unwrap_or("tiny");
    let preset =
        Preset::from_name(preset_name).ok_or_else(|| CliError::usage(format!("--preset {preset_name:?}: expected paper, edge or tiny")))?;
    if !args.data.is_dir() {
        return Err(CliError::input(&args.data, "no such dataset directory"));
    }
    // Absolute, so that `dpvo export` finds the calibration from any directory.
    let data = std::fs::canonicalize(&args.data).map_err(|e| CliError::input(&args.data, e))?;
    // Like the settings below, checked before anything is written.
    let stop = match (args.steps, args.minutes) {
        (_, Some(m)) if !(m.is_finite() && m > 0.0 && m <= 1e6) => {
            return Err(CliError::usage(format!("--minutes {m}: must be positive (at most 1e6)")))
        }
        (_, Some(m)) => StopRule::Seconds(m * 60.0),
        (Some(n), None) => StopRule::Steps(n),
        (None, None) => StopRule::Steps(1000),
    };
    let device = make_device(&args.device)?;
    // `resume`: the run in --out, whose own config Trainer::open reads.
    let (config, resume) = match (&args.continue_from, args.resume) {
        (Some(src), _) => {
            let config = continuation::prepare(src, &args.out, |base| {
                keeps_networks(args, preset, &base, src)?;
                settings(base, args, &data)
            })?;
            eprintln!("dpvo train: {} continues {} from its last checkpoint", args.out.display(), src.display());
            (config, true)
        }
        (None, true) => {
            let (stored, _) = read_run_config(&args.out)?;
            keeps_networks(args, preset, &stored, &args.out)?;
            let asked = settings(stored.clone(), args, &data)?;
            let changed = changed_keys(&stored, &asked);
            if !changed.is_empty() {
                return Err(CliError::usage(format!(
                    "--resume keeps {}'s config, and the command line changes {}; start a new stage with --continue-from {} --out NEW",
                    args.out.display(),
                    changed.join(", "),
                    args.out.display()
                )));
            }
            (stored, true)
        }
        (None, false) => {
            let mut config = settings(TrainConfig::new(&NetSpec::preset(preset), data.clone(), Vec::new()), args, &data)?;
            config.device = args.device.clone();
            (config, false)
        }
    };
    let mut trainer = Trainer::open(config, &args.out, resume, device)?;
    eprintln!(
        "dpvo train: {} snippets from {:?}, batch {}, lr {} (this step), {}x{} ({}), starting at step {}",
        trainer.data.len(),
        trainer.config.sequences,
        trainer.config.batch,
        trainer.config.lr_at(trainer.step),
        trainer.spec().width,
        trainer.spec().height,
        trainer.config.spec.preset.name(),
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

/// `base` with the command line's settings laid over it: `--config`'s keys,
/// then `--data` and `--sequences` (and `--val-sequences` when given), then
/// the flags; validated. A new run's `base` is the defaults, a continuation's
/// its source run's config, and a resume checks that the result is its own.
fn settings(base: TrainConfig, args: &TrainArgs, data: &Path) -> CliResult<TrainConfig> {
    let mut config = match &args.config {
        Some(path) => apply_config_file(base, path)?,
        None => base,
    };
    config.data = data.to_path_buf();
    config.sequences = args.sequences.clone();
    if !args.val_sequences.is_empty() {
        config.val_sequences = args.val_sequences.clone();
    }
    if let Some(b) = args.batch {
        config.batch = b;
    }
    if let Some(lr) = args.lr {
        config.lr = lr;
    }
    if let Some(s) = args.seed {
        config.seed = s;
    }
    if let Some(n) = args.checkpoint_every {
        config.checkpoint_every = n;
    }
    if args.keep_checkpoints {
        config.keep_checkpoints = true;
    }
    if let Some(n) = args.val_every {
        config.val_every = n;
    }
    if let Some(a) = &args.ablation {
        config.apply_ablation(a).map_err(CliError::usage)?;
    }
    config.validate().map_err(CliError::usage)?;
    Ok(config)
}

/// Refuses a `--preset` other than the networks of `run` (whose config is
/// `config`): a resumed or continued run loads its checkpoint's weights.
fn keeps_networks(args: &TrainArgs, preset: Preset, config: &TrainConfig, run: &Path) -> CliResult {
    match &args.preset {
        Some(name) if preset != config.spec.preset => Err(CliError::usage(format!(
            "--preset {name}: {} holds {} networks, which a resumed or continued run keeps",
            run.display(),
            config.spec.preset.name()
        ))),
        _ => Ok(()),
    }
}

/// The dotted keys whose values differ between two configs, with both
/// values (`seed 1 → 2`).
fn changed_keys(a: &TrainConfig, b: &TrainConfig) -> Vec<String> {
    fn walk(a: &serde_json::Value, b: &serde_json::Value, prefix: &str, out: &mut Vec<String>) {
        match (a, b) {
            (serde_json::Value::Object(x), serde_json::Value::Object(y)) => {
                for (k, v) in x {
                    walk(v, y.get(k).unwrap_or(&serde_json::Value::Null), &format!("{prefix}{k}."), out);
                }
            }
            _ if a != b => out.push(format!("{} {a} → {b}", prefix.trim_end_matches('.'))),
            _ => {}
        }
    }
    let mut out = Vec::new();
    // Through the text form, so that an f32 reads as written (0.01, not 0.009999999776482582).
    let value = |c: &TrainConfig| serde_json::to_string(c).and_then(|t| serde_json::from_str(&t)).unwrap_or(serde_json::Value::Null);
    walk(&value(a), &value(b), "", &mut out);
    out
}
