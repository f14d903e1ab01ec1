//! Rotation augmentation: a source frame re-rendered as a camera rotated about
//! its own centre would have seen it.
//!
//! A pure rotation of the camera moves every pixel by the homography
//! `K·R·K⁻¹`, whatever the depth, so the frame of a camera rotated by `R`
//! (`X_new = R·X_old`) is exact without depth — except for the strip that
//! rotates into view, which border sampling fills by repeating the edge.
//!
//! Why: in the `dpvo synth` sequences (as on a robot in a mine) the camera
//! goes straight for long stretches and turns in short bursts of 4–10° per
//! frame: 90 % of the heading change happens in 10 % of the frames, and the
//! PoseNets trained on those frames predict no rotation at all (yaw in turns
//! 0.00–0.06° against 4–7° of ground truth). Rotating each source frame by a
//! random small rotation gives every snippet a rotation to find, while the
//! photometric loss stays exact: the motion the networks must predict becomes
//! `T_{t→s'} = R·T_{t→s}`, and nothing else changes.
//!
//! Measured (`docs/training.md`, section "Rotation: PoseNet under-turns"):
//! with it PoseNet follows the sign of real turns (correlation 0.82) but
//! predicts under a tenth of their size, and depth trains worse, so it is off
//! by default (`TrainConfig::rotation_deg` 0).

use nalgebra::{Rotation3, Vector3};

use crate::datasets::synth::rng::{unit, RandomStream};
use crate::learn::warp::Camera;

/// A random rotation vector (so(3), radians): yaw (about y) uniform in
/// `±max_deg`, pitch (x) and roll (z) uniform in `±max_deg / 3` — a vehicle's
/// camera turns mostly about its vertical axis.
pub fn random_rotation(rng: &mut RandomStream, max_deg: f64) -> [f64; 3] {
    let a = max_deg.to_radians();
    let mut u = || 2.0 * unit(rng.next_u64()) - 1.0;
    let (pitch, yaw, roll) = (u() * a / 3.0, u() * a, u() * a / 3.0);
    [pitch, yaw, roll]
}

/// Re-renders `src` (planar `[C, H, W]`, `C = src.len() / (H·W)`) as seen by
/// the camera rotated by `exp([r]×)` (`X_new = R·X_old`, `cam` in continuous
/// coordinates, see [`crate::learn::warp`]) into `dst` (same shape). Bilinear, border
/// padding (the `grid_sample_2d` options of the warp).
///
/// Panics when `src` and `dst` differ in length or `w·h` does not divide it.
pub fn rotate_view(src: &[f32], dst: &mut [f32], w: usize, h: usize, cam: &Camera, r: [f64; 3]) {
    assert_eq!(src.len(), dst.len(), "rotate_view: source and destination sizes differ");
    let hw = w * h;
    assert!(hw > 0 && src.len().is_multiple_of(hw), "rotate_view: {} values are not planes of {w}×{h}", src.len());
    // X_old = Rᵀ·X_new: the ray of each new pixel, in the old camera.
    let rt = Rotation3::new(Vector3::new(r[0], r[1], r[2])).inverse();
    let (fx, fy, cx, cy) = (cam.fx as f64, cam.fy as f64, cam.cx as f64, cam.cy as f64);
    let (wmax, hmax) = ((w - 1) as f64, (h - 1) as f64);
    for y in 0..h {
        for x in 0..w {
            let ray = Vector3::new((x as f64 + 0.5 - cx) / fx, (y as f64 + 0.5 - cy) / fy, 1.0);
            let old = rt * ray;
            // Rays that turn behind the old camera cannot occur for the small
            // rotations used here; clamp them to the border like the rest.
            let z = old.z.max(1e-6);
            // Continuous → index coordinates (pixel u's centre at u).
            let u = (fx * old.x / z + cx - 0.5).clamp(0.0, wmax);
            let v = (fy * old.y / z + cy - 0.5).clamp(0.0, hmax);
            let (u0, v0) = (u.floor() as usize, v.floor() as usize);
            let (u1, v1) = ((u0 + 1).min(w - 1), (v0 + 1).min(h - 1));
            let (au, av) = ((u - u0 as f64) as f32, (v - v0 as f64) as f32);
            for (plane_src, plane_dst) in src.chunks_exact(hw).zip(dst.chunks_exact_mut(hw)) {
                let at = |yy: usize, xx: usize| plane_src[yy * w + xx];
                let top = at(v0, u0) * (1.0 - au) + at(v0, u1) * au;
                let bottom = at(v1, u0) * (1.0 - au) + at(v1, u1) * au;
                plane_dst[y * w + x] = top * (1.0 - av) + bottom * av;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::datasets::synth::rng::hash;

    fn cam() -> Camera {
        Camera { fx: 60.0, fy: 60.0, cx: 48.0, cy: 16.0 }
    }

    /// A smooth two-channel pattern (so bilinear resampling is nearly exact).
    fn pattern(w: usize, h: usize) -> Vec<f32> {
        let mut v = vec![0f32; 2 * w * h];
        for y in 0..h {
            for x in 0..w {
                let (fx, fy) = (x as f32, y as f32);
                v[y * w + x] = 0.5 + 0.4 * (fx * 0.21).sin() * (fy * 0.17).cos();
                v[w * h + y * w + x] = 0.5 + 0.4 * (fx * 0.13 + fy * 0.07).cos();
            }
        }
        v
    }

    #[test]
    fn zero_rotation_is_the_identity() {
        let (w, h) = (96, 32);
        let src = pattern(w, h);
        let mut dst = vec![0f32; src.len()];
        rotate_view(&src, &mut dst, w, h, &cam(), [0.0; 3]);
        let err = src.iter().zip(&dst).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
        assert!(err < 1e-5, "identity rotation changed the image by {err}");
    }

    /// With `X_new = R·X_old` and R a yaw of θ about +y (x right, y down, z
    /// forward), the old point straight ahead lands at `x = sin θ` in the new
    /// camera: the scene moves right in the image, and the pixel at the centre
    /// now shows what was `fx·tan θ` columns to its left.
    #[test]
    fn yaw_shifts_the_centre_by_fx_tan_theta() {
        let (w, h) = (96, 32);
        // A horizontal ramp: value = column index.
        let src: Vec<f32> = (0..w * h).map(|i| (i % w) as f32).collect();
        let mut dst = vec![0f32; src.len()];
        let theta = 0.05f64;
        rotate_view(&src, &mut dst, w, h, &cam(), [0.0, theta, 0.0]);
        // Centre pixel: index column 47.5 ↔ continuous 48 = cx, row 15.5 ↔ cy.
        let (x, y) = (47, 15);
        let expect = (x as f64) - 60.0 * theta.tan();
        let got = dst[y * w + x] as f64;
        assert!((got - expect).abs() < 0.05 * 60.0 * theta, "centre reads column {got:.3}, expected ≈ {expect:.3}");
    }

    /// The training warp, given the rotation, undoes the augmentation: warping
    /// the rotated view into the original camera with `T = (R, 0)` (any depth)
    /// reproduces the original frame away from the border strip.
    #[test]
    fn the_training_warp_with_the_same_rotation_undoes_it() {
        use burn::tensor::{Device, Tensor};
        let (w, h) = (96, 32);
        let src = pattern(w, h);
        let mut rotated = vec![0f32; src.len()];
        let r = [0.01, -0.06, 0.015];
        rotate_view(&src, &mut rotated, w, h, &cam(), r);
        let device = Device::flex();
        let img = Tensor::<1>::from_floats(rotated.as_slice(), &device).reshape([1, 2, h, w]);
        let depth = Tensor::<4>::full([1, 1, h, w], 3.0, &device);
        let rv = Tensor::<1>::from_floats([r[0] as f32, r[1] as f32, r[2] as f32], &device).reshape([1, 3]);
        let warped = crate::learn::warp::inverse_warp(
            img,
            depth,
            crate::learn::warp::so3_exp(rv),
            Tensor::zeros([1, 3, 1, 1], &device),
            &crate::learn::warp::BatchCamera::new(&[cam()], &device),
        );
        let back: Vec<f32> = warped.sampled.into_data().try_into_vec_as::<f32>().unwrap();
        let margin = 8; // > fx·tan(0.06) ≈ 3.6 columns, and the roll's reach
        let mut worst = 0f32;
        for c in 0..2 {
            for y in margin..h - margin {
                for x in margin..w - margin {
                    let i = c * w * h + y * w + x;
                    worst = worst.max((back[i] - src[i]).abs());
                }
            }
        }
        assert!(worst < 0.02, "warping back differs from the original by {worst}");
        // And the wrong sign does not undo it.
        let mut wrong = vec![0f32; src.len()];
        rotate_view(&src, &mut wrong, w, h, &cam(), [-r[0], -r[1], -r[2]]);
        let diff = wrong.iter().zip(&rotated).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
        assert!(diff > 0.1, "opposite rotations gave the same view");
    }

    /// The photometric loss of the training warp pulls a rotation estimate
    /// towards a rotated view's true yaw: at `r = 0` the yaw gradient has the
    /// opposite sign of the true yaw, for both signs.
    #[test]
    fn the_photometric_gradient_points_to_the_true_yaw() {
        use burn::tensor::{Device, Tensor};
        let (w, h) = (96, 32);
        let src = pattern(w, h);
        for yaw in [0.03f64, -0.03] {
            let mut rotated = vec![0f32; src.len()];
            rotate_view(&src, &mut rotated, w, h, &cam(), [0.0, yaw, 0.0]);
            let device = Device::flex().autodiff();
            let to3 = |v: &[f32]| {
                let mut rgb = v.to_vec();
                rgb.extend_from_slice(&v[..w * h]);
                Tensor::<1>::from_floats(rgb.as_slice(), &device).reshape([1, 3, h, w])
            };
            let (target, source) = (to3(&src), to3(&rotated));
            let r = Tensor::<2>::zeros([1, 3], &device).require_grad();
            let warped = crate::learn::warp::inverse_warp(
                source,
                Tensor::<4>::full([1, 1, h, w], 3.0, &device),
                crate::learn::warp::so3_exp(r.clone()),
                Tensor::zeros([1, 3, 1, 1], &device),
                &crate::learn::warp::BatchCamera::new(&[cam()], &device),
            );
            let pe = crate::learn::loss::photometric_error(target, warped.sampled, 0.85);
            let loss = crate::learn::loss::masked_mean(pe, warped.in_view);
            let grads = loss.backward();
            let g: Vec<f32> = r.grad(&grads).expect("gradient of r").into_data().try_into_vec_as::<f32>().unwrap();
            println!("yaw {yaw}: dL/dr = {g:?}");
            assert!(g[1] * (yaw as f32) < 0.0, "yaw {yaw}: dL/dyaw = {} does not point towards it", g[1]);
            assert!(g[1].abs() > 3.0 * g[0].abs().max(g[2].abs()), "yaw {yaw}: gradient {g:?} is not mostly yaw");
        }
    }

    #[test]
    fn random_rotations_stay_in_range_and_yaw_dominates() {
        let mut rng = RandomStream::new(hash(&[7, 8]));
        let max = 4.0f64;
        let (mut yaw_abs, mut other_abs) = (0.0, 0.0);
        for _ in 0..2000 {
            let r = random_rotation(&mut rng, max);
            assert!(r[1].abs() <= max.to_radians());
            assert!(r[0].abs() <= max.to_radians() / 3.0 && r[2].abs() <= max.to_radians() / 3.0);
            yaw_abs += r[1].abs();
            other_abs += r[0].abs() + r[2].abs();
        }
        // Uniform: mean |yaw| = max/2, mean |pitch| + |roll| = max/3.
        let mean_yaw = yaw_abs / 2000.0;
        assert!((mean_yaw - max.to_radians() / 2.0).abs() < 0.1 * max.to_radians(), "mean |yaw| {mean_yaw}");
        assert!(other_abs / 2000.0 < mean_yaw);
    }
}
