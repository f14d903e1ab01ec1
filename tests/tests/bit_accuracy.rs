//! The bit-accuracy suite: a randomly initialised and a briefly trained small
//! network through all four paths — Burn (f32), tract (f32, from the ONNX
//! export), the core's reference kernels and its optimized kernels (f16) — on
//! small synthetic frames.
//!
//! - End to end, every bound of DESIGN.md §5 holds (`dpvo check`'s library
//!   call) and the optimized kernels are bit-identical to the reference.
//! - Per layer, every op's output of the core stays within
//!   [`LAYER_BOUND`] of the same op in tract (error over the layer's largest
//!   magnitude), and every op of both programs is compared.
//! - A flash image with one flipped byte, or cut short, is refused by the core.
//!
//! Double export and "the image's tensors are the folded Burn weights rounded
//! to f16" are checked in `host-trainer/tests/export.rs`.

use std::path::{Path, PathBuf};

use burn::tensor::Device;
use dpvo_core::graph::{Net, Program};
use dpvo_core::FlashImage;
use dpvo_tests::small_spec;
use dpvo_trainer::check::{check, CheckOptions};
use dpvo_trainer::data::synth::{write_sequence, SceneKind, SynthConfig};
use dpvo_trainer::export::{export_run, ExportOptions};
use dpvo_trainer::train::{StopRule, TrainConfig, Trainer};

/// Per-layer bound: `max |core − f32| / max |f32|` of each op's output. The
/// end-to-end depth bound is 2 % (max) and a trained `tiny` model's worst
/// layer measured 2.7e-3 (`dpvo check`); f16 storage alone is 4.9e-4 per value.
const LAYER_BOUND: f64 = 1e-2;

/// A 64×32 synthetic sequence `00` under `root` and a run of `steps` training
/// steps (0: the random initialisation) in `run`, exported to `run/model.dpvo`.
fn run_and_image(root: &Path, run: &Path, steps: u64, seed: u64) -> PathBuf {
    if !root.join("sequences/00").is_dir() {
        let cfg = SynthConfig { scene: SceneKind::Urban, frames: 6, seed: 11, width: 64, height: 32, movers: 0, abrupt: false };
        write_sequence(&cfg, root, "00", false).expect("synthetic sequence");
    }
    let mut c = TrainConfig::new(&small_spec(), root.to_path_buf(), vec!["00".into()]);
    c.batch = 2;
    c.checkpoint_every = 0;
    c.val_every = 0;
    c.seed = seed;
    // One thread: rayon's float reductions split by timing, so on more
    // threads the trained network (and its check figures) changes from run to run.
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("thread pool");
    pool.install(|| {
        let mut t = Trainer::open(c, run, false, Device::flex().autodiff()).expect("open run");
        t.run(StopRule::Steps(steps), false, false).expect("train");
        t.save_checkpoint().expect("checkpoint");
    });
    let image = run.join("model.dpvo");
    export_run(run, &image, &ExportOptions::default()).expect("export");
    image
}

fn four_paths(steps: u64, seed: u64) {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("data");
    let run = dir.path().join("run");
    let image = run_and_image(&root, &run, steps, seed);
    let opts = CheckOptions { flash: image, run, data: root, sequence: "00".into(), frames: 5 };
    let outcome = check(&opts).expect("check runs");
    let text = outcome.text(&opts.flash, &opts.run);
    eprintln!("{text}");
    assert!(outcome.broken_bounds().is_empty(), "{steps} steps: {:?}\n{text}", outcome.broken_bounds());
    assert!(outcome.report.opt_vs_ref_bit_exact, "{text}");
    let layers = &outcome.details.layers;
    let ops = |net| Program::build(&small_spec(), net).unwrap().ops.len();
    assert_eq!(layers.len(), ops(Net::Depth) + ops(Net::Pose), "every op of both programs is compared");
    for l in layers {
        assert!(l.max_abs > 0.0, "{} {}: an all-zero layer compares nothing\n{text}", l.net, l.layer);
        assert!(
            l.norm_err_max <= LAYER_BOUND,
            "{steps} steps: {} {} error {:.3e} > {LAYER_BOUND:e}\n{text}",
            l.net,
            l.layer,
            l.norm_err_max
        );
    }
}

#[test]
fn a_random_network_holds_every_bound_end_to_end_and_per_layer() {
    four_paths(0, 3);
}

#[test]
fn a_briefly_trained_network_holds_every_bound_end_to_end_and_per_layer() {
    four_paths(3, 4);
}

/// Whether the core accepts `bytes`, read from a 2-byte aligned copy (it
/// reads f16 in place and refuses misaligned images).
fn core_accepts(bytes: &[u8]) -> bool {
    let mut buf = vec![0u8; bytes.len() + 1];
    let off = buf.as_ptr() as usize % 2;
    buf[off..off + bytes.len()].copy_from_slice(bytes);
    FlashImage::new_checked(&buf[off..off + bytes.len()]).is_ok()
}

#[test]
fn a_corrupted_or_truncated_image_is_refused_by_the_core() {
    let dir = tempfile::tempdir().unwrap();
    let image = run_and_image(&dir.path().join("data"), &dir.path().join("run"), 0, 5);
    let bytes = std::fs::read(&image).unwrap();
    assert!(core_accepts(&bytes), "the intact image is accepted");
    for pos in [7, 170, bytes.len() / 2, bytes.len() - 1] {
        let mut bad = bytes.clone();
        bad[pos] ^= 0x10;
        assert!(!core_accepts(&bad), "a flipped bit at byte {pos} is accepted");
    }
    assert!(!core_accepts(&bytes[..bytes.len() - 2]), "a truncated image is accepted");
}
