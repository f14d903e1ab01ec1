//! Shared helpers of the core's integration tests.
#![allow(dead_code)]

use dpvo_core::flash_writer::{image_len, random_weights, write_image};
use dpvo_core::{Intrinsics, NetSpec};

/// Intrinsics with the KITTI horizontal field of view at the spec's size.
pub fn intrinsics(spec: &NetSpec) -> Intrinsics {
    let (w, h) = (spec.width as f32, spec.height as f32);
    let fx = 718.856 / 1241.0 * w;
    Intrinsics { fx, fy: fx, cx: w / 2.0, cy: h / 2.0 }
}

/// A very small network (widths 4–8, 64×32) for the bookkeeping tests.
pub fn small_spec() -> NetSpec {
    NetSpec {
        enc_widths: [4, 4, 8, 8, 8],
        dec_widths: [4, 4, 4, 8, 8],
        pose_widths: [4, 4, 8, 8, 8],
        pose_dec_widths: [4, 4, 4, 8, 8],
        ..NetSpec::preset(dpvo_core::Preset::Custom).with_size(64, 32)
    }
}

/// A flash image with seeded random weights. `Vec<u8>` from the global
/// allocator is at least 8-byte aligned, which the zero-copy reader needs.
pub fn random_image(spec: &NetSpec, seed: u64) -> Vec<u8> {
    let mut out = vec![0u8; image_len(spec).unwrap()];
    let n = write_image(spec, intrinsics(spec), random_weights(seed), &mut out).unwrap();
    assert_eq!(n, out.len());
    out
}

/// A seeded u8 RGB frame with smooth structure plus noise.
pub fn frame(w: usize, h: usize, seed: u64) -> Vec<u8> {
    let mut rng = dpvo_core::flash_writer::SplitMix64(seed);
    let mut v = Vec::with_capacity(w * h * 3);
    for y in 0..h {
        for x in 0..w {
            for c in 0..3 {
                let base = 128.0 + 80.0 * ((x as f32 * 0.2 + c as f32).sin() * (y as f32 * 0.3).cos());
                v.push((base + 20.0 * rng.uniform_pm1()).clamp(0.0, 255.0) as u8);
            }
        }
    }
    v
}

/// Path of a file under the repository's sibling `shared/data/`.
pub fn shared_data(rel: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data").join(rel)
}
