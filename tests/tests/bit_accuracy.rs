//! The bit-accuracy suite: a randomly initialised and a briefly trained small
//! network (the committed golden run, the same weights on every machine:
//! [`dpvo_tests::trained_fixture`]) through all four paths — Burn (f32),
//! tract (f32, from the ONNX export), the core's reference kernels and its
//! optimized kernels (f16) — on small synthetic frames.
//!
//! - End to end, every bound of docs/design.md §5 holds (`dpvo check`'s library
//!   call) and the optimized kernels are bit-identical to the reference.
//! - Per layer, every op's output of the core stays within
//!   [`LAYER_BOUND`] of the same op in tract (error over the layer's largest
//!   magnitude), and every op of both programs is compared.
//! - A flash image with one flipped byte, or cut short, is refused by the core.
//!
//! Double export and "the image's tensors are the folded Burn weights rounded
//! to f16" are checked in `host-trainer/tests/export.rs`.

use std::path::{Path, PathBuf};

use dpvo_core::graph::{Net, Program};
use dpvo_core::FlashImage;
use dpvo_tests::small_spec;
use dpvo_tests::trained_fixture::{install_golden_run, train_small_run, GOLDEN_STEPS};
use dpvo_trainer::commands::check::{check, CheckOptions};
use dpvo_trainer::commands::export::{export_run, ExportOptions};

/// Per-layer bound: `max |core − f32| / max |f32|` of each op's output. The
/// end-to-end depth bound is 2 % (max) and a trained `tiny` model's worst
/// layer measured 2.7e-3 (`dpvo check`); f16 storage alone is 4.9e-4 per value.
const LAYER_BOUND: f64 = 1e-2;

/// Exports `run` (a run directory) to `run/model.dpvo`.
fn export(run: &Path) -> PathBuf {
    let image = run.join("model.dpvo");
    export_run(run, &image, &ExportOptions::default()).expect("export");
    image
}

/// The random initialisation with training seed `seed` in `run`, on the
/// suite's sequence under `root`, exported to `run/model.dpvo`.
fn random_run_image(root: &Path, run: &Path, seed: u64) -> PathBuf {
    train_small_run(root, run, 0, seed);
    export(run)
}

/// Checks `run`'s export against `run` on the suite's sequence under `root`.
fn four_paths(what: &str, root: &Path, run: &Path) {
    let image = export(run);
    let opts = CheckOptions { flash: image, run: run.to_path_buf(), data: root.to_path_buf(), sequence: "00".into(), frames: 5 };
    let outcome = check(&opts).expect("check runs");
    let text = outcome.text(&opts.flash, &opts.run);
    eprintln!("{text}");
    assert!(outcome.broken_bounds().is_empty(), "{what}: {:?}\n{text}", outcome.broken_bounds());
    assert!(outcome.report.opt_vs_ref_bit_exact, "{text}");
    let layers = &outcome.details.layers;
    let ops = |net| Program::build(&small_spec(), net).unwrap().ops.len();
    assert_eq!(layers.len(), ops(Net::Depth) + ops(Net::Pose), "every op of both programs is compared");
    for l in layers {
        assert!(l.max_abs > 0.0, "{} {}: an all-zero layer compares nothing\n{text}", l.net, l.layer);
        assert!(l.norm_err_max <= LAYER_BOUND, "{what}: {} {} error {:.3e} > {LAYER_BOUND:e}\n{text}", l.net, l.layer, l.norm_err_max);
    }
}

#[test]
fn a_random_network_holds_every_bound_end_to_end_and_per_layer() {
    let dir = tempfile::tempdir().unwrap();
    let (root, run) = (dir.path().join("data"), dir.path().join("run"));
    train_small_run(&root, &run, 0, 3);
    four_paths("random initialisation", &root, &run);
}

#[test]
fn a_briefly_trained_network_holds_every_bound_end_to_end_and_per_layer() {
    let dir = tempfile::tempdir().unwrap();
    let (root, run) = (dir.path().join("data"), dir.path().join("run"));
    install_golden_run(&root, &run);
    four_paths(&format!("golden run ({GOLDEN_STEPS} steps)"), &root, &run);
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
    let image = random_run_image(&dir.path().join("data"), &dir.path().join("run"), 5);
    let bytes = std::fs::read(&image).unwrap();
    assert!(core_accepts(&bytes), "the intact image is accepted");
    for pos in [7, 170, bytes.len() / 2, bytes.len() - 1] {
        let mut bad = bytes.clone();
        bad[pos] ^= 0x10;
        assert!(!core_accepts(&bad), "a flipped bit at byte {pos} is accepted");
    }
    assert!(!core_accepts(&bytes[..bytes.len() - 2]), "a truncated image is accepted");
}
