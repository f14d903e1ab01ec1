//! Fixtures shared by the end-to-end tests under `tests/tests/`: random-weight
//! flash images from the core's writer and KITTI-layout sequences (synthetic,
//! or the real gray KITTI sample arranged as a sequence), and `dpvo run`'s
//! arguments.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

pub mod trained_fixture;

use dpvo_core::flash_writer::{image_len, random_weights, write_image};
use dpvo_core::{Intrinsics, NetSpec, Preset};
use dpvo_trainer::commands::run::RunArgs;
use dpvo_trainer::eval::poses_io::PoseFormat;

/// A very small network (widths 4–8, 64×32): a frame runs in milliseconds.
pub fn small_spec() -> NetSpec {
    NetSpec {
        enc_widths: [4, 4, 8, 8, 8],
        dec_widths: [4, 4, 4, 8, 8],
        pose_widths: [4, 4, 8, 8, 8],
        pose_dec_widths: [4, 4, 4, 8, 8],
        ..NetSpec::preset(Preset::Custom).with_size(64, 32)
    }
}

/// Writes a flash image of `spec` with seeded random weights to `dir/model.dpvo`.
pub fn write_flash(dir: &Path, spec: &NetSpec, seed: u64) -> PathBuf {
    let (w, h) = (f32::from(spec.width), f32::from(spec.height));
    let fx = 718.856 / 1241.0 * w;
    // Continuous coordinates (the core's convention): the image centre is (w/2, h/2).
    let k = Intrinsics { fx, fy: fx, cx: w / 2.0, cy: h / 2.0 };
    let mut out = vec![0u8; image_len(spec).expect("spec fits the core's tables")];
    write_image(spec, k, random_weights(seed), &mut out).expect("image written");
    let p = dir.join("model.dpvo");
    std::fs::write(&p, out).expect("flash image saved");
    p
}

/// The real gray KITTI sample (`../shared/data/kitti-gray-sample`).
pub fn kitti_gray_sample() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/kitti-gray-sample")
}

/// Arranges the first `n` frames of the gray KITTI sample as sequence `seq`
/// under `root` (`image_0/`, its bare-line `calib.txt`, `poses/seq.txt`).
pub fn arrange_kitti_gray(root: &Path, seq: &str, n: usize) {
    let src = kitti_gray_sample();
    let dir = root.join("sequences").join(seq);
    std::fs::create_dir_all(dir.join("image_0")).expect("sequence dir");
    std::fs::create_dir_all(root.join("poses")).expect("poses dir");
    for k in 0..n {
        let name = format!("{k:06}.png");
        std::fs::copy(src.join("image_l").join(&name), dir.join("image_0").join(&name)).expect("frame copied");
    }
    std::fs::copy(src.join("calib.txt"), dir.join("calib.txt")).expect("calib copied");
    let poses: String = std::fs::read_to_string(src.join("poses.txt")).expect("poses").lines().take(n).map(|l| format!("{l}\n")).collect();
    std::fs::write(root.join("poses").join(format!("{seq}.txt")), poses).expect("poses written");
}

/// Every file under `dir` (recursively) as (relative path, bytes), sorted.
pub fn tree(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).expect("readable dir") {
            let p = e.expect("entry").path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).expect("under dir").to_string_lossy().into_owned();
                out.push((rel, std::fs::read(&p).expect("readable file")));
            }
        }
    }
    out.sort();
    out
}

/// `dpvo-fw run --flash FLASH --data DATA --sequence 00 --out OUT --kernels
/// KERNELS`, one thread, every frame, no faults.
pub fn device_args(flash: &Path, data: &Path, out: &Path, kernels: dpvo_firmware_sim::KernelChoice) -> dpvo_firmware_sim::DeviceRunArgs {
    dpvo_firmware_sim::DeviceRunArgs {
        flash: flash.to_path_buf(),
        data: data.to_path_buf(),
        sequence: "00".into(),
        out: out.to_path_buf(),
        arena_bytes: None,
        flip_bit: None,
        drop_frames: 0.0,
        fps: None,
        seed: 0,
        frames: None,
        threads: 1,
        kernels,
        json: false,
    }
}

/// `dpvo run --flash FLASH --data DATA --sequence SEQ --out OUT --threads T
/// --quiet`, KITTI poses, default segment lengths.
pub fn run_args(flash: &Path, data: &Path, seq: &str, out: &Path, threads: usize) -> RunArgs {
    RunArgs {
        flash: Some(flash.to_path_buf()),
        data: Some(data.to_path_buf()),
        sequence: seq.into(),
        out: out.to_path_buf(),
        frames: None,
        format: PoseFormat::Kitti,
        lengths: None,
        demo_frames: 0,
        demo_seed: 0,
        threads,
        json: false,
        quiet: true,
    }
}

/// The repository's root.
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Whether the programs `tools` run and, for the tests that cross-build and
/// emulate, whether rustup has the standard library of `target`. `false`
/// (the test skips, saying why) only where `DPVO_REQUIRE_TOOLS` is unset;
/// `.ci/run` sets it, so a missing tool fails there.
pub fn tools_present(tools: &[&str], target: Option<&str>) -> bool {
    let runs = |t: &&str| Command::new(t).arg("--version").stdout(Stdio::null()).stderr(Stdio::null()).status().is_ok_and(|s| s.success());
    let mut missing: Vec<String> = tools.iter().filter(|t| !runs(t)).map(|t| t.to_string()).collect();
    if let Some(target) = target {
        let sysroot = Command::new("rustc").args(["--print", "sysroot"]).output().ok();
        let has_target = sysroot
            .map(|o| PathBuf::from(String::from_utf8_lossy(&o.stdout).trim()).join("lib/rustlib").join(target))
            .is_some_and(|p| p.is_dir());
        if !has_target {
            missing.push(format!("the {target} target"));
        }
    }
    none_missing(missing)
}

/// Whether the files `paths` exist (a library's headers, say), with
/// [`tools_present`]'s rule for what a missing one means.
pub fn files_present(paths: &[&str]) -> bool {
    none_missing(paths.iter().filter(|p| !Path::new(p).is_file()).map(|p| p.to_string()).collect())
}

fn none_missing(missing: Vec<String>) -> bool {
    if missing.is_empty() {
        return true;
    }
    assert!(std::env::var_os("DPVO_REQUIRE_TOOLS").is_none(), "{} missing and DPVO_REQUIRE_TOOLS is set", missing.join(", "));
    eprintln!("skipped: {} missing", missing.join(", "));
    false
}
