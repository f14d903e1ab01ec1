//! The training losses of the paper (Almalioglu et al. 2020), each a function
//! over Burn tensors; `crate::learn::train` weighs and sums them.
//!
//! Shapes: images `[B, C, H, W]` in `[0, 1]`, depth and masks `[B, 1, H, W]`,
//! so(3) rotations `[B, 3]`, translation fields `[B, 3, H, W]` (or `[B, 3, 1, 1]`).
//! Scalar results are `Tensor<1>` of one element.

use burn::tensor::Tensor;

use crate::learn::warp::so3_exp;

/// Guards divisions.
pub const EPS: f32 = 1e-7;

/// SSIM's stabilisers `C1 = (0.01·L)²`, `C2 = (0.03·L)²` for `L = 1` (Wang et al. 2004).
pub const SSIM_C1: f32 = 0.01 * 0.01;
/// See [`SSIM_C1`].
pub const SSIM_C2: f32 = 0.03 * 0.03;

fn box3(x: Tensor<4>) -> Tensor<4> {
    box_blur(x, 3)
}

/// `k×k` mean (`k` odd) over the window's pixels inside the image; same
/// shape ([`crate::learn::flex_ops::box_mean`]: a kernel of its own on the CPU).
pub fn box_blur(x: Tensor<4>, k: usize) -> Tensor<4> {
    crate::learn::flex_ops::box_mean(x, k)
}

/// Per-pixel SSIM over 3×3 windows (`[B, C, H, W]`; 1 where `x = y`).
pub fn ssim(x: Tensor<4>, y: Tensor<4>) -> Tensor<4> {
    let mx = box3(x.clone());
    let my = box3(y.clone());
    let sxx = box3(x.clone() * x.clone()) - mx.clone() * mx.clone();
    let syy = box3(y.clone() * y.clone()) - my.clone() * my.clone();
    let sxy = box3(x * y) - mx.clone() * my.clone();
    let num = (mx.clone() * my.clone() * 2.0 + SSIM_C1) * (sxy * 2.0 + SSIM_C2);
    let den = (mx.clone() * mx + my.clone() * my + SSIM_C1) * (sxx + syy + SSIM_C2);
    num / den
}

/// Photometric error map `α·(1 − SSIM)/2 + (1 − α)·|a − b|`, averaged over
/// channels: `[B, 1, H, W]`.
pub fn photometric_error(a: Tensor<4>, b: Tensor<4>, alpha: f32) -> Tensor<4> {
    let l1 = (a.clone() - b.clone()).abs().mean_dim(1);
    let s = ((-ssim(a, b) + 1.0) * 0.5).clamp(0.0, 1.0).mean_dim(1);
    s * alpha + l1 * (1.0 - alpha)
}

/// Scale-aware depth inconsistency `D_diff = |a − b| / (a + b)` (`[B, 1, H, W]`):
/// `a` the depth of a reference point projected into the other view, `b` the
/// other view's depth sampled there (SC-SfMLearner, Bian et al. 2019).
pub fn depth_diff(projected: Tensor<4>, sampled: Tensor<4>) -> Tensor<4> {
    (projected.clone() - sampled.clone()).abs() / (projected.clamp_min(EPS) + sampled.clamp_min(EPS))
}

/// The geometric, symmetric occlusion mask: 1 where the re-projected point's
/// depth lies within the neighbourhood distance `d_n` of the depth sampled
/// there, in front or behind, measured relatively (`D_diff < d_n`, see
/// [`depth_diff`]); 0 elsewhere. No gradient.
pub fn occlusion_mask(projected: Tensor<4>, sampled: Tensor<4>, d_n: f32) -> Tensor<4> {
    depth_diff(projected, sampled).lower_elem(d_n).float().detach()
}

/// `Σ x·m / Σ m` (0 when the mask is empty).
pub fn masked_mean(x: Tensor<4>, mask: Tensor<4>) -> Tensor<1> {
    (x * mask.clone()).sum() / (mask.sum() + EPS)
}

/// Per-pixel minimum of the photometric errors of one target against two
/// sources (Godard et al. 2019, monodepth2): error maps `a`, `b` and their
/// 0/1 masks `mask_a`, `mask_b`, all `[B, 1, H, W]`. Where both masks keep a
/// pixel it takes the smaller error, where one does it takes that one's;
/// the returned mask is their union. A pixel hidden in one source is then
/// judged by the other, where the mean would charge the occluder's colour
/// to the depth.
///
/// Returns `(error, mask)`; the error is 0 where the mask is.
pub fn min_over_sources(a: Tensor<4>, mask_a: Tensor<4>, b: Tensor<4>, mask_b: Tensor<4>) -> (Tensor<4>, Tensor<4>) {
    // An excluded pixel's error is raised above any real one (errors are
    // at most MAX_GAIN = 10 in L1) so that `min` takes the other source.
    const EXCLUDED: f32 = 1e3;
    let lift = |e: Tensor<4>, m: Tensor<4>| e + (-m + 1.0) * EXCLUDED;
    let union = mask_a.clone() + mask_b.clone() - mask_a.clone() * mask_b.clone();
    let err = lift(a, mask_a).min_pair(lift(b, mask_b)) * union.clone();
    (err, union)
}

/// monodepth2's auto-mask (Godard et al. 2019): 1 where the photometric
/// error of the warped source (`reprojection`) is below that of the source
/// as filmed (`identity`, no warp), 0 elsewhere, ties included; `[B, 1, H,
/// W]`, no gradient. A camera at rest, or an object moving with the camera,
/// looks the same unwarped: without the mask those pixels are explained by
/// zero motion or infinite depth, and teach it.
pub fn auto_mask(reprojection: Tensor<4>, identity: Tensor<4>) -> Tensor<4> {
    reprojection.lower(identity).float().detach()
}

/// Mean of `|∂x|` and `|∂y|` forward differences: `([B,C,H,W−1], [B,C,H−1,W])`.
fn gradients(x: Tensor<4>) -> (Tensor<4>, Tensor<4>) {
    let [_, _, h, w] = x.dims();
    let gx = (x.clone().narrow(3, 1, w - 1) - x.clone().narrow(3, 0, w - 1)).abs();
    let gy = (x.clone().narrow(2, 1, h - 1) - x.narrow(2, 0, h - 1)).abs();
    (gx, gy)
}

/// Edge-aware smoothness of the mean-normalised disparity `d* = d / mean(d)`
/// (per image): `mean(|∂x d*|·e^{−|∂x I|}) + mean(|∂y d*|·e^{−|∂y I|})`, image
/// gradients averaged over channels (Godard et al. 2017, Wang et al. 2018).
pub fn smoothness(disp: Tensor<4>, image: Tensor<4>) -> Tensor<1> {
    let mean = disp.clone().mean_dims(&[2, 3]);
    let d = disp / (mean + EPS);
    let (dx, dy) = gradients(d);
    let (ix, iy) = gradients(image);
    let wx = (-ix.mean_dim(1)).exp();
    let wy = (-iy.mean_dim(1)).exp();
    (dx * wx).mean() + (dy * wy).mean()
}

/// Second-order edge-aware smoothness of `d* = d / mean(d)` (per image):
/// `mean(|∂xx d*|·e^{−gx}) + mean(|∂yy d*|·e^{−gy})`, with `gx` the larger of
/// the two image gradients `|∂x I|` the second difference spans (likewise
/// `gy`), so that an image edge on either side relaxes it.
///
/// The disparity of any plane is affine in pixel coordinates
/// (`1/Z = a·x + b·y + c`), so this term is zero on planes, where the
/// first-order [`smoothness`] pulls a wall seen at a grazing angle towards
/// fronto-parallel. On the synthetic street it removed the far end's bias
/// with two seeds; the near end stayed too far (`docs/training.md`, section
/// "Second-order smoothness").
pub fn smoothness_second_order(disp: Tensor<4>, image: Tensor<4>) -> Tensor<1> {
    let mean = disp.clone().mean_dims(&[2, 3]);
    let d = disp / (mean + EPS);
    let [_, _, h, w] = d.dims();
    let dxx = (d.clone().narrow(3, 2, w - 2) - d.clone().narrow(3, 1, w - 2) * 2.0 + d.clone().narrow(3, 0, w - 2)).abs();
    let dyy = (d.clone().narrow(2, 2, h - 2) - d.clone().narrow(2, 1, h - 2) * 2.0 + d.narrow(2, 0, h - 2)).abs();
    let (ix, iy) = gradients(image);
    let (ix, iy) = (ix.mean_dim(1), iy.mean_dim(1));
    let gx = ix.clone().narrow(3, 0, w - 2).max_pair(ix.narrow(3, 1, w - 2));
    let gy = iy.clone().narrow(2, 0, h - 2).max_pair(iy.narrow(2, 1, h - 2));
    (dxx * (-gx).exp()).mean() + (dyy * (-gy).exp()).mean()
}

/// Motion-field cycle consistency between a forward motion `a→b` (`r_fw`,
/// field `t_fw` over view a's pixels) and the backward motion `b→a` (`r_bw`,
/// its field `t_bw_sampled` sampled at the projections of view a's pixels).
///
/// - rotation: `‖R_bw·R_fw − I‖² / (‖R_fw − I‖² + ‖R_bw − I‖²)` (batch mean);
/// - translation: `‖R_bw·t_fw + t_bw‖² / (‖t_fw‖² + ‖t_bw‖²)`, the masked mean
///   over pixels (a point `X` goes to `R_fw X + t_fw` and back to
///   `R_bw R_fw X + R_bw t_fw + t_bw`, which is `X` when both vanish).
///
/// The normalisations (Gordon et al. 2019) keep the trivial zero motion from
/// being a cheap minimum. Returns `(rotation, translation)`.
pub fn cycle_consistency(
    r_fw: Tensor<2>,
    t_fw: Tensor<4>,
    r_bw: Tensor<2>,
    t_bw_sampled: Tensor<4>,
    mask: Tensor<4>,
) -> (Tensor<1>, Tensor<1>) {
    let [b, _] = r_fw.dims();
    let device = r_fw.device();
    let rf = so3_exp(r_fw);
    let rb = so3_exp(r_bw);
    let eye = Tensor::<2>::eye(3, &device).unsqueeze_dim::<3>(0).expand([b, 3, 3]);
    let sq = |m: Tensor<3>| m.powi_scalar(2).sum_dims(&[1, 2]).reshape([b]);
    let cyc = sq(rb.clone().matmul(rf.clone()) - eye.clone());
    let norm = sq(rf - eye.clone()) + sq(rb.clone() - eye);
    let rot = (cyc / (norm + EPS)).mean();
    let [_, _, h, w] = t_bw_sampled.dims();
    let t_fw = t_fw.expand([b, 3, h, w]).reshape([b, 3, h * w]);
    let t_bw = t_bw_sampled.reshape([b, 3, h * w]);
    let back = rb.matmul(t_fw.clone()) + t_bw.clone();
    let num = back.powi_scalar(2).sum_dim(1);
    let den = t_fw.powi_scalar(2).sum_dim(1) + t_bw.powi_scalar(2).sum_dim(1);
    let err = (num / (den + EPS)).reshape([b, 1, h, w]);
    (rot, masked_mean(err, mask))
}

/// Prior on the residual translation `σ(m)·δt` (`[B, 3, H, W]`): sparsity
/// `mean |r|` (L1: most of a scene is rigid, so the residual should vanish on
/// most pixels) and smoothness `mean |∂x r| + mean |∂y r|` (moving objects are
/// piecewise rigid). Returns `(sparsity, smoothness)`.
pub fn residual_prior(residual: Tensor<4>) -> (Tensor<1>, Tensor<1>) {
    let sparsity = residual.clone().abs().mean();
    let (gx, gy) = gradients(residual);
    (sparsity, gx.mean() + gy.mean())
}

/// Rotation equivariance of PoseNet's rotation `target → source` (so(3),
/// `[B, 3]`) under a turn of the source camera by `R_a = exp([a]×)` (`X_new =
/// R_a·X_old`, see [`crate::learn::train::rotation_aug`]): the motion to the turned
/// source rotates by `R_a·R`, whatever the scene. `r_plain` is the answer on
/// the unturned snippet (detach it to make it the teacher), `r_turned` the
/// answer on the turned one.
///
/// Per sample `‖exp(r_turned) − R_a·exp(r_plain)‖_F / √2` (`= 2 sin(θ/2)` for
/// matrices θ apart, about θ in radians; `1e-12` under the root keeps the
/// gradient finite at an exact answer), batch mean.
///
/// Why: the photometric gradient of a rotation vanishes once the image motion
/// leaves the bilinear warp's basin (a few pixels; a 5° turn moves a `tiny`
/// frame, fx ≈ 111 px, by ≈ 10 px), one reading of why PoseNets trained
/// without this term answer a quarter of the true turn. The augmentation's
/// rotation is known exactly, which makes this term a label-free target as
/// large as the turn (`docs/training.md`, section "Rotation equivariance",
/// has what it did).
///
/// Translation is left to the photometric loss. The same target for it (`t'
/// = R_a·t`, relative error) has gradients `1/|t|` against the rotation's
/// `O(1)`, and a stage with it made the translation worse (`docs/training.md`,
/// section "Rotation equivariance", says how that was seen).
pub fn rotation_equivariance(a: Tensor<2>, r_plain: Tensor<2>, r_turned: Tensor<2>) -> Tensor<1> {
    let [b, _] = a.dims();
    let want = so3_exp(a).matmul(so3_exp(r_plain));
    let diff = so3_exp(r_turned) - want;
    ((diff.powi_scalar(2).sum_dims(&[1, 2]).reshape([b]) + 1e-12).sqrt() / std::f32::consts::SQRT_2).mean()
}

/// Step-length consistency of the two steps of a snippet `(p, t, n)`: the
/// translations `a = t_{t→p}` and `b = t_{t→n}` (`[B, 3]`, PoseNet's t0), whose
/// norms are the camera's displacement over the steps `p → t` and `t → n`.
/// Per sample `|‖a‖ − ‖b‖| / (‖a‖ + ‖b‖)`, batch mean: 0 for steps of one
/// length, 1 when one vanishes; invariant to the scale of both.
///
/// Why: a vehicle's speed changes little over two frames (the synthetic
/// cameras' by 1–2.5 % a frame, a jolt by up to 40 % for two), while PoseNet's
/// translation scale can jump by 20 % from one frame to the next, and the
/// run-time refinement keeps much of that (`docs/training.md`, section
/// "PoseNet's scale from step to step"). The L1 form charges a real change
/// of speed in proportion, not quadratically. The term holds lengths, not
/// directions. `1e-12` under the roots keeps the gradient finite at zero
/// motion.
pub fn step_length_consistency(a: Tensor<2>, b: Tensor<2>) -> Tensor<1> {
    let (na, nb) = (row_norm(a), row_norm(b));
    ((na.clone() - nb.clone()).abs() / (na + nb + EPS)).mean()
}

/// Constant-velocity consistency of the two steps of a snippet `(p, t, n)`:
/// the translations `a = t_{t→p}` and `b = t_{t→n}` (`[B, 3]`, PoseNet's t0).
/// At constant velocity the camera is as far behind at `p` as it is ahead at
/// `n`, so `b ≈ −a`. Per sample `‖a + b‖ / (‖a‖ + ‖b‖)`, batch mean: 0 for
/// opposite steps of one length, 1 for steps of one direction; invariant to
/// the scale of both. It is at least [`step_length_consistency`] (triangle
/// inequality), so it also holds the lengths.
///
/// Why: the step-length term held one draw's street steps to one length while
/// their direction turned backwards (`docs/training.md`, section "PoseNet's
/// scale from step to step"). Rotation is left out of `b ≈ −a`: over two
/// frames a turn bends the path by the turn's angle (a few degrees here),
/// far below the flips this term is for.
///
/// The denominator carries no gradient. With it, the ratio is `cos(θ/2)`
/// for two steps of one length at an angle `θ` to each other, flat at
/// `θ = 0`: no gradient at the very flip. Without it, the gradient is
/// `(a + b)/‖a + b‖` on both steps, which moves their sum and leaves their
/// mean velocity `(a − b)/2` alone. `1e-12` under the roots keeps the
/// gradient finite at an exact answer.
pub fn constant_velocity_consistency(a: Tensor<2>, b: Tensor<2>) -> Tensor<1> {
    let sum = row_norm(a.clone() + b.clone());
    (sum / (row_norm(a) + row_norm(b) + EPS).detach()).mean()
}

/// Euclidean norm of each row of `t` (`[B, 3]` → `[B, 1]`); `1e-12` under the
/// root keeps the gradient finite at a zero row.
fn row_norm(t: Tensor<2>) -> Tensor<2> {
    (t.powi_scalar(2).sum_dim(1) + 1e-12).sqrt()
}
