//! Direct photometric alignment: PoseNet's frame-to-frame motion refined by
//! Levenberg–Marquardt on the brightness error of one frame warped into the
//! other through DepthNet's depth — the loss the networks were trained on,
//! minimised at run time for the one pair at hand.
//!
//! # Why
//! PoseNet under-turns: on held-out sequences it gives a third of the true yaw
//! in the street's turns (`docs/training.md`, section "Rotation: PoseNet
//! under-turns"), and rotation drift dominates the trajectory error. Rotation
//! is the part of the motion that direct alignment recovers best, because the
//! warp of a rotation does not depend on depth.
//!
//! # What is minimised
//! `M = T_{ref←cur}` maps points in the current camera to the reference camera
//! (`X_r = R·X_c + t`, network units). For every pixel `p` of the current frame
//! with depth `D(p)`, `X_c = D(p)·K⁻¹·p̃` and the residual is
//! `r(p) = I_ref(π(M·X_c)) − I_cur(p)`, with `I` the mean of R, G and B over
//! 255, both frames scaled by `0.5 / mean(I_cur)` ([`AlignConfig::normalise`]),
//! and `π` the pinhole projection with the image's [`Intrinsics`] (continuous
//! pixel coordinates). The cost is the mean Huber norm of `r` (threshold
//! [`AlignConfig::huber`]) over pixels whose warp stays one pixel inside the
//! reference image and in front of its camera.
//!
//! Updates rotate about the current camera's centre and then step:
//! `R ← exp(ω)·R`, `t ← t + v`, so that a rotation-only step leaves the
//! network's translation as it was. `ξ = (v, ω)` is solved from the
//! damped normal equations `(H + λ·diag H)·ξ = −g` (IRLS weights of the
//! Huber norm; `H`, `g` accumulated in f64 over f32 per-pixel terms). A step
//! that does not lower the cost is undone and `λ` grows tenfold; an accepted one
//! divides `λ` by ten. Coarse to fine over an image pyramid of [`LEVELS`]
//! levels (2×2 means, depth as the inverse of the mean inverse depth), so that
//! turns of several pixels at full resolution start inside the basin.
//!
//! By default only the rotation moves on the coarse levels and the
//! translation joins at full resolution ([`AlignConfig::translation_levels`]):
//! with a narrow field of view a yaw and a sideways step move a coarse image
//! almost alike, and freeing the translation there traded one for the other
//! on the dark tunnel sequences (`docs/training.md`, section "Photometric
//! refinement", has the sweep that chose the defaults on the validation
//! sequences).
//!
//! # When the network's motion is kept
//! The result is the network's motion unchanged unless, at full resolution,
//! the refined motion has a lower cost (by [`AlignConfig::min_gain`] at
//! least, relative), enough pixels stay in view
//! ([`AlignConfig::min_pixels`]) and its rotation is within
//! [`AlignConfig::max_rotation_change`] of the network's. So a refinement can
//! only replace a motion by one that explains the pair better.
//!
//! # Memory
//! All images live in one caller-provided byte buffer
//! ([`PhotometricAlign::scratch_bytes`]): per level, the reference and current
//! intensity images and the current depth, f32.

use nalgebra::{Isometry3, Matrix3, Matrix6, Translation3, UnitQuaternion, Vector3, Vector6};

use crate::error::{Error, Result};
use crate::flash_image::Intrinsics;

/// Pyramid levels at most (full resolution first); fewer when a level would be
/// smaller than [`MIN_LEVEL_WIDTH`] × [`MIN_LEVEL_HEIGHT`].
pub const LEVELS: usize = 3;
/// A level narrower than this is not built.
pub const MIN_LEVEL_WIDTH: usize = 16;
/// A level lower than this is not built.
pub const MIN_LEVEL_HEIGHT: usize = 8;

/// The alignment's settings. [`AlignConfig::DEFAULT`] is what the flash image's
/// [`crate::flash_image::FLAG_POSE_PHOTOMETRIC_REFINE`] flag means; host and
/// device use it, so their trajectories stay identical.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AlignConfig {
    /// LM iterations per level, full resolution first (0 skips a level).
    pub iterations: [u8; LEVELS],
    /// Huber threshold on the intensity residual (intensities in `[0, 1]`).
    pub huber: f32,
    /// Initial LM damping `λ`.
    pub damping: f64,
    /// Share of a level's pixels that must stay in view for a cost to count.
    pub min_pixels: f32,
    /// Largest accepted change of the rotation against the network's, radians.
    pub max_rotation_change: f64,
    /// Whether both frames' intensities are scaled by `0.5 / mean` of the
    /// current frame's, so that [`AlignConfig::huber`] is relative to the
    /// scene's brightness (a dark tunnel and a sunlit street alike).
    pub normalise: bool,
    /// Levels, counted from the finest, on which the translation is refined
    /// with the rotation; on the coarser ones only the rotation moves, and 0
    /// keeps the network's translation throughout.
    pub translation_levels: u8,
    /// Smallest relative drop of the full-resolution cost, `1 − after/before`,
    /// for the refined motion to replace the network's. 0 takes any drop; a
    /// margin keeps the network's motion where the refinement only fits noise
    /// (dark frames, where a lower cost need not mean a truer motion; the
    /// default's 5 % was chosen on the validation sequences, `docs/training.md`,
    /// section "The refinement's acceptance margin").
    pub min_gain: f32,
}

impl AlignConfig {
    /// The settings of the flash-image flag.
    pub const DEFAULT: AlignConfig = AlignConfig {
        iterations: [4, 6, 8],
        huber: 0.2,
        damping: 1e-3,
        min_pixels: 0.25,
        max_rotation_change: 0.15,
        normalise: true,
        translation_levels: 1,
        min_gain: 0.05,
    };
}

impl Default for AlignConfig {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// What one [`PhotometricAlign::refine`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AlignReport {
    /// Mean Huber cost of the network's motion at full resolution (NaN when
    /// too few pixels were in view).
    pub cost_before: f32,
    /// Mean Huber cost of the returned motion at full resolution.
    pub cost_after: f32,
    /// Pixels in view for the returned motion, full resolution.
    pub pixels: u32,
    /// LM steps accepted over all levels.
    pub steps: u32,
    /// Whether the refined motion replaced the network's.
    pub refined: bool,
}

/// One pyramid level's size and offset into the scratch (f32 elements).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
struct Level {
    width: usize,
    height: usize,
    offset: usize,
}

impl Level {
    fn len(&self) -> usize {
        self.width * self.height
    }
}

/// The pyramid of an image size: levels and the f32 elements they need.
fn pyramid(width: usize, height: usize) -> ([Level; LEVELS], usize, usize) {
    let mut levels = [Level::default(); LEVELS];
    let (mut w, mut h, mut offset, mut n) = (width, height, 0, 0);
    while n < LEVELS && w >= MIN_LEVEL_WIDTH && h >= MIN_LEVEL_HEIGHT {
        levels[n] = Level { width: w, height: h, offset };
        offset += 3 * w * h;
        n += 1;
        w /= 2;
        h /= 2;
    }
    (levels, n, offset)
}

/// Sums of one evaluation of the cost at a pose.
#[derive(Debug, Clone, Copy)]
struct Normal {
    h: Matrix6<f64>,
    g: Vector6<f64>,
    cost: f64,
    pixels: u32,
}

/// Photometric alignment bound to its scratch buffer: see the [module docs](self).
#[derive(Debug)]
pub struct PhotometricAlign<'a> {
    scratch: &'a mut [f32],
    levels: [Level; LEVELS],
    n_levels: usize,
    intrinsics: Intrinsics,
    config: AlignConfig,
}

impl<'a> PhotometricAlign<'a> {
    /// Scratch bytes for frames of `width × height` (3 f32 images per level,
    /// plus 3 bytes so that any start address can be aligned to 4).
    pub fn scratch_bytes(width: usize, height: usize) -> usize {
        4 * pyramid(width, height).2 + 3
    }

    /// Binds the alignment for `width × height` frames with `intrinsics` at
    /// that resolution. Fails with [`Error::ArenaTooSmall`] when `scratch` is
    /// shorter than [`PhotometricAlign::scratch_bytes`], [`Error::BadSpec`]
    /// when the frame is smaller than one level or the intrinsics are not
    /// finite with positive focal lengths.
    pub fn new(intrinsics: Intrinsics, width: usize, height: usize, scratch: &'a mut [u8]) -> Result<PhotometricAlign<'a>> {
        let (levels, n_levels, floats) = pyramid(width, height);
        if n_levels == 0 {
            return Err(Error::BadSpec("frame smaller than the alignment's coarsest level"));
        }
        let Intrinsics { fx, fy, cx, cy } = intrinsics;
        if !(fx > 0.0 && fy > 0.0 && fx.is_finite() && fy.is_finite() && cx.is_finite() && cy.is_finite()) {
            return Err(Error::BadSpec("intrinsics"));
        }
        let got = scratch.len();
        let (_, aligned, _) = bytemuck::pod_align_to_mut::<u8, f32>(scratch);
        if aligned.len() < floats {
            return Err(Error::ArenaTooSmall { needed: 4 * floats + 3, got });
        }
        let scratch = &mut aligned[..floats];
        Ok(PhotometricAlign { scratch, levels, n_levels, intrinsics, config: AlignConfig::DEFAULT })
    }

    /// The settings in use ([`AlignConfig::DEFAULT`] unless changed).
    pub fn config(&self) -> &AlignConfig {
        &self.config
    }

    /// Replaces the settings (for experiments; the flash-image flag means the default).
    pub fn set_config(&mut self, config: AlignConfig) {
        self.config = config;
    }

    /// Refines `motion` (`T_{ref←cur}`, see the module docs) for the reference
    /// and current RGB frames (interleaved, `3·width·height` bytes) and the
    /// current frame's depth (`width·height`, network units; pixels that are
    /// not finite and positive are skipped). Fails only with
    /// [`Error::BadLength`] on buffers of the wrong length.
    pub fn refine(
        &mut self,
        reference: &[u8],
        current: &[u8],
        depth: &[f32],
        motion: &Isometry3<f64>,
    ) -> Result<(Isometry3<f64>, AlignReport)> {
        let full = self.levels[0];
        if reference.len() != 3 * full.len() {
            return Err(Error::BadLength("alignment reference frame"));
        }
        if current.len() != 3 * full.len() {
            return Err(Error::BadLength("alignment current frame"));
        }
        if depth.len() != full.len() {
            return Err(Error::BadLength("alignment depth"));
        }
        self.build_pyramid(reference, current, depth);

        let mut pose = *motion;
        let mut steps = 0u32;
        // The full-resolution evaluation at the final pose (the last level run).
        let mut after = None;
        for l in (0..self.n_levels).rev() {
            let mut lambda = self.config.damping;
            let Some(mut at) = self.evaluate(l, &pose, true) else { continue };
            let free = l < self.config.translation_levels as usize;
            for _ in 0..self.config.iterations[l] {
                let Some(xi) = self.solve(&at, lambda, free) else { break };
                let candidate = increment(&xi, &pose);
                match self.evaluate(l, &candidate, true) {
                    Some(next) if next.cost < at.cost => {
                        pose = candidate;
                        at = next;
                        lambda = (lambda * 0.1).max(1e-9);
                        steps += 1;
                    }
                    _ => lambda *= 10.0,
                }
            }
            if l == 0 {
                after = Some(at);
            }
        }

        let before = self.evaluate(0, motion, false);
        let rotation_change = (pose.rotation * motion.rotation.inverse()).angle();
        let finite = pose.translation.vector.iter().chain(pose.rotation.coords.iter()).all(|v| v.is_finite());
        let cost = |n: &Option<Normal>| n.as_ref().map_or(f32::NAN, |n| n.cost as f32);
        let refined = match (&before, &after) {
            (Some(b), Some(a)) => {
                finite && a.cost < b.cost * (1.0 - f64::from(self.config.min_gain)) && rotation_change <= self.config.max_rotation_change
            }
            _ => false,
        };
        let chosen = if refined { &after } else { &before };
        let report = AlignReport {
            cost_before: cost(&before),
            cost_after: cost(chosen),
            pixels: chosen.as_ref().map_or(0, |n| n.pixels),
            steps,
            refined,
        };
        Ok((if refined { pose } else { *motion }, report))
    }

    /// Intensity and depth pyramids into the scratch.
    fn build_pyramid(&mut self, reference: &[u8], current: &[u8], depth: &[f32]) {
        let full = self.levels[0];
        let n = full.len();
        let base = &mut self.scratch[full.offset..full.offset + 3 * n];
        let (ref0, rest) = base.split_at_mut(n);
        let (cur0, dep0) = rest.split_at_mut(n);
        let gray = |rgb: &[u8], out: &mut [f32]| {
            for (o, px) in out.iter_mut().zip(rgb.chunks_exact(3)) {
                *o = (px[0] as f32 + px[1] as f32 + px[2] as f32) * (1.0 / 765.0);
            }
        };
        gray(reference, ref0);
        gray(current, cur0);
        if self.config.normalise {
            let mean = cur0.iter().map(|&v| v as f64).sum::<f64>() / n as f64;
            let k = if mean > 1e-6 { (0.5 / mean) as f32 } else { 1.0 };
            ref0.iter_mut().chain(cur0.iter_mut()).for_each(|v| *v *= k);
        }
        for (o, &d) in dep0.iter_mut().zip(depth) {
            *o = if d.is_finite() && d > 0.0 { d } else { 0.0 };
        }
        for l in 1..self.n_levels {
            let (fine, coarse) = (self.levels[l - 1], self.levels[l]);
            let (head, tail) = self.scratch.split_at_mut(coarse.offset);
            let src = &head[fine.offset..fine.offset + 3 * fine.len()];
            let dst = &mut tail[..3 * coarse.len()];
            for plane in 0..3 {
                let s = &src[plane * fine.len()..(plane + 1) * fine.len()];
                let d = &mut dst[plane * coarse.len()..(plane + 1) * coarse.len()];
                halve(s, fine.width, d, coarse.width, coarse.height, plane == 2);
            }
        }
    }

    /// The cost, gradient and Gauss–Newton matrix at `pose` on level `l`
    /// (the cost alone, `h` and `g` zero, unless `normal`; the cost is the
    /// same to the bit either way); `None` when fewer than
    /// [`AlignConfig::min_pixels`] pixels are in view.
    fn evaluate(&self, l: usize, pose: &Isometry3<f64>, normal: bool) -> Option<Normal> {
        let lv = self.levels[l];
        let (w, h) = (lv.width, lv.height);
        let n = lv.len();
        let plane = &self.scratch[lv.offset..lv.offset + 3 * n];
        let (reference, cur, depth) = (&plane[..n], &plane[n..2 * n], &plane[2 * n..]);
        let s = 1.0 / (1u32 << l) as f32;
        let (fx, fy, cx, cy) = (self.intrinsics.fx * s, self.intrinsics.fy * s, self.intrinsics.cx * s, self.intrinsics.cy * s);
        let r: Matrix3<f32> = pose.rotation.to_rotation_matrix().matrix().cast();
        let t: Vector3<f32> = pose.translation.vector.cast();
        let huber = self.config.huber;
        let (mut hm, mut g, mut cost, mut pixels) = (Matrix6::<f64>::zeros(), Vector6::<f64>::zeros(), 0f64, 0u32);
        let (xmax, ymax) = ((w - 2) as f32, (h - 2) as f32);
        for v in 0..h {
            for u in 0..w {
                let d = depth[v * w + u];
                if d <= 0.0 {
                    continue;
                }
                let xc = Vector3::new((u as f32 + 0.5 - cx) / fx * d, (v as f32 + 0.5 - cy) / fy * d, d);
                let rx = r * xc;
                let x = rx + t;
                if x.z <= 1e-3 {
                    continue;
                }
                let iz = 1.0 / x.z;
                // Index coordinates of the warped pixel centre.
                let (xi, yi) = (fx * x.x * iz + cx - 0.5, fy * x.y * iz + cy - 0.5);
                if !(xi >= 1.0 && yi >= 1.0 && xi < xmax && yi < ymax) {
                    continue;
                }
                let res = bilinear(reference, w, xi, yi) - cur[v * w + u];
                let a = res.abs();
                let (weight, rho) = if a <= huber { (1.0, 0.5 * res * res) } else { (huber / a, huber * (a - 0.5 * huber)) };
                cost += rho as f64;
                pixels += 1;
                if !normal {
                    continue;
                }
                let gx = 0.5 * (bilinear(reference, w, xi + 1.0, yi) - bilinear(reference, w, xi - 1.0, yi));
                let gy = 0.5 * (bilinear(reference, w, xi, yi + 1.0) - bilinear(reference, w, xi, yi - 1.0));
                let jv = Vector3::new(gx * fx * iz, gy * fy * iz, -(gx * fx * x.x + gy * fy * x.y) * iz * iz);
                // d(exp(ω)·R·X_c)/dω = −[R·X_c]×, so J_ω = (R·X_c) × J_v.
                let jw = rx.cross(&jv);
                let j = Vector6::new(jv.x, jv.y, jv.z, jw.x, jw.y, jw.z).cast::<f64>();
                let wf = weight as f64;
                hm += j * j.transpose() * wf;
                g += j * (wf * res as f64);
            }
        }
        if (pixels as f32) < self.config.min_pixels * n as f32 || pixels == 0 {
            return None;
        }
        let k = 1.0 / pixels as f64;
        Some(Normal { h: hm * k, g: g * k, cost: cost * k, pixels })
    }

    /// The damped step `ξ = −(H + λ·diag H)⁻¹·g`; only the rotation block
    /// unless `translation`. `None` when the system is singular.
    fn solve(&self, at: &Normal, lambda: f64, translation: bool) -> Option<Vector6<f64>> {
        let mut h = at.h;
        for i in 0..6 {
            h[(i, i)] *= 1.0 + lambda;
            h[(i, i)] += 1e-12;
        }
        if translation {
            let xi = h.cholesky()?.solve(&(-at.g));
            return xi.iter().all(|v| v.is_finite()).then_some(xi);
        }
        let hr: Matrix3<f64> = h.fixed_view::<3, 3>(3, 3).into_owned();
        let gr: Vector3<f64> = at.g.fixed_rows::<3>(3).into_owned();
        let w = hr.cholesky()?.solve(&(-gr));
        let xi = Vector6::new(0.0, 0.0, 0.0, w.x, w.y, w.z);
        xi.iter().all(|v| v.is_finite()).then_some(xi)
    }
}

/// The step `ξ = (v, ω)` applied to `pose`: `R ← exp(ω)·R`, `t ← t + v`.
fn increment(xi: &Vector6<f64>, pose: &Isometry3<f64>) -> Isometry3<f64> {
    let turn = UnitQuaternion::from_scaled_axis(Vector3::new(xi[3], xi[4], xi[5]));
    let t = pose.translation.vector + Vector3::new(xi[0], xi[1], xi[2]);
    Isometry3::from_parts(Translation3::from(t), turn * pose.rotation)
}

/// Bilinear sample of a `width`-wide image at index coordinates `(x, y)`,
/// which the caller keeps in `[0, width − 1) × [0, height − 1)`.
fn bilinear(img: &[f32], width: usize, x: f32, y: f32) -> f32 {
    let (x0, y0) = (x as usize, y as usize);
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let i = y0 * width + x0;
    let top = img[i] + fx * (img[i + 1] - img[i]);
    let bottom = img[i + width] + fx * (img[i + width + 1] - img[i + width]);
    top + fy * (bottom - top)
}

/// 2×2 block means of `src` (`src_w` wide) into `dst` (`w × h`); for depth,
/// the inverse of the mean inverse depth over the block's valid (positive)
/// pixels, 0 when none is valid.
fn halve(src: &[f32], src_w: usize, dst: &mut [f32], w: usize, h: usize, depth: bool) {
    for v in 0..h {
        for u in 0..w {
            let i = 2 * v * src_w + 2 * u;
            let block = [src[i], src[i + 1], src[i + src_w], src[i + src_w + 1]];
            dst[v * w + u] = if depth {
                let (sum, n) = block.iter().filter(|&&d| d > 0.0).fold((0f32, 0u32), |(s, n), &d| (s + 1.0 / d, n + 1));
                if n == 0 {
                    0.0
                } else {
                    n as f32 / sum
                }
            } else {
                0.25 * (block[0] + block[1] + block[2] + block[3])
            };
        }
    }
}
