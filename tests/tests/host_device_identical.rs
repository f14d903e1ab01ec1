//! `dpvo run` (the host) and `dpvo-fw run` (the device) on the same flash image
//! and frames write the same `poses.txt` and the same depth PNGs, byte for
//! byte: both feed the core's `VoPipeline` with the core's resize, and encode
//! its outputs the same way. Checked on a synthetic RGB sequence rendered at a
//! size other than the network's (so the resize runs) and on real gray KITTI
//! frames of real size; with the host splitting its convolutions over
//! several threads; and with the image's mirror-average flag or its
//! photometric-refinement flag set; and with the device on the scalar
//! reference kernels.

use std::path::Path;

use dpvo_core::flash_image::{FLAG_POSE_MIRROR_AVERAGE, FLAG_POSE_PHOTOMETRIC_REFINE};
use dpvo_core::flash_writer::set_flags;

use dpvo_firmware_sim as fw;
use dpvo_tests::{arrange_kitti_gray, device_args, run_args, small_spec, tree, write_flash};
use dpvo_trainer::commands::run::run_sequence;
use dpvo_trainer::datasets::synth::{write_sequence, SceneKind, SynthConfig};

/// Runs `dpvo run`; returns the frames it reports.
fn host(flash: &Path, data: &Path, out: &Path, threads: usize) -> u64 {
    let args = run_args(flash, data, "00", out, threads);
    let r = run_sequence(&args).expect("dpvo run succeeds");
    r.json["frames"].as_u64().expect("frames")
}

fn device(flash: &Path, data: &Path, out: &Path, kernels: fw::KernelChoice) {
    fw::run(&device_args(flash, data, out, kernels)).expect("dpvo-fw run succeeds");
}

/// The files both sides must agree on: `poses.txt` and `depth/*.png`.
fn shared_outputs(out: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<_> = tree(out).into_iter().filter(|(p, _)| p == "poses.txt" || p.starts_with("depth/")).collect();
    files.sort();
    files
}

fn assert_identical(flash: &Path, data: &Path, frames: usize, host_threads: usize) {
    assert_identical_with(flash, data, frames, host_threads, fw::KernelChoice::Optimized);
}

/// [`assert_identical`] with the device running `kernels`.
fn assert_identical_with(flash: &Path, data: &Path, frames: usize, host_threads: usize, kernels: fw::KernelChoice) {
    let outs = tempfile::tempdir().unwrap();
    let (h, d) = (outs.path().join("host"), outs.path().join("device"));
    assert_eq!(host(flash, data, &h, host_threads), frames as u64);
    device(flash, data, &d, kernels);
    let (a, b) = (shared_outputs(&h), shared_outputs(&d));
    assert_eq!(a.len(), frames + 1, "poses.txt and one depth PNG per frame");
    assert_eq!(a.iter().map(|f| &f.0).collect::<Vec<_>>(), b.iter().map(|f| &f.0).collect::<Vec<_>>());
    for ((name, x), (_, y)) in a.iter().zip(&b) {
        assert!(x == y, "{name} differs between dpvo run and dpvo-fw");
    }
    let poses = String::from_utf8(a.iter().find(|f| f.0 == "poses.txt").unwrap().1.clone()).unwrap();
    assert_eq!(poses.lines().count(), frames);
}

#[test]
fn synthetic_rgb_sequence_resized_to_the_network() {
    let dir = tempfile::tempdir().unwrap();
    let spec = small_spec();
    let flash = write_flash(dir.path(), &spec, 11);
    let data = dir.path().join("data");
    let cfg = SynthConfig { scene: SceneKind::Urban, frames: 12, seed: 5, width: 96, height: 40, movers: 1, abrupt: false };
    write_sequence(&cfg, &data, "00", false).unwrap();
    assert_identical(&flash, &data, 12, 1);
    // The device on the scalar reference kernels (`dpvo-fw --kernels reference`) too.
    assert_identical_with(&flash, &data, 12, 1, fw::KernelChoice::Reference);
    // The host splitting every convolution over 3 threads changes no byte.
    assert_identical(&flash, &data, 12, 3);
    // So does the image's mirror-average flag, which both sides follow.
    let mut bytes = std::fs::read(&flash).unwrap();
    set_flags(&mut bytes, FLAG_POSE_MIRROR_AVERAGE).unwrap();
    let mirrored = dir.path().join("mirrored.dpvo");
    std::fs::write(&mirrored, bytes).unwrap();
    assert_identical(&mirrored, &data, 12, 1);
    let (plain, averaged) = (dir.path().join("p"), dir.path().join("a"));
    host(&flash, &data, &plain, 1);
    host(&mirrored, &data, &averaged, 1);
    assert_ne!(std::fs::read(plain.join("poses.txt")).unwrap(), std::fs::read(averaged.join("poses.txt")).unwrap());
    // And the photometric refinement, which both sides run on the same bytes.
    let mut bytes = std::fs::read(&flash).unwrap();
    set_flags(&mut bytes, FLAG_POSE_PHOTOMETRIC_REFINE).unwrap();
    let refined = dir.path().join("refined.dpvo");
    std::fs::write(&refined, bytes).unwrap();
    assert_identical(&refined, &data, 12, 1);
    let aligned = dir.path().join("r");
    host(&refined, &data, &aligned, 1);
    assert_ne!(std::fs::read(plain.join("poses.txt")).unwrap(), std::fs::read(aligned.join("poses.txt")).unwrap());
}

#[test]
fn real_gray_kitti_frames_of_real_size() {
    let dir = tempfile::tempdir().unwrap();
    let spec = small_spec();
    let flash = write_flash(dir.path(), &spec, 12);
    let data = dir.path().join("data");
    arrange_kitti_gray(&data, "00", 6);
    assert_identical(&flash, &data, 6, 1);
}

/// A frame that does not decode is a missing frame to both sides: the same
/// `poses.txt` (it holds the last good pose), no depth file for it on either
/// side, and both reports list it as unreadable.
#[test]
fn an_undecodable_frame_is_a_missing_frame_on_both_sides() {
    let dir = tempfile::tempdir().unwrap();
    let flash = write_flash(dir.path(), &small_spec(), 13);
    let data = dir.path().join("data");
    let cfg = SynthConfig { scene: SceneKind::Tunnel, frames: 8, seed: 3, width: 96, height: 40, movers: 0, abrupt: false };
    write_sequence(&cfg, &data, "00", false).unwrap();
    let bad = data.join("sequences/00/image_2/000004.png");
    let bytes = std::fs::read(&bad).unwrap();
    std::fs::write(&bad, &bytes[..64]).unwrap();
    let (h, d) = (dir.path().join("host"), dir.path().join("device"));
    let report = run_sequence(&run_args(&flash, &data, "00", &h, 1)).expect("dpvo run succeeds").json;
    device(&flash, &data, &d, fw::KernelChoice::Optimized);
    let (a, b) = (shared_outputs(&h), shared_outputs(&d));
    assert!(a == b, "dpvo run and dpvo-fw differ on a sequence with an undecodable frame");
    assert_eq!(a.len(), 8, "poses.txt and a depth PNG for each of the 7 decodable frames");
    assert!(!a.iter().any(|f| f.0 == "depth/000004.png"));
    let poses = String::from_utf8(a.iter().find(|f| f.0 == "poses.txt").unwrap().1.clone()).unwrap();
    let lines: Vec<&str> = poses.lines().collect();
    assert_eq!(lines.len(), 8);
    assert_eq!(lines[4], lines[3], "the undecodable frame holds the last good pose");
    let device_report: serde_json::Value = serde_json::from_slice(&std::fs::read(d.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["frames_unreadable"], serde_json::json!([4]));
    assert_eq!(device_report["frames_unreadable"], serde_json::json!([4]));
    assert_eq!(device_report["frames_dropped"], serde_json::json!(0));
}
