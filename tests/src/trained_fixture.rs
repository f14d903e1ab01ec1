//! The bit-accuracy suite's runs: a small network trained on a tiny synthetic
//! sequence, and the committed golden run of it.
//!
//! Why a committed run: a trained network depends on the machine that trained
//! it. Burn's CPU kernels pick their SIMD width and blocking from the CPU, so
//! float sums round differently, and Adam's first steps move each weight by
//! about the learning rate whatever the gradient's size. A near-zero gradient
//! that changes sign therefore changes the weight by ±lr. Three steps at lr
//! 1e-3 trained a network on CI whose median translation was a quarter of this
//! machine's, and its f16 translation error broke the bound while this
//! machine's held it by 3×. The golden run is trained once
//! (`cargo run -p dpvo-tests --example trained_fixture`), so every machine
//! exports and checks the same weights; Burn's f32 forward pass then differs
//! between machines only by f32 rounding.

use std::fs;
use std::path::{Path, PathBuf};

use burn::tensor::Device;
use dpvo_trainer::datasets::synth::{write_sequence, SceneKind, SynthConfig};
use dpvo_trainer::learn::train::continuation;
use dpvo_trainer::learn::train::{StopRule, TrainConfig, Trainer};

use crate::small_spec;

/// Training steps of the golden run.
pub const GOLDEN_STEPS: u64 = 3;
/// Training seed of the golden run.
pub const GOLDEN_SEED: u64 = 4;

/// The files of a run that `dpvo export` and `dpvo check` read.
const RUN_FILES: [&str; 2] = ["config.json", "checkpoint.bin"];

/// The committed golden run (`tests/fixtures/trained-3-steps`).
pub fn golden_run_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/trained-3-steps")
}

/// Writes the suite's sequence `00` under `root` unless it is there: urban,
/// 6 frames, 64×32, no movers, synthesis seed 11.
pub fn fixture_sequence(root: &Path) {
    if root.join("sequences/00").is_dir() {
        return;
    }
    let cfg = SynthConfig { scene: SceneKind::Urban, frames: 6, seed: 11, width: 64, height: 32, movers: 0, abrupt: false };
    write_sequence(&cfg, root, "00", false).expect("synthetic sequence");
}

/// Trains [`small_spec`] on [`fixture_sequence`]`(root)` for `steps` steps
/// (0: the random initialisation, which is the same on every machine), batch
/// 2, with training seed `seed`, and saves its checkpoint in `run`.
///
/// One thread: on more, rayon's float reductions split by timing, so the
/// network would change from run to run on the same machine too.
pub fn train_small_run(root: &Path, run: &Path, steps: u64, seed: u64) {
    fixture_sequence(root);
    let mut c = TrainConfig::new(&small_spec(), root.to_path_buf(), vec!["00".into()]);
    c.batch = 2;
    c.checkpoint_every = 0;
    c.val_every = 0;
    c.seed = seed;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("thread pool");
    pool.install(|| {
        let mut t = Trainer::open(c, run, false, Device::flex().autodiff()).expect("open run");
        t.run(StopRule::Steps(steps), false, false).expect("train");
        t.save_checkpoint().expect("checkpoint");
    });
}

/// Copies the golden run into `run` with its `data` pointed at `root`
/// (where [`fixture_sequence`] is written), as `dpvo train --continue-from`
/// starts a run: the export reads the run's calibration from there.
pub fn install_golden_run(root: &Path, run: &Path) {
    fixture_sequence(root);
    let on_root = |c| Ok(TrainConfig { data: root.to_path_buf(), sequences: vec!["00".into()], val_sequences: Vec::new(), ..c });
    continuation::prepare(&golden_run_dir(), run, on_root).expect("golden run copied");
}

/// Trains the golden run afresh and writes its files into `dir` (the
/// example `trained_fixture`).
pub fn write_golden_run(dir: &Path) {
    let tmp = tempfile::tempdir().expect("temporary directory");
    let run = tmp.path().join("run");
    train_small_run(&tmp.path().join("data"), &run, GOLDEN_STEPS, GOLDEN_SEED);
    fs::create_dir_all(dir).expect("fixture directory");
    for name in RUN_FILES {
        fs::copy(run.join(name), dir.join(name)).unwrap_or_else(|e| panic!("{}: {e}", dir.join(name).display()));
    }
}
