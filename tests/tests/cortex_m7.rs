//! The Cortex-M7 firmware (`firmware-sim/cortex-m7`), booted on QEMU's
//! `mps2-an500`, computes what `dpvo run` computes on the host: the same
//! `poses.txt` lines and the same depth PNG files (their CRC-32), for the shipped
//! `tiny` image on frames rendered at a size other than the network's (so
//! the resize runs); and its boot check refuses an image with a flipped bit,
//! exiting non-zero.
//!
//! Needs `qemu-system-arm` and the `thumbv7em-none-eabihf` target. Where
//! either is missing the test says so and passes, unless `DPVO_REQUIRE_TOOLS`
//! is set (as `.ci/run` sets it), where it fails.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use dpvo_tests::{repo, run_args, tools_present};
use dpvo_trainer::commands::run::run_sequence;
use dpvo_trainer::datasets::synth::{write_sequence, SceneKind, SynthConfig};

const QEMU: &str = "qemu-system-arm";
const FRAMES: usize = 4;

/// Builds the firmware with `flash` and the first `FRAMES` frames of `data`
/// (sequence 00) linked in, and returns a copy of its ELF in `dir`.
fn build_firmware(flash: &Path, data: &Path, flip_bit: Option<u64>, dir: &Path, name: &str) -> PathBuf {
    let fw = repo().join("firmware-sim/cortex-m7");
    let target_dir = repo().join("target/cortex-m7");
    let mut cmd = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
    cmd.current_dir(&fw)
        .args(["build", "--release", "--quiet"])
        .env("CARGO_TARGET_DIR", &target_dir)
        .env("DPVO_M7_FLASH", flash)
        .env("DPVO_M7_DATA", data)
        .env("DPVO_M7_SEQUENCE", "00")
        .env("DPVO_M7_FRAMES", FRAMES.to_string())
        .env_remove("DPVO_M7_FLIP_BIT");
    if let Some(bit) = flip_bit {
        cmd.env("DPVO_M7_FLIP_BIT", bit.to_string());
    }
    let status = cmd.status().expect("cargo runs");
    assert!(status.success(), "the Cortex-M7 firmware builds");
    let elf = dir.join(name);
    std::fs::copy(target_dir.join("thumbv7em-none-eabihf/release/dpvo-fw-cortex-m7"), &elf).expect("ELF copied");
    elf
}

/// Boots `elf` on the board; returns its exit status and semihosting output.
fn boot(elf: &Path) -> (i32, String) {
    let out = elf.with_extension("out");
    let mut child = Command::new(QEMU)
        .args(["-M", "mps2-an500", "-nographic", "-monitor", "none", "-serial", "none"])
        .args(["-semihosting-config", "enable=on,target=native", "-kernel"])
        .arg(elf)
        .stdout(std::fs::File::create(&out).expect("output file"))
        .stderr(Stdio::inherit())
        .spawn()
        .expect("qemu starts");
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().expect("qemu waits") {
            break s;
        }
        if t0.elapsed() > Duration::from_secs(900) {
            let _ = child.kill();
            panic!("the firmware ran for 15 minutes without exiting");
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    (status.code().unwrap_or(-1), std::fs::read_to_string(&out).expect("output is text").replace('\r', ""))
}

/// CRC-32 (ISO-HDLC) of a depth PNG file's bytes: the digest the firmware
/// prints of the PNG it writes.
fn depth_png_crc(path: &Path) -> u32 {
    crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC).checksum(&std::fs::read(path).expect("depth PNG"))
}

#[test]
fn cortex_m7_firmware_on_qemu_matches_dpvo_run() {
    if !tools_present(&[QEMU], Some("thumbv7em-none-eabihf")) {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let flash = repo().join("models/tiny.dpvo");
    let data = dir.path().join("data");
    let cfg = SynthConfig { scene: SceneKind::Tunnel, frames: FRAMES, seed: 77, width: 240, height: 80, movers: 0, abrupt: false };
    write_sequence(&cfg, &data, "00", false).unwrap();

    let host = dir.path().join("host");
    run_sequence(&run_args(&flash, &data, "00", &host, 1)).expect("dpvo run succeeds");
    let host_poses: Vec<String> = std::fs::read_to_string(host.join("poses.txt")).unwrap().lines().map(str::to_owned).collect();
    assert_eq!(host_poses.len(), FRAMES);

    let elf = build_firmware(&flash, &data, None, dir.path(), "good.elf");
    let (code, out) = boot(&elf);
    assert_eq!(code, 0, "the firmware exits 0; it printed:\n{out}");
    let lines: Vec<&str> = out.lines().collect();
    assert!(lines.first().is_some_and(|l| l.starts_with("boot ")), "boot line first:\n{out}");
    // A Cortex-M has no instruction-set backend: the portable kernels run.
    assert!(lines.contains(&"kernels portable"), "the portable backend runs:\n{out}");
    assert_eq!(lines.last().copied(), Some(format!("done {FRAMES}").as_str()));
    let mut poses = Vec::new();
    let mut depths = Vec::new();
    for l in &lines {
        if let Some(rest) = l.strip_prefix("pose ") {
            let (k, line) = rest.split_once(' ').expect("pose NNNNNN LINE");
            poses.push((k.parse::<usize>().unwrap(), line.to_owned()));
        } else if let Some(rest) = l.strip_prefix("depth ") {
            let (k, crc) = rest.split_once(" crc32=").expect("depth NNNNNN crc32=X");
            depths.push((k.parse::<usize>().unwrap(), u32::from_str_radix(crc, 16).unwrap()));
        }
    }
    assert_eq!(poses.iter().map(|p| p.0).collect::<Vec<_>>(), (0..FRAMES).collect::<Vec<_>>());
    for ((k, line), want) in poses.iter().zip(&host_poses) {
        assert_eq!(line, want, "pose of frame {k}: Cortex-M7 against dpvo run");
    }
    assert_eq!(depths.len(), FRAMES);
    for (k, crc) in depths {
        let want = depth_png_crc(&host.join(format!("depth/{k:06}.png")));
        assert_eq!(crc, want, "depth of frame {k}: Cortex-M7 against dpvo run");
    }

    // A flipped payload bit: the device's own boot check refuses the image.
    let elf = build_firmware(&flash, &data, Some(8 * 100_000 + 3), dir.path(), "flipped.elf");
    let (code, out) = boot(&elf);
    assert_ne!(code, 0, "a corrupted image must not boot; it printed:\n{out}");
    assert!(out.lines().any(|l| l.starts_with("error flash image refused")), "names the refusal:\n{out}");
    assert!(!out.contains("\npose ") && !out.starts_with("pose "), "nothing computed:\n{out}");
}
