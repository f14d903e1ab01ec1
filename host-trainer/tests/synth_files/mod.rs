//! Parsers of the files `dpvo synth` writes (PNG frames and depth, `calib.txt`,
//! `poses/NN.txt`), independent of the crate's reader so that the tests check
//! the files themselves, and a runner of `dpvo synth`. Shared by `synth_data`
//! and `kitti_reader`.
#![allow(dead_code)]

use std::path::Path;
use std::process::Command;

use nalgebra::{Matrix3, Vector3};

/// Runs `dpvo synth ARGS --out OUT` (with extra environment `env`) and asserts success.
pub fn dpvo_synth(out: &Path, args: &[&str], env: &[(&str, &str)]) {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_dpvo"));
    cmd.arg("synth").args(args).arg("--out").arg(out);
    for (k, v) in env {
        cmd.env(k, v);
    }
    let o = cmd.output().expect("running dpvo synth");
    assert!(o.status.success(), "dpvo synth {args:?} failed ({}):\n{}", o.status, String::from_utf8_lossy(&o.stderr));
}

/// An 8-bit RGB PNG: `(width, height, HWC bytes)`.
pub fn read_rgb(path: &Path) -> (usize, usize, Vec<u8>) {
    let img = image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let img = match img {
        image::DynamicImage::ImageRgb8(b) => b,
        other => panic!("{}: expected 8-bit RGB, found {:?}", path.display(), other.color()),
    };
    (img.width() as usize, img.height() as usize, img.into_raw())
}

/// A 16-bit depth PNG in metres (code / 256, 0 = none).
pub fn read_depth(path: &Path) -> (usize, usize, Vec<f64>) {
    match image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())) {
        image::DynamicImage::ImageLuma16(b) => {
            (b.width() as usize, b.height() as usize, b.as_raw().iter().map(|&c| c as f64 / 256.0).collect())
        }
        other => panic!("{}: expected 16-bit gray, found {:?}", path.display(), other.color()),
    }
}

pub fn numbers(line: &str) -> Vec<f64> {
    line.split_whitespace().map(|t| t.parse().unwrap()).collect()
}

/// The `P2:` line of `calib.txt` as `(fx, fy, cx, cy)`, checking `P = K [I | 0]`.
pub fn read_p2(path: &Path) -> (f64, f64, f64, f64) {
    let text = std::fs::read_to_string(path).unwrap();
    let line = text.lines().find_map(|l| l.strip_prefix("P2:")).expect("a P2: line");
    let p = numbers(line);
    assert_eq!(p.len(), 12, "{line}");
    for i in [1, 3, 4, 7, 8, 9, 11] {
        assert_eq!(p[i], 0.0, "P2[{i}] of a monocular K [I | 0]");
    }
    assert_eq!(p[10], 1.0);
    (p[0], p[5], p[2], p[6])
}

/// `poses/NN.txt`: camera-to-world `(R, t)` per line.
pub fn read_poses(path: &Path) -> Vec<(Matrix3<f64>, Vector3<f64>)> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let v = numbers(l);
            assert_eq!(v.len(), 12, "{l}");
            let r = Matrix3::new(v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10]);
            (r, Vector3::new(v[3], v[7], v[11]))
        })
        .collect()
}
