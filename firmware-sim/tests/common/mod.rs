//! Helpers of the `dpvo-fw` tests: random-weight flash images from the core's
//! writer, tiny synthetic KITTI-layout PNG sequences, and running the binary.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use dpvo_core::flash_writer::{image_len, random_weights, write_image, SplitMix64};
use dpvo_core::{Intrinsics, NetSpec, Preset};

/// A very small network (widths 4–8, 64×32) so that hundreds of frames run in seconds.
pub fn small_spec() -> NetSpec {
    NetSpec {
        enc_widths: [4, 4, 8, 8, 8],
        dec_widths: [4, 4, 4, 8, 8],
        pose_widths: [4, 4, 8, 8, 8],
        pose_dec_widths: [4, 4, 4, 8, 8],
        ..NetSpec::preset(Preset::Custom).with_size(64, 32)
    }
}

/// A flash image with seeded random weights, as bytes.
pub fn flash_bytes(spec: &NetSpec, seed: u64) -> Vec<u8> {
    let (w, h) = (spec.width as f32, spec.height as f32);
    let fx = 718.856 / 1241.0 * w;
    let k = Intrinsics { fx, fy: fx, cx: w / 2.0, cy: h / 2.0 };
    let mut out = vec![0u8; image_len(spec).unwrap()];
    write_image(spec, k, random_weights(seed), &mut out).unwrap();
    out
}

/// Writes a flash image to `dir/model.dpvo`.
pub fn write_flash(dir: &Path, spec: &NetSpec, seed: u64) -> PathBuf {
    let p = dir.join("model.dpvo");
    std::fs::write(&p, flash_bytes(spec, seed)).unwrap();
    p
}

/// Writes `n` frames of `w × h` to `root/sequences/NN/image_2` (RGB) or
/// `image_0` (grayscale): a texture drifting sideways plus noise, so
/// consecutive frames differ like a moving camera's.
pub fn write_sequence(root: &Path, seq: &str, n: usize, w: u32, h: u32, gray: bool) -> PathBuf {
    let dir = root.join("sequences").join(seq).join(if gray { "image_0" } else { "image_2" });
    std::fs::create_dir_all(&dir).unwrap();
    let mut rng = SplitMix64(n as u64 ^ 77);
    for k in 0..n {
        let shift = k as f32 * 0.7;
        let val = |x: u32, y: u32, c: u32| {
            let xf = x as f32 + shift;
            let v = 128.0 + 70.0 * ((xf * 0.21 + c as f32).sin() * (y as f32 * 0.17).cos()) + 40.0 * ((xf * 0.05).cos());
            v.clamp(0.0, 255.0) as u8
        };
        let path = dir.join(format!("{k:06}.png"));
        if gray {
            let img = image::GrayImage::from_fn(w, h, |x, y| image::Luma([val(x, y, 0).saturating_add((rng.next_u64() % 8) as u8)]));
            img.save(&path).unwrap();
        } else {
            let img = image::RgbImage::from_fn(w, h, |x, y| {
                let noise = (rng.next_u64() % 8) as u8;
                image::Rgb([val(x, y, 0).saturating_add(noise), val(x, y, 1), val(x, y, 2)])
            });
            img.save(&path).unwrap();
        }
    }
    dir
}

/// Runs `dpvo-fw` with `args`.
pub fn fw(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dpvo-fw")).args(args).output().expect("dpvo-fw runs")
}

/// `dpvo-fw run --flash F --data D --sequence 00 --out O --json` plus `extra`.
pub fn fw_run(flash: &Path, data: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "run",
        "--flash",
        flash.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--sequence",
        "00",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ];
    args.extend_from_slice(extra);
    fw(&args)
}

/// stderr as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The one JSON object on stdout of a successful run.
pub fn json(o: &Output) -> serde_json::Value {
    assert!(o.status.success(), "dpvo-fw failed ({:?}): {}", o.status.code(), stderr(o));
    serde_json::from_slice(&o.stdout).expect("stdout is one JSON object")
}

/// The 12 numbers of every line of `poses.txt`.
pub fn read_poses(path: &Path) -> Vec<[f64; 12]> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| {
            let v: Vec<f64> = l.split(' ').map(|x| x.parse().unwrap()).collect();
            v.try_into().unwrap()
        })
        .collect()
}

/// A refused run: exit 2, a message, no panic, nothing on stdout.
pub fn assert_refused(o: &Output, what: &str) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(2), "{what}: exit {:?}, stderr: {err}", o.status.code());
    assert!(!err.contains("panicked"), "{what}: panicked: {err}");
    assert!(err.starts_with("dpvo-fw: "), "{what}: {err}");
    assert!(o.stdout.is_empty(), "{what}: stdout not empty");
}
