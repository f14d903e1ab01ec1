//! Depth metrics as the community computes them (Eigen et al.; the
//! monodepth/SfMLearner evaluation), and KITTI depth PNG files (docs/design.md §6).
//!
//! Per image, with depths in metres:
//! 1. valid pixels: `min < gt < max` (and inside the Garg crop when asked:
//!    rows `[⌊0.40810811 h⌋, ⌊0.99189189 h⌋)`, columns `[⌊0.03594771 w⌋, ⌊0.96405229 w⌋)`);
//! 2. median scaling (unless disabled): `pred ← pred · median(gt) / median(pred)`
//!    over the valid pixels;
//! 3. `pred` clamped to `[min, max]`;
//! 4. AbsRel `mean |gt−pred|/gt`, SqRel `mean (gt−pred)²/gt`, RMSE
//!    `√mean (gt−pred)²` (m), RMSE log `√mean (ln gt − ln pred)²`, and δ < 1.25ᵏ,
//!    `k = 1, 2, 3`, the fraction with `max(gt/pred, pred/gt) < 1.25ᵏ`.
//!
//! The metrics of a set of images are the means of the per-image metrics.
//! Depth files: 16-bit grayscale PNG, value = metres × 256, 0 = no value.

use std::collections::BTreeSet;
use std::path::Path;

use image::DynamicImage;
use rayon::prelude::*;
use serde::Serialize;

use super::EvalError;
use crate::atomic_write::write_atomic;

/// A depth map in metres, row-major, `0` where there is no value.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthImage {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// `width × height` depths, metres.
    pub data: Vec<f32>,
}

/// Settings of the depth evaluation (defaults: 1e-3 m, 80 m, median scaling, no crop).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthOptions {
    /// Smallest valid ground-truth depth (exclusive) and lower clamp of the prediction, m.
    pub min_m: f32,
    /// Largest valid ground-truth depth (exclusive) and upper clamp of the prediction, m.
    pub max_m: f32,
    /// Scale each prediction by `median(gt) / median(pred)` (monocular methods).
    pub median_scaling: bool,
    /// Keep only the crop of Garg et al. (KITTI Eigen split).
    pub garg_crop: bool,
}

impl Default for DepthOptions {
    fn default() -> Self {
        DepthOptions { min_m: 1e-3, max_m: 80.0, median_scaling: true, garg_crop: false }
    }
}

/// Metrics of one image, or means over several.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DepthMetrics {
    /// Mean absolute relative error.
    pub abs_rel: f64,
    /// Mean squared relative error, m.
    pub sq_rel: f64,
    /// Root mean square error, m.
    pub rmse: f64,
    /// Root mean square error of the natural logarithms.
    pub rmse_log: f64,
    /// Fraction of pixels with `max(gt/pred, pred/gt) < 1.25`.
    pub a1: f64,
    /// Same with `1.25²`.
    pub a2: f64,
    /// Same with `1.25³`.
    pub a3: f64,
    /// Valid pixels (summed over images for a mean).
    pub valid_pixels: usize,
    /// The median-scaling factor applied (1 without; mean over images for a mean).
    pub scale: f64,
}

impl DepthMetrics {
    /// The per-image mean of `all` (`None` when empty).
    pub fn mean(all: &[DepthMetrics]) -> Option<DepthMetrics> {
        if all.is_empty() {
            return None;
        }
        let n = all.len() as f64;
        let m = |f: fn(&DepthMetrics) -> f64| all.iter().map(f).sum::<f64>() / n;
        Some(DepthMetrics {
            abs_rel: m(|d| d.abs_rel),
            sq_rel: m(|d| d.sq_rel),
            rmse: m(|d| d.rmse),
            rmse_log: m(|d| d.rmse_log),
            a1: m(|d| d.a1),
            a2: m(|d| d.a2),
            a3: m(|d| d.a3),
            valid_pixels: all.iter().map(|d| d.valid_pixels).sum(),
            scale: m(|d| d.scale),
        })
    }
}

/// The Garg crop rectangle `(row0, row1, col0, col1)`, half-open.
pub fn garg_crop(w: usize, h: usize) -> (usize, usize, usize, usize) {
    let (wf, hf) = (w as f64, h as f64);
    ((0.40810811 * hf) as usize, (0.99189189 * hf) as usize, (0.03594771 * wf) as usize, (0.96405229 * wf) as usize)
}

fn median(v: &mut [f64]) -> f64 {
    let n = v.len();
    let (_, hi, _) = v.select_nth_unstable_by(n / 2, f64::total_cmp);
    let hi = *hi;
    if n % 2 == 1 {
        hi
    } else {
        let lo = v[..n / 2].iter().copied().fold(f64::NEG_INFINITY, f64::max);
        0.5 * (lo + hi)
    }
}

/// Metrics of one prediction against one ground truth, both `w × h` row-major
/// in metres (see the module docs). `None` when no ground-truth pixel is valid.
/// Non-finite predictions make the metrics NaN.
///
/// # Panics
/// When `gt` or `pred` does not hold `w × h` values.
pub fn depth_metrics(gt: &[f32], pred: &[f32], w: usize, h: usize, opts: &DepthOptions) -> Option<DepthMetrics> {
    assert_eq!(gt.len(), w * h, "ground truth is not {w}×{h}");
    assert_eq!(pred.len(), w * h, "prediction is not {w}×{h}");
    let (r0, r1, c0, c1) = if opts.garg_crop { garg_crop(w, h) } else { (0, h, 0, w) };
    let (mut g, mut p) = (Vec::new(), Vec::new());
    for y in r0..r1.min(h) {
        for x in c0..c1.min(w) {
            let (gv, pv) = (gt[y * w + x], pred[y * w + x]);
            if gv > opts.min_m && gv < opts.max_m {
                g.push(f64::from(gv));
                p.push(f64::from(pv));
            }
        }
    }
    if g.is_empty() {
        return None;
    }
    let mut scale = 1.0;
    if opts.median_scaling {
        let ratio = median(&mut g.clone()) / median(&mut p.clone());
        if ratio.is_finite() && ratio > 0.0 {
            scale = ratio;
        }
    }
    let (lo, hi) = (f64::from(opts.min_m), f64::from(opts.max_m));
    let n = g.len() as f64;
    let (mut abs_rel, mut sq_rel, mut sq, mut sq_log) = (0.0, 0.0, 0.0, 0.0);
    let mut a = [0usize; 3];
    let th = [1.25, 1.25f64.powi(2), 1.25f64.powi(3)];
    for (&gv, &pv) in g.iter().zip(&p) {
        let pv = (pv * scale).clamp(lo, hi);
        let d = gv - pv;
        abs_rel += d.abs() / gv;
        sq_rel += d * d / gv;
        sq += d * d;
        sq_log += (gv.ln() - pv.ln()).powi(2);
        let t = (gv / pv).max(pv / gv);
        for k in 0..3 {
            a[k] += usize::from(t < th[k]);
        }
    }
    let frac = |c: usize| c as f64 / n;
    Some(DepthMetrics {
        abs_rel: abs_rel / n,
        sq_rel: sq_rel / n,
        rmse: (sq / n).sqrt(),
        rmse_log: (sq_log / n).sqrt(),
        a1: frac(a[0]),
        a2: frac(a[1]),
        a3: frac(a[2]),
        valid_pixels: g.len(),
        scale,
    })
}

/// Bilinear resize of a `sw × sh` map to `dw × dh`, with pixel centres at
/// `i + 0.5` and edges clamped (OpenCV's `INTER_LINEAR`).
pub fn resize_bilinear(src: &[f32], sw: usize, sh: usize, dw: usize, dh: usize) -> Vec<f32> {
    assert_eq!(src.len(), sw * sh);
    let axis = |d: usize, s: usize| -> Vec<(usize, usize, f32)> {
        let r = s as f64 / d as f64;
        (0..d)
            .map(|i| {
                let x = ((i as f64 + 0.5) * r - 0.5).clamp(0.0, (s - 1) as f64);
                let x0 = x.floor() as usize;
                (x0, (x0 + 1).min(s - 1), (x - x0 as f64) as f32)
            })
            .collect()
    };
    let (xs, ys) = (axis(dw, sw), axis(dh, sh));
    let mut out = Vec::with_capacity(dw * dh);
    for &(y0, y1, fy) in &ys {
        let (ra, rb) = (&src[y0 * sw..(y0 + 1) * sw], &src[y1 * sw..(y1 + 1) * sw]);
        for &(x0, x1, fx) in &xs {
            let top = ra[x0] + (ra[x1] - ra[x0]) * fx;
            let bot = rb[x0] + (rb[x1] - rb[x0]) * fx;
            out.push(top + (bot - top) * fy);
        }
    }
    out
}

/// Reads a KITTI depth PNG (16-bit grayscale, metres × 256, 0 = no value).
pub fn read_depth_png(path: &Path) -> Result<DepthImage, EvalError> {
    let img = image::ImageReader::open(path)
        .map_err(|e| EvalError::file(path, format!("cannot open: {e}")))?
        .with_guessed_format()
        .map_err(|e| EvalError::file(path, format!("cannot read: {e}")))?
        .decode()
        .map_err(|e| EvalError::file(path, format!("not a readable PNG: {e}")))?;
    let DynamicImage::ImageLuma16(buf) = img else {
        return Err(EvalError::file(path, format!("expected a 16-bit grayscale PNG (metres × 256), found {:?}", img.color())));
    };
    let (w, h) = buf.dimensions();
    let data = buf.into_raw().into_iter().map(|v| f32::from(v) / 256.0).collect();
    Ok(DepthImage { width: w as usize, height: h as usize, data })
}

/// Encodes depths (metres) as a KITTI depth PNG: the core's
/// [`depth_to_u16`](dpvo_core::pipeline::depth_to_u16) — `round(d × 256)`
/// clamped to `1..=65535` where `d > 0` is finite, else 0 (no value) — then
/// the core's depth PNG writer, as `dpvo run` writes its depth maps
/// ([`dpvo_firmware_sim::report::encode_depth_png`]).
pub fn encode_depth_png(depth: &[f32], w: usize, h: usize) -> anyhow::Result<Vec<u8>> {
    anyhow::ensure!(depth.len() == w * h, "{} depth values for a {w}×{h} image", depth.len());
    let raw: Vec<u16> = depth.iter().map(|&d| dpvo_core::pipeline::depth_to_u16(d)).collect();
    Ok(dpvo_firmware_sim::report::encode_depth_png(&raw, w as u32, h as u32)?)
}

/// Writes a KITTI depth PNG atomically (see [`encode_depth_png`]).
pub fn write_depth_png(path: &Path, depth: &[f32], w: usize, h: usize) -> anyhow::Result<()> {
    write_atomic(path, &encode_depth_png(depth, w, h)?)
}

/// Result of [`evaluate_depth_dirs`].
#[derive(Debug, Clone)]
pub struct DepthReport {
    /// Mean over the evaluated images.
    pub mean: DepthMetrics,
    /// Per image: file name and metrics, in name order.
    pub per_image: Vec<(String, DepthMetrics)>,
    /// Ground-truth images skipped because no pixel was valid.
    pub skipped: Vec<String>,
    /// Predictions resized to the ground truth's size.
    pub resized: usize,
    /// Predictions without ground truth (ignored).
    pub unmatched_predictions: usize,
}

impl DepthReport {
    /// Exactly the keys of docs/design.md §7.
    pub fn summary_json(&self) -> serde_json::Value {
        let m = &self.mean;
        serde_json::json!({
            "abs_rel": m.abs_rel, "sq_rel": m.sq_rel, "rmse": m.rmse, "rmse_log": m.rmse_log,
            "a1": m.a1, "a2": m.a2, "a3": m.a3, "images": self.per_image.len(),
        })
    }
}

/// The `.png` file names in `dir` (not hidden, plain files), sorted.
pub fn png_names(dir: &Path) -> Result<BTreeSet<String>, EvalError> {
    let rd = std::fs::read_dir(dir).map_err(|e| EvalError::file(dir, format!("cannot read directory: {e}")))?;
    let mut out = BTreeSet::new();
    for e in rd {
        let e = e.map_err(|e| EvalError::file(dir, format!("cannot read directory: {e}")))?;
        let name = e.file_name().to_string_lossy().into_owned();
        if name.ends_with(".png") && !name.starts_with('.') && e.path().is_file() {
            out.insert(name);
        }
    }
    Ok(out)
}

/// Evaluates every ground-truth PNG in `gt_dir` against the PNG of the same
/// name (e.g. `000042.png`) in `pred_dir`. A prediction of another size is
/// resized bilinearly to the ground truth's. Errors: unreadable directories or
/// files, ground truth without prediction (names listed), no common name.
pub fn evaluate_depth_dirs(gt_dir: &Path, pred_dir: &Path, opts: &DepthOptions) -> Result<DepthReport, EvalError> {
    let gt_names = png_names(gt_dir)?;
    let pred_names = png_names(pred_dir)?;
    if gt_names.is_empty() {
        return Err(EvalError::file(gt_dir, "no .png depth images"));
    }
    let matched: Vec<&String> = gt_names.intersection(&pred_names).collect();
    if matched.is_empty() {
        return Err(EvalError::Invalid(format!(
            "no depth image name is in both {} ({} .png) and {} ({} .png)",
            gt_dir.display(),
            gt_names.len(),
            pred_dir.display(),
            pred_names.len()
        )));
    }
    let missing: Vec<&String> = gt_names.difference(&pred_names).collect();
    if !missing.is_empty() {
        let shown: Vec<&str> = missing.iter().take(5).map(|s| s.as_str()).collect();
        return Err(EvalError::file(
            pred_dir,
            format!(
                "no prediction for {} of the {} ground-truth images ({}{})",
                missing.len(),
                gt_names.len(),
                shown.join(", "),
                if missing.len() > 5 { ", ..." } else { "" }
            ),
        ));
    }
    let results: Vec<(String, Option<DepthMetrics>, bool)> = matched
        .par_iter()
        .map(|name| {
            let gt = read_depth_png(&gt_dir.join(name))?;
            let pred = read_depth_png(&pred_dir.join(name))?;
            let resized = (pred.width, pred.height) != (gt.width, gt.height);
            let p = if resized { resize_bilinear(&pred.data, pred.width, pred.height, gt.width, gt.height) } else { pred.data };
            let m = depth_metrics(&gt.data, &p, gt.width, gt.height, opts);
            Ok(((*name).clone(), m, resized))
        })
        .collect::<Result<_, EvalError>>()?;
    let resized = results.iter().filter(|r| r.2).count();
    let skipped: Vec<String> = results.iter().filter(|r| r.1.is_none()).map(|r| r.0.clone()).collect();
    let per_image: Vec<(String, DepthMetrics)> = results.into_iter().filter_map(|(n, m, _)| m.map(|m| (n, m))).collect();
    let all: Vec<DepthMetrics> = per_image.iter().map(|p| p.1).collect();
    let Some(mean) = DepthMetrics::mean(&all) else {
        return Err(EvalError::file(gt_dir, format!("no ground-truth pixel lies in ({}, {}) m in any image", opts.min_m, opts.max_m)));
    };
    Ok(DepthReport { mean, per_image, skipped, resized, unmatched_predictions: pred_names.len() - matched.len() })
}

#[cfg(test)]
mod tests {
    use super::*;

    const NO_SCALING: DepthOptions = DepthOptions { min_m: 1e-3, max_m: 80.0, median_scaling: false, garg_crop: false };

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn hand_computed_example() {
        // Valid pairs (gt, pred): (1, 1), (2, 1), (4, 5); the 0 is no ground truth.
        let gt = [1.0, 2.0, 4.0, 0.0];
        let pred = [1.0, 1.0, 5.0, 3.0];
        let m = depth_metrics(&gt, &pred, 2, 2, &NO_SCALING).unwrap();
        assert_eq!(m.valid_pixels, 3);
        assert!(close(m.abs_rel, (0.0 + 0.5 + 0.25) / 3.0));
        assert!(close(m.sq_rel, (0.0 + 0.5 + 0.25) / 3.0));
        assert!(close(m.rmse, (2.0f64 / 3.0).sqrt()));
        let l = (2.0f64.ln().powi(2) + 0.8f64.ln().powi(2)) / 3.0;
        assert!(close(m.rmse_log, l.sqrt()));
        // ratios 1, 2, 1.25: strict "<" keeps 1.25 out of δ<1.25 and 2 out of δ<1.25³.
        assert!(close(m.a1, 1.0 / 3.0));
        assert!(close(m.a2, 2.0 / 3.0));
        assert!(close(m.a3, 2.0 / 3.0));
        assert_eq!(m.scale, 1.0);
        // Median scaling: median gt 2, median pred 1, so the prediction doubles.
        let m = depth_metrics(&gt, &pred, 2, 2, &DepthOptions::default()).unwrap();
        assert!(close(m.scale, 2.0));
        assert!(close(m.abs_rel, (1.0 + 0.0 + 1.5) / 3.0));
    }

    #[test]
    fn median_scaling_makes_a_scaled_prediction_perfect() {
        let (w, h) = (16, 12);
        let gt: Vec<f32> = (0..w * h).map(|i| 2.0 + (i % 37) as f32 * 1.5).collect();
        let pred: Vec<f32> = gt.iter().map(|g| g * 0.037).collect();
        let m = depth_metrics(&gt, &pred, w, h, &DepthOptions::default()).unwrap();
        for v in [m.abs_rel, m.sq_rel, m.rmse, m.rmse_log] {
            assert!(v < 1e-5, "{m:?}");
        }
        assert_eq!((m.a1, m.a2, m.a3), (1.0, 1.0, 1.0));
        let unscaled = depth_metrics(&gt, &pred, w, h, &NO_SCALING).unwrap();
        assert!(unscaled.abs_rel > 0.9);
    }

    #[test]
    fn range_clamp_and_crop() {
        let gt = [0.0005, 90.0, 10.0, 10.0];
        let pred = [1.0, 1.0, 100.0, 0.0];
        let m = depth_metrics(&gt, &pred, 4, 1, &NO_SCALING).unwrap();
        assert_eq!(m.valid_pixels, 2);
        // pred clamped to 80 and to 1e-3.
        let want = ((70.0f64 / 10.0) + (10.0 - 1e-3f64 as f32 as f64) / 10.0) / 2.0;
        assert!((m.abs_rel - want).abs() < 1e-6, "{} {want}", m.abs_rel);
        assert!(depth_metrics(&[0.0; 4], &pred, 2, 2, &NO_SCALING).is_none());
        assert_eq!(garg_crop(1242, 375), (153, 371, 44, 1197));
        let crop = DepthOptions { garg_crop: true, ..NO_SCALING };
        let gt = vec![5.0f32; 100 * 100];
        let m = depth_metrics(&gt, &gt, 100, 100, &crop).unwrap();
        assert_eq!(m.valid_pixels, (99 - 40) * (96 - 3));
    }

    #[test]
    fn bilinear_resize_matches_opencv() {
        assert_eq!(resize_bilinear(&[0.0, 4.0], 2, 1, 4, 1), vec![0.0, 1.0, 3.0, 4.0]);
        assert_eq!(resize_bilinear(&[1.0, 3.0, 5.0, 7.0], 2, 2, 1, 1), vec![4.0]);
        let same: Vec<f32> = (0..12).map(|v| v as f32).collect();
        assert_eq!(resize_bilinear(&same, 4, 3, 4, 3), same);
    }

    #[test]
    fn png_round_trip_and_errors() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("000000.png");
        write_depth_png(&p, &[0.0, 1.5, 255.99, f32::NAN, 300.0, 1e-4], 3, 2).unwrap();
        let d = read_depth_png(&p).unwrap();
        assert_eq!((d.width, d.height), (3, 2));
        assert_eq!(d.data, vec![0.0, 1.5, 65533.0 / 256.0, 0.0, 65535.0 / 256.0, 1.0 / 256.0]);
        let rgb = dir.path().join("rgb.png");
        image::RgbImage::new(2, 2).save(&rgb).unwrap();
        assert!(read_depth_png(&rgb).unwrap_err().to_string().contains("16-bit grayscale"));
        assert!(read_depth_png(&dir.path().join("none.png")).unwrap_err().to_string().contains("none.png"));
    }

    #[test]
    fn directories_are_matched_by_name() {
        let (g, p) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        let gt: Vec<f32> = (0..64).map(|i| 1.0 + i as f32 * 0.25).collect();
        for k in 0..3 {
            write_depth_png(&g.path().join(format!("{k:06}.png")), &gt, 8, 8).unwrap();
        }
        // Two same-size predictions scaled by 2, one at half resolution (constant).
        for k in 0..2 {
            let pr: Vec<f32> = gt.iter().map(|v| v * 2.0).collect();
            write_depth_png(&p.path().join(format!("{k:06}.png")), &pr, 8, 8).unwrap();
        }
        let opts = DepthOptions::default();
        let e = evaluate_depth_dirs(g.path(), p.path(), &opts).unwrap_err().to_string();
        assert!(e.contains("no prediction for 1 of the 3") && e.contains("000002.png"), "{e}");
        write_depth_png(&p.path().join("000002.png"), &[5.0; 16], 4, 4).unwrap();
        write_depth_png(&p.path().join("000009.png"), &[5.0; 16], 4, 4).unwrap();
        let r = evaluate_depth_dirs(g.path(), p.path(), &opts).unwrap();
        assert_eq!((r.per_image.len(), r.resized, r.unmatched_predictions), (3, 1, 1));
        assert!(r.per_image[0].1.abs_rel < 1e-6 && r.per_image[2].1.abs_rel > 0.1);
        let keys: Vec<String> = r.summary_json().as_object().unwrap().keys().cloned().collect();
        assert_eq!(keys.len(), 8);
        let empty = tempfile::tempdir().unwrap();
        write_depth_png(&empty.path().join("x.png"), &[1.0], 1, 1).unwrap();
        assert!(evaluate_depth_dirs(g.path(), empty.path(), &opts).unwrap_err().to_string().contains("no depth image name"));
    }
}
