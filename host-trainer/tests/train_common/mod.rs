//! Helpers shared by the `train_*` tests: a small network spec and tiny
//! synthetic KITTI-layout sequences.
#![allow(dead_code)]

use std::path::Path;

use dpvo_core::spec::Preset;
use dpvo_core::NetSpec;
use dpvo_trainer::cli_error::CliResult;
use dpvo_trainer::datasets::{write_sequence, SceneKind, SynthConfig};
use dpvo_trainer::learn::train::TrainConfig;

/// A small spec (widths 4–8, 64×32 input) for fast tests.
pub fn small_spec() -> NetSpec {
    let mut s = NetSpec::preset(Preset::Tiny).with_size(64, 32);
    s.preset = Preset::Custom;
    s.enc_widths = [4, 4, 8, 8, 8];
    s.dec_widths = [4, 4, 4, 8, 8];
    s.pose_widths = [4, 4, 8, 8, 8];
    s.pose_dec_widths = [4, 4, 4, 8, 8];
    s
}

/// Writes a synthetic sequence of `frames` 64×32 frames as `root/sequences/name`.
pub fn synth(root: &Path, name: &str, scene: SceneKind, frames: usize, seed: u64) {
    let cfg = SynthConfig { scene, frames, seed, width: 64, height: 32, movers: 0, abrupt: false };
    write_sequence(&cfg, root, name, false).expect("synthetic sequence");
}

/// Trains [`small_spec`] for 2 steps (batch 2) on sequence `00` under `root`
/// into run directory `run`: the trained-run fixture of the export, ONNX and
/// check tests.
pub fn train_two_steps(root: &Path, run: &Path, seed: u64, lr: f64) {
    use burn::tensor::Device;
    use dpvo_trainer::learn::train::{StopRule, Trainer};
    let mut c = TrainConfig::new(&small_spec(), root.to_path_buf(), vec!["00".into()]);
    c.batch = 2;
    c.lr = lr;
    c.checkpoint_every = 0;
    c.val_every = 0;
    c.seed = seed;
    let mut t = Trainer::open(c, run, false, Device::flex().autodiff()).expect("open run");
    t.run(StopRule::Steps(2), false, false).expect("train 2 steps");
}

/// The trained-run fixture of the export, ONNX and check tests: a fresh
/// `CARGO_TARGET_TMPDIR/name` holding an urban sequence `00` of `frames`
/// frames under `data/` and a 2-step run in `run/`. Returns `(dir, root, run)`.
pub fn two_step_fixture(name: &str, frames: usize) -> (std::path::PathBuf, std::path::PathBuf, std::path::PathBuf) {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    let root = dir.join("data");
    synth(&root, "00", SceneKind::Urban, frames, 5);
    let run = dir.join("run");
    train_two_steps(&root, &run, 1, 2e-3);
    (dir, root, run)
}

/// Copies the project's golden trained run (`tests/fixtures/trained-3-steps`:
/// [`small_spec`] after 3 steps, written by `cargo run -p dpvo-tests
/// --example trained_fixture`) into `run`, its `data` pointed at `root`, as
/// `dpvo train --continue-from` starts a run.
///
/// A run trained in the test would be a different network on each CPU
/// (Burn's kernels round sums by the CPU's SIMD width, and Adam's first steps
/// turn that into lr-sized weight changes), so figures judged against bounds
/// are measured on these fixed weights.
pub fn golden_run(root: &Path, run: &Path) {
    let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/trained-3-steps");
    dpvo_trainer::learn::train::continuation::prepare(&golden, run, on_data(root)).expect("golden run copied");
}

/// Continuation settings that train on sequence 00 of `root` and change
/// nothing else.
pub fn on_data(root: &Path) -> impl FnOnce(TrainConfig) -> CliResult<TrainConfig> {
    let root = root.to_path_buf();
    move |c| Ok(TrainConfig { data: root, sequences: vec!["00".into()], ..c })
}
