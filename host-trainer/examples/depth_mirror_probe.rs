//! What averaging DepthNet with its mirror image would give: runs the core's
//! DepthNet on each frame and on the frame mirrored left-right, mirrors the
//! second depth back, and prints the depth figures (`dpvo eval depth`'s:
//! median scaling, 1e-3–80 m, mean over frames) of the plain depth, of the
//! mean of the two depths, and of the mean of the two disparities (monodepth's
//! post-processing averages disparities).
//!
//! `cargo run --release -p dpvo-trainer --example depth_mirror_probe -- FLASH DATA SEQ`
//! (`DATA/sequences/SEQ/depth/` must hold the ground truth).

use anyhow::{bail, Context, Result};
use dpvo_core::nets::frame::mirror_rgb_rows;
use dpvo_core::{DepthNet, Frame};
use dpvo_trainer::datasets::Sequence;
use dpvo_trainer::deploy::flash_file::FlashBytes;
use dpvo_trainer::eval::depth::{depth_metrics, resize_bilinear, DepthMetrics, DepthOptions};

/// Reverses each row of a `w`-wide depth map in place.
fn mirror_rows(d: &mut [f32], w: usize) {
    for row in d.chunks_exact_mut(w) {
        row.reverse();
    }
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [flash, data, seq] = args.as_slice() else {
        bail!("usage: depth_mirror_probe FLASH DATA SEQ");
    };
    let bytes = FlashBytes::read(flash.as_ref())?;
    let image = bytes.image(flash.as_ref())?;
    let spec = *image.spec();
    let (w, h) = (spec.width as usize, spec.height as usize);
    let seq = Sequence::open_with_depth(data.as_ref(), seq, (w as u32, h as u32))?;
    let mut arena = vec![0u8; DepthNet::arena_bytes(&image)];
    let mut net = DepthNet::new(&image, &mut arena).map_err(|e| anyhow::anyhow!("DepthNet: {e}"))?;
    let opts = DepthOptions::default();
    let (mut plain, mut depth_mean, mut disp_mean) = (Vec::new(), Vec::new(), Vec::new());
    let (mut a, mut b) = (vec![0f32; w * h], vec![0f32; w * h]);
    for k in 0..seq.len() {
        let Some(gt) = seq.gt_depth(k)? else { continue };
        let mut rgb = seq.frame_rgb8(k)?;
        net.run(Frame::Rgb(&rgb), &mut a).map_err(|e| anyhow::anyhow!("frame {k}: {e}"))?;
        mirror_rgb_rows(&mut rgb, w);
        net.run(Frame::Rgb(&rgb), &mut b).map_err(|e| anyhow::anyhow!("frame {k}: {e}"))?;
        mirror_rows(&mut b, w);
        let mean: Vec<f32> = a.iter().zip(&b).map(|(x, y)| 0.5 * (x + y)).collect();
        let harmonic: Vec<f32> = a.iter().zip(&b).map(|(x, y)| 2.0 / (1.0 / x + 1.0 / y)).collect();
        let (gw, gh) = (gt.width as usize, gt.height as usize);
        let score = |p: &[f32]| -> Option<DepthMetrics> {
            let p = if (gw, gh) == (w, h) { p.to_vec() } else { resize_bilinear(p, w, h, gw, gh) };
            depth_metrics(&gt.data, &p, gw, gh, &opts)
        };
        let (Some(p), Some(m), Some(d)) = (score(&a), score(&mean), score(&harmonic)) else { continue };
        plain.push(p);
        depth_mean.push(m);
        disp_mean.push(d);
    }
    let n = plain.len();
    for (name, all) in [("plain", plain), ("mean of depths", depth_mean), ("mean of disparities", disp_mean)] {
        let m = DepthMetrics::mean(&all).context("no frame with ground truth")?;
        println!("{name:>20}: AbsRel {:.4}  SqRel {:.4}  RMSE {:.3}  d<1.25 {:.3}  ({n} frames)", m.abs_rel, m.sq_rel, m.rmse, m.a1);
    }
    Ok(())
}
