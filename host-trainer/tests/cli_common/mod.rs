//! Shared helpers of the `dpvo` command-line tests: the binary, its stderr,
//! and a small random-weight flash image.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use dpvo_core::flash_writer::{image_len, random_weights, write_image};
use dpvo_core::{Intrinsics, NetSpec, Preset};

/// A 64×32 network with widths 4–8 and seeded random weights, written to
/// `dir/small.dpvo`; intrinsics fx = fy = 37, the principal point centred.
pub fn small_flash(dir: &Path, seed: u64) -> PathBuf {
    let spec = NetSpec {
        enc_widths: [4, 4, 8, 8, 8],
        dec_widths: [4, 4, 4, 8, 8],
        pose_widths: [4, 4, 8, 8, 8],
        pose_dec_widths: [4, 4, 4, 8, 8],
        ..NetSpec::preset(Preset::Custom).with_size(64, 32)
    };
    let k = Intrinsics { fx: 37.0, fy: 37.0, cx: 32.0, cy: 16.0 };
    let mut bytes = vec![0u8; image_len(&spec).unwrap()];
    write_image(&spec, k, random_weights(seed), &mut bytes).unwrap();
    let p = dir.join("small.dpvo");
    std::fs::write(&p, bytes).unwrap();
    p
}

/// Runs the `dpvo` binary.
pub fn dpvo(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dpvo")).args(args).output().expect("dpvo runs")
}

/// A run's stderr as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}
