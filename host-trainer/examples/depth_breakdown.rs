//! Where a depth AbsRel comes from: the figure of `dpvo eval depth` (median
//! scaling, 1e-3–80 m) split by ground-truth depth and by image.
//!
//! Each bin of an image is scored by `depth_metrics` itself, on the ground
//! truth kept to that bin and the prediction already scaled by the whole
//! image's median ratio; weighted by its share of the image's valid pixels and
//! averaged over images, the bins add up to the AbsRel that `dpvo run` reports. Images are ranked by their own AbsRel, with the share of their
//! valid pixels nearer than 5 m.
//!
//! `cargo run --release -p dpvo-trainer --example depth_breakdown -- GT_DIR PRED_DIR`
//! (e.g. `heldout/sequences/40/depth` and the `depth/` of `dpvo run --out`).

use std::path::Path;

use anyhow::{bail, Result};
use dpvo_trainer::eval::depth::{depth_metrics, png_names, read_depth_png, resize_bilinear, DepthOptions};

/// Upper edges of the ground-truth depth bins, metres (the last is the 80 m cap).
const BINS_M: [f64; 5] = [5.0, 10.0, 20.0, 40.0, 80.0];
/// Ground truth nearer than this (the first bin) counts as "near" in the
/// per-image ranking, metres.
const NEAR_M: f64 = BINS_M[0];
/// Images whose near share is above this are left out of the last line's mean.
const NEAR_SHARE: f64 = 0.05;

struct ImageErr {
    name: String,
    abs_rel: f64,
    near_share: f64,
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [gt_dir, pred_dir] = args.as_slice() else {
        bail!("usage: depth_breakdown GT_DIR PRED_DIR");
    };
    let opts = DepthOptions::default();
    let unscaled = DepthOptions { median_scaling: false, ..opts };
    let names = png_names(Path::new(gt_dir))?;
    if names.is_empty() {
        bail!("{gt_dir}: no .png depth images");
    }
    let mut share = [0f64; BINS_M.len()];
    let mut pixels = [0usize; BINS_M.len()];
    let mut images = Vec::new();
    for name in &names {
        let gt = read_depth_png(&Path::new(gt_dir).join(name))?;
        let pred = read_depth_png(&Path::new(pred_dir).join(name))?;
        let (w, h) = (gt.width, gt.height);
        let p = if (pred.width, pred.height) == (w, h) { pred.data } else { resize_bilinear(&pred.data, pred.width, pred.height, w, h) };
        let Some(m) = depth_metrics(&gt.data, &p, w, h, &opts) else { continue };
        let scaled: Vec<f32> = p.iter().map(|&v| (f64::from(v) * m.scale) as f32).collect();
        let (mut lo, mut near) = (0.0, 0);
        for (k, &hi) in BINS_M.iter().enumerate() {
            let in_bin: Vec<f32> = gt.data.iter().map(|&g| if f64::from(g) >= lo && f64::from(g) < hi { g } else { 0.0 }).collect();
            if let Some(b) = depth_metrics(&in_bin, &scaled, w, h, &unscaled) {
                share[k] += b.abs_rel * b.valid_pixels as f64 / m.valid_pixels as f64;
                pixels[k] += b.valid_pixels;
                if k == 0 {
                    near = b.valid_pixels;
                }
            }
            lo = hi;
        }
        images.push(ImageErr { name: name.clone(), abs_rel: m.abs_rel, near_share: near as f64 / m.valid_pixels as f64 });
    }
    let n = images.len() as f64;
    let abs_rel: f64 = images.iter().map(|i| i.abs_rel).sum::<f64>() / n;
    let total_px: usize = pixels.iter().sum();
    println!("{} images, AbsRel {abs_rel:.3} (median scaling)", images.len());
    println!("ground truth      AbsRel  share of AbsRel  share of pixels");
    let mut lo = 0.0;
    for k in 0..BINS_M.len() {
        let mean = if pixels[k] == 0 { f64::NAN } else { share[k] / n / (pixels[k] as f64 / total_px as f64) };
        println!(
            "{:>5.0}–{:<3.0} m      {:>6.3}  {:>15.2}  {:>15.2}",
            lo,
            BINS_M[k],
            mean,
            share[k] / n / abs_rel,
            pixels[k] as f64 / total_px as f64
        );
        lo = BINS_M[k];
    }
    let mut by_err: Vec<&ImageErr> = images.iter().collect();
    by_err.sort_by(|a, b| b.abs_rel.total_cmp(&a.abs_rel));
    let pct = |q: f64| by_err[((1.0 - q) * (n - 1.0)).round() as usize].abs_rel;
    println!("per image: AbsRel p10 {:.3}, p50 {:.3}, p90 {:.3}", pct(0.1), pct(0.5), pct(0.9));
    for i in by_err.iter().take(5) {
        println!("  worst: {} AbsRel {:.3}, {:.0} % of its pixels nearer than {NEAR_M} m", i.name, i.abs_rel, 100.0 * i.near_share);
    }
    let kept: Vec<f64> = images.iter().filter(|i| i.near_share <= NEAR_SHARE).map(|i| i.abs_rel).collect();
    println!(
        "images with at most {:.0} % of pixels nearer than {NEAR_M} m: {} of {}, AbsRel {:.3}",
        100.0 * NEAR_SHARE,
        kept.len(),
        images.len(),
        kept.iter().sum::<f64>() / kept.len() as f64
    );
    Ok(())
}
