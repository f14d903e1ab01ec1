//! `dpvo bench-train --threads T [--steps N] [--batch B] [--reference-ops] [--json]`: one
//! training step of `dpvo train` timed by phase, the counterpart of
//! `bench/train_step_torch.py` (bench/README.md, "Training step").
//!
//! # What runs
//! The networks of the preset, built as `dpvo train` builds them from the
//! shipped stage-1 recipe (`models/tiny.recipe.json` with `--ablation
//! no-geometry`: no residual field, geometry weight 0), and the step of
//! [`Trainer::train_step`](crate::learn::train::Trainer::train_step):
//! [`compute_losses`], backward, Adam. The batch is `B` snippets of uniform
//! random frames in `[0, 1]` with the `kitti_like` camera; speed does not
//! depend on the values.
//!
//! # Phases (medians over `--steps` after one warm-up step)
//! Each step first runs DepthNet's forward alone (`depth_forward_ms`, the
//! `3·B` frames in one call) and PoseNet's alone (`pose_forward_ms`, the
//! `3·B` stacked snippets in one call), then the real step:
//! `loss_forward_ms` (everything [`compute_losses`] does), `backward_ms`,
//! `optimizer_ms`. `warps_losses_ms` is `loss_forward_ms` minus the two
//! forwards; `step_ms` is loss forward + backward + optimizer. The Python
//! script times the same phases the same way.
//!
//! Threads: the steps run inside a rayon pool of `--threads` workers, which
//! Burn's Flex backend and its `gemm` use. `--reference-ops` times the step
//! with the Burn operations that [`crate::learn::flex_ops`] replaces.
//!
//! Exit codes: 2 for a bad preset, `--threads` outside 1..=16, `--steps 0`
//! or `--batch 0`; 1 for an internal failure.

use std::path::PathBuf;
use std::time::Instant;

use burn::optim::GradientsParams;
use burn::tensor::{Device, Distribution, Tensor};
use dpvo_core::{NetSpec, Preset};
use serde_json::json;

use super::median;
use crate::cli_error::{CliError, CliResult};
use crate::datasets::IndexIntrinsics;
use crate::learn::flex_ops::with_reference_ops;
use crate::learn::train::config::TrainConfig;
use crate::learn::train::data::Batch;
use crate::learn::train::{adam, compute_losses, make_device, Nets};
use crate::learn::warp::{BatchCamera, Camera};

/// `dpvo bench-train` arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct TrainBenchArgs {
    /// Network preset: tiny, edge or paper.
    #[arg(long, default_value = "tiny")]
    pub preset: String,
    /// Worker threads of the rayon pool the steps run in (1 to 16).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Timed steps (median), after one warm-up step.
    #[arg(long, default_value_t = 10)]
    pub steps: usize,
    /// Snippets per batch (`dpvo train`'s default is 4).
    #[arg(long, default_value_t = 4)]
    pub batch: usize,
    /// Run the Burn operations that `flex_ops` replaces (the step before its
    /// kernels), to time both in one sitting.
    #[arg(long)]
    pub reference_ops: bool,
    /// Print the figures as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Median milliseconds of each phase of one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepTimes {
    /// DepthNet forward on the `3·B` frames.
    pub depth_forward_ms: f64,
    /// PoseNet forward on the `3·B` stacked snippets.
    pub pose_forward_ms: f64,
    /// [`compute_losses`]: both forwards, warps and every loss term.
    pub loss_forward_ms: f64,
    /// `total.backward()`.
    pub backward_ms: f64,
    /// Gradients to parameters and the Adam step.
    pub optimizer_ms: f64,
    /// Loss forward + backward + optimizer.
    pub step_ms: f64,
}

impl StepTimes {
    /// `loss_forward_ms` less the two network forwards.
    pub fn warps_losses_ms(&self) -> f64 {
        self.loss_forward_ms - self.depth_forward_ms - self.pose_forward_ms
    }
}

/// The stage-1 recipe's config at `spec`: the default config, no residual
/// field, the `no-geometry` ablation.
pub fn recipe_config(spec: NetSpec) -> TrainConfig {
    let mut config = TrainConfig::new(&NetSpec { residual_field: false, ..spec }, PathBuf::new(), Vec::new());
    config.apply_ablation("no-geometry").expect("a known ablation");
    config
}

/// `b` snippets of uniform random frames at `spec`'s size, `kitti_like` camera.
pub fn random_batch(spec: &NetSpec, b: usize, device: &Device) -> Batch {
    let (w, h) = (spec.width as usize, spec.height as usize);
    let frame = || Tensor::<4>::random([b, 3, h, w], Distribution::Uniform(0.0, 1.0), device);
    let (prev, target, next) = (frame(), frame(), frame());
    let camera = Camera::from_index_intrinsics(&IndexIntrinsics::kitti_like(w as u32, h as u32));
    let cameras = vec![camera; b];
    Batch {
        prev_in: prev.clone(),
        target_in: target.clone(),
        next_in: next.clone(),
        prev,
        target,
        next,
        cam: BatchCamera::new(&cameras, device),
        cameras,
        turns: None,
    }
}

fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// Times `steps` steps (after one warm-up) of `config` on one random batch.
pub fn time_steps(config: &TrainConfig, spec: &NetSpec, batch_size: usize, steps: usize, device: &Device) -> StepTimes {
    let mut nets = Nets::init(config, spec, device);
    let mut optim = adam(config);
    let batch = random_batch(spec, batch_size, device);
    let frames = Tensor::cat(vec![batch.prev_in.clone(), batch.target_in.clone(), batch.next_in.clone()], 0);
    let (p, t, n) = (batch.prev_in.clone(), batch.target_in.clone(), batch.next_in.clone());
    let stacked = [
        Tensor::cat(vec![p.clone(), n.clone(), p.clone()], 0),
        Tensor::cat(vec![t.clone(), p, n.clone()], 0),
        Tensor::cat(vec![n, t.clone(), t], 0),
    ];
    let mut phases: [Vec<f64>; 6] = Default::default();
    for it in 0..=steps {
        let t0 = Instant::now();
        let depth = nets.depth.forward_images_all_levels(frames.clone());
        depth[0].clone().into_data();
        let depth_ms = ms_since(t0);
        let t0 = Instant::now();
        let [a, b, c] = stacked.clone();
        nets.pose.forward_images(a, b, c, true).rotation.into_data();
        let pose_ms = ms_since(t0);
        let t0 = Instant::now();
        let terms = compute_losses(&nets, &batch, &config.loss);
        terms.total.clone().into_data();
        let loss_ms = ms_since(t0);
        let t0 = Instant::now();
        let grads = terms.total.backward();
        let backward_ms = ms_since(t0);
        let t0 = Instant::now();
        let grads = GradientsParams::from_grads(grads, &nets);
        nets = optim.step(config.lr, nets, grads);
        nets.pose.head.weight.val().into_data();
        let optim_ms = ms_since(t0);
        if it > 0 {
            for (v, x) in phases.iter_mut().zip([depth_ms, pose_ms, loss_ms, backward_ms, optim_ms, loss_ms + backward_ms + optim_ms]) {
                v.push(x);
            }
        }
    }
    let [d, p, l, b, o, s] = phases.map(|mut v| median(&mut v));
    StepTimes { depth_forward_ms: d, pose_forward_ms: p, loss_forward_ms: l, backward_ms: b, optimizer_ms: o, step_ms: s }
}

/// Runs `dpvo bench-train`.
pub fn run(args: &TrainBenchArgs) -> CliResult {
    let preset = Preset::from_name(&args.preset)
        .ok_or_else(|| CliError::usage(format!("--preset {:?}: expected paper, edge or tiny", args.preset)))?;
    if !(1..=16).contains(&args.threads) {
        return Err(CliError::usage(format!("--threads {}: must be 1 to 16", args.threads)));
    }
    if args.steps == 0 || args.batch == 0 {
        return Err(CliError::usage("--steps and --batch must be at least 1"));
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads)
        .build()
        .map_err(|e| CliError::Internal(anyhow::anyhow!("rayon pool: {e}")))?;
    let spec = NetSpec::preset(preset);
    let config = recipe_config(spec);
    let spec = config.net_spec().map_err(CliError::usage)?;
    let device = make_device("flex")?;
    let time = || time_steps(&config, &spec, args.batch, args.steps, &device);
    let t = pool.install(|| if args.reference_ops { with_reference_ops(time) } else { time() });
    let out = json!({
        "engine": if args.reference_ops { "dpvo, reference ops" } else { "dpvo" },
        "preset": args.preset,
        "threads": args.threads,
        "batch": args.batch,
        "steps": args.steps,
        "step_ms": t.step_ms,
        "steps_per_s": 1e3 / t.step_ms,
        "depth_forward_ms": t.depth_forward_ms,
        "pose_forward_ms": t.pose_forward_ms,
        "warps_losses_ms": t.warps_losses_ms(),
        "loss_forward_ms": t.loss_forward_ms,
        "backward_ms": t.backward_ms,
        "optimizer_ms": t.optimizer_ms,
    });
    if args.json {
        println!("{out}");
    } else if let Some(map) = out.as_object() {
        for (k, v) in map {
            println!("{k:>18}: {v}");
        }
    }
    Ok(())
}
