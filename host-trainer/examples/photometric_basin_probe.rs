//! Whether the photometric loss can pull a near surface to its depth: warps
//! each frame's neighbours into it with the true motion and the true depth,
//! except that the pixels nearer than 5 m get `f ×` their depth, and prints
//! the training's photometric error (SSIM α 0.85 + L1) over those pixels
//! against `f`, at full resolution and on the 5×5 and 21×21 blurred levels
//! (`loss.photometric_blur`).
//!
//! A curve that falls all the way from `f` = 2.5 to its minimum at 1 gives
//! gradient descent a path from a depth 2.5 times too far; a curve flat
//! beyond some `f` gives it none there (outside the basin of bilinear
//! sampling). Only frames with at least 5 % of their pixels nearer than 5 m
//! count; pixels out of view in a neighbour are left out of that neighbour.
//!
//! With a flash image, the depth warped with is its DepthNet's instead of the
//! ground truth, scaled by each frame's median ratio (as `dpvo eval depth`
//! scales it), and `f` scales that: where the curve's minimum lies then says
//! where the loss, from the trained net's state, would move the near pixels.
//!
//! With a run's `poses.txt` as well (`dpvo run` with that image, mirror
//! average and refinement off), the motions are PoseNet's and the depth is
//! left in network units, as training sees the pair: the curve's minimum then
//! says whether the net's own motion and depth agree on the near pixels.
//!
//! `cargo run --release -p dpvo-trainer --example photometric_basin_probe -- DATA SEQ [FLASH [POSES]]`
//! (`DATA/sequences/SEQ/depth/` and `DATA/poses/SEQ.txt` must exist).

use anyhow::{bail, Context, Result};
use burn::tensor::{Device, Tensor};
use dpvo_core::{DepthNet, Frame};
use dpvo_trainer::datasets::Sequence;
use dpvo_trainer::deploy::flash_file::FlashBytes;
use dpvo_trainer::eval::depth::{depth_metrics, DepthOptions};
use dpvo_trainer::learn::loss::{box_blur, photometric_error};
use dpvo_trainer::learn::warp::{inverse_warp, sample, BatchCamera, Camera};

/// Ground truth nearer than this is scaled, metres.
const NEAR_M: f32 = 5.0;
/// Frames with a smaller share of near pixels are skipped.
const MIN_NEAR_SHARE: f32 = 0.05;
/// Depth given to pixels without ground truth (the sky), metres.
const NO_DEPTH_M: f32 = 80.0;
/// Factors applied to the near pixels' depth.
const FACTORS: [f32; 9] = [0.5, 0.7, 0.85, 1.0, 1.2, 1.5, 2.0, 2.5, 3.0];
/// Photometric levels: 0 is full resolution, else the box-blur size.
const LEVELS: [usize; 3] = [0, 5, 21];

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (data, seq, flash, run_poses) = match args.as_slice() {
        [d, s] => (d, s, None, None),
        [d, s, f] => (d, s, Some(f), None),
        [d, s, f, p] => (d, s, Some(f), Some(p)),
        _ => bail!("usage: photometric_basin_probe DATA SEQ [FLASH [POSES]]"),
    };
    let bytes = flash.map(|f| FlashBytes::read(f.as_ref())).transpose()?;
    let image_ = match (&bytes, flash) {
        (Some(b), Some(f)) => Some(b.image(f.as_ref())?),
        _ => None,
    };
    let mut arena = vec![0u8; image_.as_ref().map_or(0, DepthNet::arena_bytes)];
    let mut net = match &image_ {
        Some(im) => Some(DepthNet::new(im, &mut arena).map_err(|e| anyhow::anyhow!("DepthNet: {e}"))?),
        None => None,
    };
    // Read at the frames' own size (the first open only finds it).
    let native = Sequence::open(data.as_ref(), seq, (1, 1))?.native_size();
    let seq = Sequence::open_with_depth(data.as_ref(), seq, native)?;
    let (w, h) = (seq.size().0 as usize, seq.size().1 as usize);
    if let Some(im) = &image_ {
        let spec = im.spec();
        if (spec.width as usize, spec.height as usize) != (w, h) {
            bail!("the flash image's network is {}×{}, the frames {w}×{h}", spec.width, spec.height);
        }
    }
    let poses = match run_poses {
        Some(p) => dpvo_trainer::datasets::kitti::format::read_poses(p.as_ref())?,
        None => seq.gt_poses().context("no ground-truth poses")?.to_vec(),
    };
    if poses.len() != seq.len() {
        bail!("{} poses for {} frames", poses.len(), seq.len());
    }
    let depth_scale_of = |m: f64| if run_poses.is_some() { 1.0 } else { m };
    let device = Device::flex();
    let cam = BatchCamera::new(&[Camera::from_index_intrinsics(&seq.intrinsics())], &device);
    let image =
        |k: usize| -> Result<Tensor<4>> { Ok(Tensor::<1>::from_floats(seq.frame_chw(k)?.as_slice(), &device).reshape([1, 3, h, w])) };
    // sums[level][factor], over near pixels in view; the pixel count per factor.
    let mut sums = [[0f64; FACTORS.len()]; LEVELS.len()];
    let mut counts = [0f64; FACTORS.len()];
    let mut frames = 0;
    for t in 1..seq.len().saturating_sub(1) {
        let Some(gt) = seq.gt_depth(t)? else { continue };
        if (gt.width as usize, gt.height as usize) != (w, h) {
            bail!("{}: ground truth is {}×{}, the frames {w}×{h}", seq.dir().display(), gt.width, gt.height);
        }
        let depth: Vec<f32> = match net.as_mut() {
            Some(net) => {
                let mut pred = vec![0f32; w * h];
                net.run(Frame::Rgb(&seq.frame_rgb8(t)?), &mut pred).map_err(|e| anyhow::anyhow!("frame {t}: {e}"))?;
                let Some(m) = depth_metrics(&gt.data, &pred, w, h, &DepthOptions::default()) else { continue };
                let scale = depth_scale_of(m.scale);
                pred.iter().map(|&p| (f64::from(p) * scale) as f32).collect()
            }
            None => gt.data.iter().map(|&g| if g > 0.0 { g } else { NO_DEPTH_M }).collect(),
        };
        let near: Vec<f32> = gt.data.iter().map(|&g| if g > 0.0 && g < NEAR_M { 1.0 } else { 0.0 }).collect();
        if near.iter().sum::<f32>() < MIN_NEAR_SHARE * (w * h) as f32 {
            continue;
        }
        frames += 1;
        let near_t = Tensor::<1>::from_floats(near.as_slice(), &device).reshape([1, 1, h, w]);
        let target = image(t)?;
        // Each level's target and source are blurred once, not once per factor.
        let levels_of =
            |x: Tensor<4>| -> Vec<Tensor<4>> { LEVELS.iter().map(|&k| if k == 0 { x.clone() } else { box_blur(x.clone(), k) }).collect() };
        let target_levels = levels_of(target);
        for s in [t - 1, t + 1] {
            // T_{t→s} = P_s⁻¹ · P_t (camera-to-world poses).
            let rel = poses[s].inverse() * poses[t];
            let r = rel.rotation.to_rotation_matrix();
            let rm: Vec<f32> = (0..9).map(|i| r.matrix()[(i / 3, i % 3)] as f32).collect();
            let rot = Tensor::<1>::from_floats(rm.as_slice(), &device).reshape([1, 3, 3]);
            let tv = rel.translation.vector;
            let tr = Tensor::<1>::from_floats([tv.x as f32, tv.y as f32, tv.z as f32], &device).reshape([1, 3, 1, 1]);
            let source_levels = levels_of(image(s)?);
            for (j, &f) in FACTORS.iter().enumerate() {
                let d: Vec<f32> = depth.iter().zip(&near).map(|(&z, &n)| if n > 0.0 { z * f } else { z }).collect();
                let d = Tensor::<1>::from_floats(d.as_slice(), &device).reshape([1, 1, h, w]);
                let warped = inverse_warp(source_levels[0].clone(), d, rot.clone(), tr.clone(), &cam);
                let mask = near_t.clone() * warped.in_view.clone();
                counts[j] += f64::from(mask.clone().sum().into_scalar::<f32>());
                for (l, (a, src)) in target_levels.iter().zip(&source_levels).enumerate() {
                    // Blurred levels compare the blurred source sampled at the same warp.
                    let b = if l == 0 { warped.sampled.clone() } else { sample(src.clone(), warped.grid.clone()) };
                    let err = photometric_error(a.clone(), b, 0.85) * mask.clone();
                    sums[l][j] += f64::from(err.sum().into_scalar::<f32>());
                }
            }
        }
    }
    if frames == 0 {
        bail!("no frame with {:.0} % of its pixels nearer than {NEAR_M} m", 100.0 * MIN_NEAR_SHARE);
    }
    println!("{frames} frames with ≥ {:.0} % of pixels nearer than {NEAR_M} m; photometric error of those pixels", 100.0 * MIN_NEAR_SHARE);
    println!("depth factor   full res   blur 5×5   blur 21×21   (near pixels in view)");
    for (j, &f) in FACTORS.iter().enumerate() {
        let c = counts[j].max(1.0);
        println!("{f:>12.2}   {:>8.4}   {:>8.4}   {:>10.4}   {:>8.0}", sums[0][j] / c, sums[1][j] / c, sums[2][j] / c, counts[j]);
    }
    Ok(())
}
