//! One training step's losses: both networks on a batch of snippets, the
//! inverse warps in both directions, and every loss term.
//!
//! For a snippet `(p, t, n)` (target `t` in the middle):
//! - DepthNet runs on all three frames (`D_p`, `D_t`, `D_n`);
//! - PoseNet runs on `[p, t, n]` (forward motions `T_{t→p}`, `T_{t→n}` with
//!   their fields over the target's pixels) and, for the backward motions, on
//!   `[n, p, t]` and `[p, n, t]`, whose "next" slots are `T_{p→t}` and
//!   `T_{n→t}` with fields over the source's pixels — one batched call;
//! - the photometric and smoothness terms see the frames scaled by one gain
//!   per snippet (`LossConfig::gain_target`), not the network input;
//! - each source is warped into the target and the target into each source
//!   (four directions): photometric error (L1 + SSIM, averaged over the full
//!   resolution and the blurred levels of `photometric_blur`) on pixels in view and kept
//!   by the occlusion mask (and, when configured, the auto-mask), weighted by
//!   `1 − D_diff`; with `photometric_min_over_sources` the two
//!   source-into-target errors count as their per-pixel minimum; geometry
//!   consistency `D_diff` on pixels in view;
//! - cycle consistency pairs each forward motion with its backward motion, the
//!   backward field sampled at the forward projections, occlusion-masked;
//! - edge-aware smoothness (first or second order) on the three disparities;
//!   the residual prior on the four residual fields;
//! - with `coarse_depth_levels`, the photometric and smoothness terms are
//!   the mean over the exported head's depths and each coarse head's
//!   (upsampled to full resolution), the same occlusion mask rule applied
//!   to each; geometry and cycle terms use the exported head's alone;
//! - with rotation augmentation and `rotation_equivariance > 0`, PoseNet's
//!   call also takes `[p, t, n]` unturned (the teacher, no gradient; or,
//!   when the image terms see the unturned sources, turned: the student), and
//!   the turned answer is held to the turn composed with the unturned one;
//! - step-length and constant-velocity consistency on the forward
//!   translations `t→p`, `t→n`.

use std::sync::Mutex;

use burn::module::Module;
use burn::tensor::{Device, Tensor};
use dpvo_core::NetSpec;

use super::config::{LossConfig, TrainConfig, MAX_GAIN};
use super::data::Batch;
use crate::learn::loss::{
    auto_mask, box_blur, constant_velocity_consistency, cycle_consistency, depth_diff, masked_mean, min_over_sources, photometric_error,
    residual_prior, rotation_equivariance, smoothness, smoothness_second_order, step_length_consistency, EPS,
};
use crate::learn::model::{DepthNet, PoseNet};
use crate::learn::warp::{inverse_warp, sample, so3_exp, BatchCamera};

/// Both networks, trained together (one optimizer).
#[derive(Module, Debug)]
pub struct Nets {
    /// DepthNet.
    pub depth: DepthNet,
    /// PoseNet.
    pub pose: PoseNet,
}

impl Nets {
    /// A fresh run's networks for `config` at `spec`: the device seeded with
    /// the run's seed, the heads started as `config.init` says, and the
    /// coarse depth heads the loss asks for. The same `config` and `spec`
    /// give the same weights whatever other threads draw meanwhile (see
    /// [`SEEDED_DRAWS`]).
    pub fn init(config: &TrainConfig, spec: &NetSpec, device: &Device) -> Nets {
        let _draws = SEEDED_DRAWS.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        device.seed(config.seed);
        let init = config.init;
        let (depth, pose) = (DepthNet::with_init(spec, &init, device), PoseNet::with_init(spec, &init, device));
        // The coarse heads draw last, so that a run without them keeps its weights.
        Nets { depth: depth.with_coarse_heads(config.loss.coarse_depth_levels, &init, device), pose }
    }
}

/// Held from seeding the device to the last weight drawn: Burn's random
/// generator is one per process, so two runs initialised at once on two
/// threads (the test harness, or a library user) would interleave their
/// draws and neither would get its seed's weights.
static SEEDED_DRAWS: Mutex<()> = Mutex::new(());

/// Names of the logged loss columns, in order (`RUN/losses.csv`).
/// New terms go last, so that a run continued from an older one keeps its
/// columns (see [`super::Trainer::open`]).
pub const TERMS: [&str; 12] = [
    "total",
    "photometric",
    "smoothness",
    "geometry",
    "cycle_rotation",
    "cycle_translation",
    "residual_sparsity",
    "residual_smoothness",
    "kept_fraction",
    "equivariance",
    "step_length",
    "constant_velocity",
];

/// The loss terms of one step (unweighted, except `total`).
#[derive(Debug, Clone)]
pub struct LossTerms {
    /// Weighted sum (what is minimised).
    pub total: Tensor<1>,
    /// Occlusion-aware photometric loss (mean over the four directions).
    pub photometric: Tensor<1>,
    /// Edge-aware smoothness (mean over the three frames).
    pub smoothness: Tensor<1>,
    /// Geometry consistency (mean over the four directions).
    pub geometry: Tensor<1>,
    /// Rotation cycle consistency.
    pub cycle_rotation: Tensor<1>,
    /// Translation cycle consistency.
    pub cycle_translation: Tensor<1>,
    /// Residual-translation sparsity.
    pub residual_sparsity: Tensor<1>,
    /// Residual-translation smoothness.
    pub residual_smoothness: Tensor<1>,
    /// Fraction of pixels the photometric term counts on: in view, kept by
    /// the occlusion mask and the auto-mask (diagnostic, no gradient).
    pub kept_fraction: Tensor<1>,
    /// Rotation equivariance (mean over both sources; 0 when off).
    pub equivariance: Tensor<1>,
    /// Step-length consistency of the forward motions `t→p`, `t→n`.
    pub step_length: Tensor<1>,
    /// Constant-velocity consistency of the forward motions `t→p`, `t→n`.
    pub constant_velocity: Tensor<1>,
}

impl LossTerms {
    /// The terms in [`TERMS`] order, as f32.
    pub fn values(&self) -> Vec<f32> {
        let all = [
            &self.total,
            &self.photometric,
            &self.smoothness,
            &self.geometry,
            &self.cycle_rotation,
            &self.cycle_translation,
            &self.residual_sparsity,
            &self.residual_smoothness,
            &self.kept_fraction,
            &self.equivariance,
            &self.step_length,
            &self.constant_velocity,
        ];
        let v = Tensor::cat(all.iter().map(|t| (*t).clone().detach()).collect(), 0);
        v.into_data().try_into_vec_as::<f32>().expect("f32 losses")
    }
}

/// One direction `ref ← src`: the photometric error map and the pixels it
/// counts on, geometry, and the warp's grid and masks for the cycle term.
struct Direction {
    /// Photometric error `[B, 1, H, W]` (weighted by `1 − D_diff` when configured).
    photo: Tensor<4>,
    /// The pixels `photo` counts on: in view, the occlusion mask, the auto-mask.
    photo_mask: Tensor<4>,
    geo: Tensor<1>,
    grid: Tensor<4>,
    /// In view and the occlusion mask (the cycle term's mask).
    mask: Tensor<4>,
}

/// Photometric error of `ref_levels` against `src_levels`, averaged over the levels.
fn level_error(ref_levels: &[Tensor<4>], src_level: impl Fn(usize) -> Tensor<4>, alpha: f32) -> Tensor<4> {
    let mut pe = photometric_error(ref_levels[0].clone(), src_level(0), alpha);
    for (i, r) in ref_levels.iter().enumerate().skip(1) {
        pe = pe + photometric_error(r.clone(), src_level(i), alpha);
    }
    pe / ref_levels.len() as f32
}

#[allow(clippy::too_many_arguments)]
fn direction(
    ref_levels: &[Tensor<4>],
    ref_depth: &Tensor<4>,
    src_levels: &[Tensor<4>],
    src_depth: &Tensor<4>,
    rot: Tensor<3>,
    trans: Tensor<4>,
    identity: Option<Tensor<4>>,
    cam: &BatchCamera,
    cfg: &LossConfig,
) -> Direction {
    let mut src = vec![src_depth.clone()];
    src.extend(src_levels.iter().cloned());
    let w = inverse_warp(Tensor::cat(src, 1), ref_depth.clone(), rot, trans, cam);
    let sampled_depth = w.sampled.clone().narrow(1, 0, 1);
    let diff = depth_diff(w.projected_depth, sampled_depth);
    let mut mask = w.in_view.clone();
    if cfg.occlusion_mask {
        mask = mask * diff.clone().lower_elem(cfg.d_n).float().detach();
    }
    let raw = level_error(ref_levels, |i| w.sampled.clone().narrow(1, 1 + 3 * i, 3), cfg.ssim_alpha);
    let photo_mask = match identity {
        Some(identity) => mask.clone() * auto_mask(raw.clone(), identity),
        None => mask.clone(),
    };
    let photo = if cfg.weight_photo_by_geometry { raw * (-diff.clone() + 1.0) } else { raw };
    Direction { photo, photo_mask, geo: masked_mean(diff, w.in_view), grid: w.grid, mask }
}

/// The photometric term and the fraction of pixels it counts on, each the
/// mean over the four directions. With `photometric_min_over_sources` the
/// two source-into-target directions count as one map (their per-pixel
/// minimum) of weight two.
fn photometric(fwd: [&Direction; 2], back: [&Direction; 2], cfg: &LossConfig) -> (Tensor<1>, Tensor<1>) {
    let one = |d: &Direction| (masked_mean(d.photo.clone(), d.photo_mask.clone()), d.photo_mask.clone().mean());
    // Summed in the order of earlier binaries (backward, then forward), so
    // that a default config's losses are theirs to the last bit.
    let ((p0, k0), (p1, k1)) = (one(back[0]), one(back[1]));
    let (mut photo, mut kept) = (p0 + p1, k0 + k1);
    if cfg.photometric_min_over_sources {
        let (err, mask) =
            min_over_sources(fwd[0].photo.clone(), fwd[0].photo_mask.clone(), fwd[1].photo.clone(), fwd[1].photo_mask.clone());
        kept = kept + mask.clone().mean() * 2.0;
        photo = photo + masked_mean(err, mask) * 2.0;
    } else {
        for d in fwd {
            let (p, k) = one(d);
            photo = photo + p;
            kept = kept + k;
        }
    }
    (photo / 4.0, (kept / 4.0).detach())
}

/// The loss images `(p, t, n)` scaled per snippet by `gain_target /
/// mean(t)`, clamped to `[1, MAX_GAIN]` (see [`LossConfig::gain_target`]);
/// unscaled when `gain_target` is 0.
fn gained(p: Tensor<4>, t: Tensor<4>, n: Tensor<4>, gain_target: f32) -> (Tensor<4>, Tensor<4>, Tensor<4>) {
    if gain_target <= 0.0 {
        return (p, t, n);
    }
    let [b, _, _, _] = t.dims();
    let mean = t.clone().mean_dims(&[1, 2, 3]).reshape([b, 1, 1, 1]);
    let g = (mean.clamp_min(EPS).recip() * gain_target).clamp(1.0, MAX_GAIN).detach();
    (p * g.clone(), t * g.clone(), n * g)
}

/// The sources the image terms compare (loss images and network inputs),
/// and the turned network inputs when those are not they (the equivariance
/// term's student).
struct Sources {
    prev: Tensor<4>,
    next: Tensor<4>,
    prev_in: Tensor<4>,
    next_in: Tensor<4>,
    student_in: Option<(Tensor<4>, Tensor<4>)>,
}

/// The batch's sources (turned, with rotation augmentation), or the sources
/// as filmed when [`LossConfig::photometric_on_turned`] is false.
fn sources(batch: &Batch, cfg: &LossConfig) -> Sources {
    match &batch.turns {
        Some(u) if !cfg.photometric_on_turned => Sources {
            prev: u.prev.clone(),
            next: u.next.clone(),
            prev_in: u.prev_in.clone(),
            next_in: u.next_in.clone(),
            student_in: Some((batch.prev_in.clone(), batch.next_in.clone())),
        },
        _ => Sources {
            prev: batch.prev.clone(),
            next: batch.next.clone(),
            prev_in: batch.prev_in.clone(),
            next_in: batch.next_in.clone(),
            student_in: None,
        },
    }
}

/// All loss terms of `batch` under `cfg`.
pub fn compute_losses(nets: &Nets, batch: &Batch, cfg: &LossConfig) -> LossTerms {
    let [b, _, _, _] = batch.target.dims();
    let turns = batch.turns.as_ref().filter(|_| cfg.rotation_equivariance > 0.0);
    let Sources { prev, next, prev_in, next_in, student_in } = sources(batch, cfg);
    // Depth of all three frames in one call (and of the coarse heads).
    let imgs_in = Tensor::cat(vec![prev_in.clone(), batch.target_in.clone(), next_in.clone()], 0);
    let depths = nets.depth.forward_images_all_levels(imgs_in);
    let split = |d: &Tensor<4>| [d.clone().narrow(0, 0, b), d.clone().narrow(0, b, b), d.clone().narrow(0, 2 * b, b)];
    let [d_p, d_t, d_n] = split(&depths[0]);
    // Forward [p,t,n], backward [n,p,t] and [p,n,t] in one call.
    let (pi, ti, ni) = (prev_in, batch.target_in.clone(), next_in);
    let mut first = vec![pi.clone(), ni.clone(), pi.clone()];
    let mut middle = vec![ti.clone(), pi, ni.clone()];
    let mut last = vec![ni, ti.clone(), ti.clone()];
    // The equivariance term's other side, [p, t, n] unturned (the teacher)
    // or turned (the student), rides in the same call as block 3: batch norm
    // then normalises teacher and student with the same statistics (a call
    // of its own would normalise the teacher with other statistics and hold
    // the student to that difference).
    if let Some(turns) = turns {
        let (p3, n3) = student_in.clone().unwrap_or((turns.prev_in.clone(), turns.next_in.clone()));
        first.push(p3);
        middle.push(ti);
        last.push(n3);
    }
    let pose = nets.pose.forward_images(Tensor::cat(first, 0), Tensor::cat(middle, 0), Tensor::cat(last, 0), true);
    let part2 = |t: Tensor<2>, k: usize| t.narrow(0, k * b, b);
    let part4 = |t: Tensor<4>, k: usize| t.narrow(0, k * b, b);
    let (r_tp, r_tn) = (part2(pose.rot(0), 0), part2(pose.rot(1), 0));
    let (r_pt, r_nt) = (part2(pose.rot(1), 1), part2(pose.rot(1), 2));
    let field0 = pose.translation_field(0);
    let field1 = pose.translation_field(1);
    let (t_tp, t_tn) = (part4(field0, 0), part4(field1.clone(), 0));
    let (t_pt, t_nt) = (part4(field1.clone(), 1), part4(field1, 2));
    let cam = &batch.cam;
    let (i_p, i_t, i_n) = gained(prev, batch.target.clone(), next, cfg.gain_target);
    let (i_p, i_t, i_n) = (&i_p, &i_t, &i_n);
    // Each frame at full resolution and blurred (the photometric levels), made once.
    let levels = |img: &Tensor<4>| {
        let mut v = vec![img.clone()];
        v.extend(cfg.photometric_blur.iter().map(|&k| box_blur(img.clone(), k)));
        v
    };
    let (l_p, l_t, l_n) = (levels(i_p), levels(i_t), levels(i_n));
    // The auto-mask's unwarped errors, one per source: L1 and SSIM are
    // symmetric, so `t ← s` and `s ← t` share one.
    let identity = |src: &[Tensor<4>]| cfg.auto_mask.then(|| level_error(&l_t, |i| src[i].clone(), cfg.ssim_alpha));
    let (id_p, id_n) = (identity(&l_p), identity(&l_n));
    // The four directions under depths `[D_p, D_t, D_n]`: forward `t ← p`,
    // `t ← n`, then backward `p ← t`, `n ← t`.
    let four = |[d_p, d_t, d_n]: &[Tensor<4>; 3]| {
        let fwd = [
            direction(&l_t, d_t, &l_p, d_p, so3_exp(r_tp.clone()), t_tp.clone(), id_p.clone(), cam, cfg),
            direction(&l_t, d_t, &l_n, d_n, so3_exp(r_tn.clone()), t_tn.clone(), id_n.clone(), cam, cfg),
        ];
        let back = [
            direction(&l_p, d_p, &l_t, d_t, so3_exp(r_pt.clone()), t_pt.clone(), id_p.clone(), cam, cfg),
            direction(&l_n, d_n, &l_t, d_t, so3_exp(r_nt.clone()), t_nt.clone(), id_n.clone(), cam, cfg),
        ];
        (fwd, back)
    };
    let disp = |d: &Tensor<4>| d.clone().clamp_min(EPS).recip();
    let smooth_of = if cfg.smoothness_order == 2 { smoothness_second_order } else { smoothness };
    let smooth_at = |[d_p, d_t, d_n]: &[Tensor<4>; 3]| {
        (smooth_of(disp(d_p), i_p.clone()) + smooth_of(disp(d_t), i_t.clone()) + smooth_of(disp(d_n), i_n.clone())) / 3.0
    };
    let full = [d_p, d_t, d_n];
    let (fwd, back) = four(&full);
    let (mut photo, kept) = photometric([&fwd[0], &fwd[1]], [&back[0], &back[1]], cfg);
    let mut smooth = smooth_at(&full);
    // The coarse heads' depths: photometric and smoothness only.
    for d in &depths[1..] {
        let coarse = split(d);
        let (f, bk) = four(&coarse);
        photo = photo + photometric([&f[0], &f[1]], [&bk[0], &bk[1]], cfg).0;
        smooth = smooth + smooth_at(&coarse);
    }
    let (photo, smooth) = (photo / depths.len() as f32, smooth / depths.len() as f32);
    let mut geo = back[0].geo.clone() + back[1].geo.clone();
    let mut cyc_r: Option<Tensor<1>> = None;
    let mut cyc_t: Option<Tensor<1>> = None;
    for (d, r_fw, t_fw, r_bw, t_bw) in [(&fwd[0], r_tp, t_tp, r_pt, t_pt), (&fwd[1], r_tn, t_tn, r_nt, t_nt)] {
        geo = geo + d.geo.clone();
        let [_, _, th, tw] = t_bw.dims();
        let t_bw_at = if th * tw == 1 { t_bw } else { sample(t_bw, d.grid.clone()) };
        let (cr, ct) = cycle_consistency(r_fw, t_fw, r_bw, t_bw_at, d.mask.clone());
        cyc_r = Some(cyc_r.map_or(cr.clone(), |a| a + cr));
        cyc_t = Some(cyc_t.map_or(ct.clone(), |a| a + ct));
    }
    let geo = geo / 4.0;
    let cyc_r = cyc_r.expect("two directions") / 2.0;
    let cyc_t = cyc_t.expect("two directions") / 2.0;
    let device = photo.device();
    let (mut sparse, mut rsmooth) = (Tensor::<1>::zeros([1], &device), Tensor::<1>::zeros([1], &device));
    for s in 0..2 {
        if let Some(r) = pose.residual(s) {
            // Slot 0: forward t→p only (rows 0..b); slot 1: t→n, p→t, n→t
            // (rows 0..3b; the teacher's rows after them are left out).
            let r = if s == 0 { r.narrow(0, 0, b) } else { r.narrow(0, 0, 3 * b) };
            let (sp, sm) = residual_prior(r);
            sparse = sparse + sp;
            rsmooth = rsmooth + sm;
        }
    }
    let equi = match turns {
        Some(turns) => {
            // Teacher (without gradient) and student: blocks 3 and 0, or 0 and 3.
            let (teacher, student) = if student_in.is_some() { (0, 3) } else { (3, 0) };
            let term = |a: &Tensor<2>, s: usize| {
                rotation_equivariance(a.clone(), part2(pose.rot(s), teacher).detach(), part2(pose.rot(s), student))
            };
            (term(&turns.prev_turn, 0) + term(&turns.next_turn, 1)) / 2.0
        }
        None => Tensor::<1>::zeros([1], &device),
    };
    let (t_p0, t_n0) = (part2(pose.trans(0), 0), part2(pose.trans(1), 0));
    let steps = step_length_consistency(t_p0.clone(), t_n0.clone());
    let velocity = constant_velocity_consistency(t_p0, t_n0);
    let total = photo.clone() * cfg.photometric
        + smooth.clone() * cfg.smoothness
        + geo.clone() * cfg.geometry
        + cyc_r.clone() * cfg.cycle_rotation
        + cyc_t.clone() * cfg.cycle_translation
        + sparse.clone() * cfg.residual_sparsity
        + rsmooth.clone() * cfg.residual_smoothness
        + equi.clone() * cfg.rotation_equivariance
        + steps.clone() * cfg.step_length
        + velocity.clone() * cfg.constant_velocity;
    LossTerms {
        total,
        photometric: photo,
        smoothness: smooth,
        geometry: geo,
        cycle_rotation: cyc_r,
        cycle_translation: cyc_t,
        residual_sparsity: sparse,
        residual_smoothness: rsmooth,
        kept_fraction: kept,
        equivariance: equi,
        step_length: steps,
        constant_velocity: velocity,
    }
}

#[cfg(test)]
mod tests {
    use dpvo_core::Preset;

    use super::*;
    use crate::commands::bench::train_step::random_batch;
    use crate::learn::flex_ops::with_reference_ops;
    use crate::learn::model::{DepthNet, PoseNet};

    /// The step with the kernels of [`crate::learn::flex_ops`] (box mean, grid
    /// sampling, the convolutions' weight gradient) is the step with the Burn
    /// operations they replace: on a fixed batch, every loss
    /// term within 1e-5 relative and the gradient of every layer's weight
    /// within 1e-4 of its largest entry. The default config exercises every
    /// path through the kernels: both photometric levels, geometry, the
    /// residual field (sampled at the warp's grid) and the cycle terms.
    #[test]
    fn training_kernels_give_the_step_of_the_reference_operations() {
        let device = Device::flex().autodiff();
        let spec = NetSpec { width: 64, height: 32, ..NetSpec::preset(Preset::Tiny) };
        device.seed(3);
        let nets = Nets { depth: DepthNet::new(&spec, &device), pose: PoseNet::new(&spec, &device) };
        let batch = random_batch(&spec, 2, &device);
        let cfg = LossConfig::default();
        let fast = compute_losses(&nets, &batch, &cfg);
        let reference = with_reference_ops(|| compute_losses(&nets, &batch, &cfg));
        for ((name, a), b) in TERMS.iter().zip(fast.values()).zip(reference.values()) {
            assert!((a - b).abs() <= 1e-5 * b.abs().max(1e-3), "{name}: {a} against {b}");
        }
        let (g, g_ref) = (fast.total.backward(), with_reference_ops(|| reference.total.backward()));
        let field = nets.pose.field.as_ref().expect("the default spec has the residual field");
        let weights = [
            ("depth.enc.stem", nets.depth.stem.conv.weight.val()),
            ("depth.dec.disp", nets.depth.disp.weight.val()),
            ("pose.enc.conv1", nets.pose.enc[0].conv.weight.val()),
            ("pose.enc.conv5_1", nets.pose.enc[7].conv.weight.val()),
            ("pose.head", nets.pose.head.weight.val()),
            ("pose.dec.field", field.weight.val()),
        ];
        for (name, w) in weights {
            let (a, b) = (w.grad(&g).expect("gradient"), w.grad(&g_ref).expect("gradient"));
            let scale: f32 = b.clone().abs().max().into_scalar();
            let diff: f32 = (a - b).abs().max().into_scalar();
            assert!(scale > 0.0 && diff <= 1e-4 * scale, "{name}: gradients differ by {diff} (largest {scale})");
        }
    }
}
