//! View synthesis by inverse warping (differentiable, batched).
//!
//! # Pixel and coordinate conventions
//! Everything here works in **continuous image coordinates**: pixel `(u, v)`
//! covers `[u, u+1) × [v, v+1)` and its centre is `(u + 0.5, v + 0.5)`, so the
//! centre of the top-left pixel is `(0.5, 0.5)` — the convention of the flash
//! image's intrinsics (`dpvo_core::flash_image::Intrinsics`). The KITTI reader's
//! [`crate::datasets::IndexIntrinsics`] use index coordinates (`x = u` at the centre of
//! pixel `u`, the OpenCV convention); [`Camera::from_index_intrinsics`] adds the
//! 0.5. A horizontal flip of a `W`-wide image maps `ξ → W − ξ`, so its
//! principal point becomes `cx' = W − cx` ([`Camera::flipped`]).
//!
//! Sampling is Burn's `grid_sample_2d` semantics (bilinear, border padding,
//! `align_corners = false`; [`crate::learn::flex_ops::grid_sample_border`]): a grid value `g ∈ [−1, 1]` reads the continuous
//! coordinate `ξ = (g + 1)·W/2` (Burn: index `(g + 1)·W/2 − 0.5`), so
//! `g = 2ξ/W − 1` puts `g = ±1` on the image edges and a pixel centre exactly
//! on that pixel.
//!
//! # Motions
//! A motion `T_{a→b}` maps a point in camera-a coordinates to camera b:
//! `X_b = R·X_a + t`, `R = exp([r]×)` for an so(3) vector `r` (axis·angle). The
//! translation may be a field `t(x, y)` over the pixels of view a (PoseNet's
//! residual translation field).

use burn::tensor::{Device, Tensor};

/// Pinhole intrinsics in continuous coordinates (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Focal length x, pixels.
    pub fx: f32,
    /// Focal length y, pixels.
    pub fy: f32,
    /// Principal point x, continuous coordinates.
    pub cx: f32,
    /// Principal point y, continuous coordinates.
    pub cy: f32,
}

impl Camera {
    /// From the reader's index-coordinate intrinsics (`cx_cont = cx + 0.5`).
    pub fn from_index_intrinsics(k: &crate::datasets::IndexIntrinsics) -> Camera {
        Camera { fx: k.fx as f32, fy: k.fy as f32, cx: (k.cx + 0.5) as f32, cy: (k.cy + 0.5) as f32 }
    }

    /// The camera of the horizontally flipped image of width `w`.
    pub fn flipped(&self, w: usize) -> Camera {
        Camera { cx: w as f32 - self.cx, ..*self }
    }
}

/// Per-sample intrinsics of a batch as tensors `[B, 1, 1]` each (fx, fy, cx, cy).
#[derive(Debug, Clone)]
pub struct BatchCamera {
    fx: Tensor<3>,
    fy: Tensor<3>,
    cx: Tensor<3>,
    cy: Tensor<3>,
}

impl BatchCamera {
    /// The cameras of a batch.
    pub fn new(cams: &[Camera], device: &Device) -> BatchCamera {
        let b = cams.len();
        let t =
            |f: fn(&Camera) -> f32| Tensor::<1>::from_floats(cams.iter().map(f).collect::<Vec<_>>().as_slice(), device).reshape([b, 1, 1]);
        BatchCamera { fx: t(|c| c.fx), fy: t(|c| c.fy), cx: t(|c| c.cx), cy: t(|c| c.cy) }
    }

    /// The same cameras repeated `n` times along the batch (`[c0.., c0.., …]`).
    pub fn repeat(&self, n: usize) -> BatchCamera {
        let r = |t: &Tensor<3>| Tensor::cat(vec![t.clone(); n], 0);
        BatchCamera { fx: r(&self.fx), fy: r(&self.fy), cx: r(&self.cx), cy: r(&self.cy) }
    }
}

/// `R = exp([r]×)` of so(3) vectors `[B, 3]` → `[B, 3, 3]` (Rodrigues, with
/// `1 − cos θ = 2 sin²(θ/2)` and `θ = √(|r|² + 1e-12)` so that it is smooth at 0).
pub fn so3_exp(r: Tensor<2>) -> Tensor<3> {
    let [b, _] = r.dims();
    let device = r.device();
    let theta = (r.clone().powi_scalar(2).sum_dim(1) + 1e-12).sqrt(); // [B,1]
    let a = theta.clone().sin() / theta.clone(); // sinθ/θ
    let half = (theta.clone() * 0.5).sin();
    let c = half.clone() * half * 2.0 / theta.powi_scalar(2); // (1−cosθ)/θ²
    let k = skew(r); // [B,3,3]
    let k2 = k.clone().matmul(k.clone());
    let eye = Tensor::<2>::eye(3, &device).unsqueeze_dim::<3>(0).expand([b, 3, 3]);
    eye + k * a.reshape([b, 1, 1]) + k2 * c.reshape([b, 1, 1])
}

/// `[r]×` of `[B, 3]` → `[B, 3, 3]`.
pub fn skew(r: Tensor<2>) -> Tensor<3> {
    let [b, _] = r.dims();
    let x = r.clone().narrow(1, 0, 1);
    let y = r.clone().narrow(1, 1, 1);
    let z = r.narrow(1, 2, 1);
    let zero = x.zeros_like();
    let m = Tensor::cat(vec![zero.clone(), -z.clone(), y.clone(), z, zero.clone(), -x.clone(), -y, x, zero], 1);
    m.reshape([b, 3, 3])
}

/// The result of warping a source view into a reference view.
#[derive(Debug, Clone)]
pub struct Warped {
    /// The source sampled at the projections of the reference pixels
    /// `[B, C, H, W]`.
    pub sampled: Tensor<4>,
    /// Depth of each reference pixel's 3-D point in the source camera (`z` of
    /// `R·X + t`) `[B, 1, H, W]`.
    pub projected_depth: Tensor<4>,
    /// 1 where the projection lies inside the source image and in front of
    /// the camera, else 0 (no gradient) `[B, 1, H, W]`.
    pub in_view: Tensor<4>,
    /// The sampling grid `[B, H, W, 2]` (normalised, for sampling other maps).
    pub grid: Tensor<4>,
}

/// Smallest depth a projected point may have (points behind are out of view).
pub const MIN_DEPTH: f32 = 1e-3;

/// Continuous pixel-centre coordinates `(u + 0.5, v + 0.5)`: two `[1, 1, H·W]` rows.
fn pixel_grid(h: usize, w: usize, device: &Device) -> (Tensor<3>, Tensor<3>) {
    let xs: Vec<f32> = (0..h * w).map(|i| (i % w) as f32 + 0.5).collect();
    let ys: Vec<f32> = (0..h * w).map(|i| (i / w) as f32 + 0.5).collect();
    (
        Tensor::<1>::from_floats(xs.as_slice(), device).reshape([1, 1, h * w]),
        Tensor::<1>::from_floats(ys.as_slice(), device).reshape([1, 1, h * w]),
    )
}

/// Projects the reference pixels with `depth` (`[B, 1, H, W]`) through the motion
/// `(rotation [B, 3, 3], translation [B, 3, 1, 1] or [B, 3, H, W])` into the
/// source camera: returns `(ξ', η', z)` as `[B, 1, H·W]` each.
pub fn project(depth: Tensor<4>, rotation: Tensor<3>, translation: Tensor<4>, cam: &BatchCamera) -> (Tensor<3>, Tensor<3>, Tensor<3>) {
    let [b, _, h, w] = depth.dims();
    let device = depth.device();
    let (u, v) = pixel_grid(h, w, &device);
    let d = depth.reshape([b, 1, h * w]);
    let rx = (u - cam.cx.clone()) / cam.fx.clone();
    let ry = (v - cam.cy.clone()) / cam.fy.clone();
    let ones = Tensor::<3>::ones([b, 1, h * w], &device);
    let rays = Tensor::cat(vec![rx, ry, ones], 1); // [B,3,HW]
    let pts = rays * d; // [B,3,HW]
    let [_, _, th, tw] = translation.dims();
    let t = if th * tw == 1 { translation.reshape([b, 3, 1]) } else { translation.reshape([b, 3, h * w]) };
    let ps = rotation.matmul(pts) + t;
    let x = ps.clone().narrow(1, 0, 1);
    let y = ps.clone().narrow(1, 1, 1);
    let z = ps.narrow(1, 2, 1);
    let zc = z.clone().clamp_min(MIN_DEPTH);
    let xi = x / zc.clone() * cam.fx.clone() + cam.cx.clone();
    let eta = y / zc * cam.fy.clone() + cam.cy.clone();
    (xi, eta, z)
}

/// Samples `image` (`[B, C, H, W]`) at the normalised `grid` (`[B, H, W, 2]`),
/// bilinear, border padding, `align_corners = false`.
pub fn sample(image: Tensor<4>, grid: Tensor<4>) -> Tensor<4> {
    crate::learn::flex_ops::grid_sample_border(image, grid)
}

/// Inverse warping: the source view `source` (`[B, C, H, W]`) seen from the
/// reference camera, whose depth is `ref_depth` (`[B, 1, H, W]`), with the motion
/// `T_{ref→source}` = `(rotation, translation)` (see [`project`]).
pub fn inverse_warp(source: Tensor<4>, ref_depth: Tensor<4>, rotation: Tensor<3>, translation: Tensor<4>, cam: &BatchCamera) -> Warped {
    let [b, _, h, w] = ref_depth.dims();
    let (xi, eta, z) = project(ref_depth, rotation, translation, cam);
    let gx = xi.clone() * (2.0 / w as f32) - 1.0;
    let gy = eta.clone() * (2.0 / h as f32) - 1.0;
    let grid = Tensor::cat(vec![gx, gy], 1).reshape([b, 2, h, w]).permute([0, 2, 3, 1]);
    let inside = xi
        .clone()
        .greater_equal_elem(0.0)
        .bool_and(xi.lower_equal_elem(w as f32))
        .bool_and(eta.clone().greater_equal_elem(0.0))
        .bool_and(eta.lower_equal_elem(h as f32))
        .bool_and(z.clone().greater_elem(MIN_DEPTH));
    let in_view = inside.float().reshape([b, 1, h, w]).detach();
    let sampled = sample(source, grid.clone());
    Warped { sampled, projected_depth: z.reshape([b, 1, h, w]), in_view, grid }
}
