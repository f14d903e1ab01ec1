//! `dpvo-fw` cross-built for aarch64 Linux and run under `qemu-aarch64` writes
//! the same `poses.txt` and depth PNGs, byte for byte, as the x86-64 host's
//! `dpvo-fw` on the same frames with the shipped `tiny` image (its
//! photometric refinement on): the numerics contract holds across ISAs,
//! whichever kernels each build selects.
//!
//! Needs `qemu-aarch64`, `aarch64-linux-gnu-gcc` (the linker) and the
//! `aarch64-unknown-linux-gnu` target; see [`tools_present`] for what
//! happens where they are missing.

use std::path::Path;
use std::process::Command;

use dpvo_firmware_sim as fw;
use dpvo_tests::{device_args, repo, tools_present, tree};
use dpvo_trainer::datasets::synth::{write_sequence, SceneKind, SynthConfig};

const TARGET: &str = "aarch64-unknown-linux-gnu";
const FRAMES: usize = 8;

fn host_device(flash: &Path, data: &Path, out: &Path) {
    fw::run(&device_args(flash, data, out, fw::KernelChoice::Optimized)).expect("x86-64 dpvo-fw run succeeds");
}

/// `poses.txt` and `depth/*.png` of a run.
fn shared_outputs(out: &Path) -> Vec<(String, Vec<u8>)> {
    tree(out).into_iter().filter(|(p, _)| p == "poses.txt" || p.starts_with("depth/")).collect()
}

#[test]
fn dpvo_fw_on_aarch64_matches_x86_64_byte_for_byte() {
    if !tools_present(&["qemu-aarch64", "aarch64-linux-gnu-gcc"], Some(TARGET)) {
        return;
    }
    let target_dir = repo().join("target/aarch64-fw");
    let status = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
        .current_dir(repo())
        .args(["build", "--release", "--quiet", "-p", "dpvo-firmware-sim", "--bin", "dpvo-fw", "--target", TARGET])
        .env("CARGO_TARGET_DIR", &target_dir)
        .env("CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER", "aarch64-linux-gnu-gcc")
        .status()
        .expect("cargo runs");
    assert!(status.success(), "dpvo-fw cross-builds for {TARGET}");

    let dir = tempfile::tempdir().unwrap();
    let flash = repo().join("models/tiny.dpvo");
    let data = dir.path().join("data");
    let cfg = SynthConfig { scene: SceneKind::Urban, frames: FRAMES, seed: 78, width: 240, height: 80, movers: 1, abrupt: false };
    write_sequence(&cfg, &data, "00", false).unwrap();

    let (x86, arm) = (dir.path().join("x86_64"), dir.path().join("aarch64"));
    host_device(&flash, &data, &x86);
    let out = Command::new("qemu-aarch64")
        .args(["-L", "/usr/aarch64-linux-gnu"])
        .arg(target_dir.join(TARGET).join("release/dpvo-fw"))
        .arg("run")
        .arg("--flash")
        .arg(&flash)
        .arg("--data")
        .arg(&data)
        .args(["--sequence", "00", "--out"])
        .arg(&arm)
        .output()
        .expect("qemu-aarch64 starts");
    assert!(out.status.success(), "dpvo-fw under qemu-aarch64 succeeds:\n{}", String::from_utf8_lossy(&out.stderr));

    let (a, b) = (shared_outputs(&x86), shared_outputs(&arm));
    assert_eq!(a.len(), FRAMES + 1, "poses.txt and one depth PNG per frame");
    assert_eq!(a.iter().map(|f| &f.0).collect::<Vec<_>>(), b.iter().map(|f| &f.0).collect::<Vec<_>>());
    for ((name, x), (_, y)) in a.iter().zip(&b) {
        assert!(x == y, "{name} differs between x86-64 and aarch64");
    }
}
