//! Where a depth AbsRel comes from: the figure of `dpvo eval depth` (median
//! scaling, 1e-3–80 m) split by ground-truth depth and by image.
//!
//! Each pixel's share is its `|p − g| / g` over its image's valid pixels and the
//! number of images, so the bins' shares add up to the AbsRel that `dpvo run`
//! reports. Images are ranked by their own AbsRel, with the share of their
//! valid pixels nearer than 5 m.
//!
//! `cargo run --release -p dpvo-trainer --example depth_breakdown -- GT_DIR PRED_DIR`
//! (e.g. `heldout/sequences/40/depth` and the `depth/` of `dpvo run --out`).

use std::path::Path;

use anyhow::{bail, Context, Result};
use dpvo_trainer::eval::depth::{depth_metrics, read_depth_png, resize_bilinear, DepthOptions};

/// Upper edges of the ground-truth depth bins, metres (the last is the 80 m cap).
const BINS_M: [f64; 5] = [5.0, 10.0, 20.0, 40.0, 80.0];
/// Ground truth nearer than this counts as "near" in the per-image ranking, metres.
const NEAR_M: f64 = 5.0;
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
    let mut names: Vec<String> = std::fs::read_dir(gt_dir)
        .with_context(|| format!("{gt_dir}: cannot list"))?
        .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
        .filter(|n| n.ends_with(".png"))
        .collect();
    names.sort();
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
        let (mut near, mut err) = (0usize, [0f64; BINS_M.len()]);
        for (&g, &pv) in gt.data.iter().zip(&p) {
            if !(g > opts.min_m && g < opts.max_m) {
                continue;
            }
            let (g, pv) = (f64::from(g), (f64::from(pv) * m.scale).clamp(f64::from(opts.min_m), f64::from(opts.max_m)));
            let k = BINS_M.iter().position(|&b| g < b).unwrap_or(BINS_M.len() - 1);
            err[k] += (pv - g).abs() / g;
            pixels[k] += 1;
            near += usize::from(g < NEAR_M);
        }
        for k in 0..BINS_M.len() {
            share[k] += err[k] / m.valid_pixels as f64;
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
