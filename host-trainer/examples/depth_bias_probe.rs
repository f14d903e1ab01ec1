//! Where DepthNet's depth is biased. Splits the depth error of each pixel by
//! the brightness of the input pixel, by ground-truth depth, and (near pixels)
//! by image half and the camera's turn; scores the frames once more with their
//! shadows lifted (each channel `v ↦ 255·(v/255)^γ`, γ < 1).
//!
//! The question behind it: had the net learned "dark is far" somewhere, it
//! would put the street's shadowed near facades too far. (The `dark_depth`
//! example answers it for the data: in the synthetic tunnel most dark pixels
//! are nearer than 10 m.) The per-bin lines give, for ground truth nearer than 5 m and for all
//! valid pixels, the median of `pred·s / gt` (`s` the image's median scale,
//! as `dpvo eval depth` applies it) and the AbsRel, by input luma; a second
//! table gives the same by ground-truth depth. The third splits the near
//! pixels by image half and by the frame's true yaw over its two neighbours
//! (`poses/SEQ.txt`): a turn that PoseNet misses leaves a rotational flow that
//! DepthNet can only explain by parallax, which on one side of the image
//! adds to the outward flow of forward motion and on the other subtracts.
//!
//! `cargo run --release -p dpvo-trainer --example depth_bias_probe -- FLASH DATA SEQ [GAMMA]`
//! (`DATA/sequences/SEQ/depth/` must hold ground truth at the network's
//! resolution, as `dpvo synth` writes it; GAMMA defaults to 0.6).

use anyhow::{bail, Context, Result};
use dpvo_core::{DepthNet, Frame};
use dpvo_trainer::datasets::Sequence;
use dpvo_trainer::deploy::flash_file::FlashBytes;
use dpvo_trainer::eval::depth::{depth_metrics, DepthMetrics, DepthOptions};

/// Upper edges of the input-luma bins (0–1, the mean of R, G and B).
const LUMA_BINS: [f32; 4] = [0.1, 0.2, 0.35, 1.01];
/// Ground truth nearer than this counts as near, metres.
const NEAR_M: f32 = 5.0;
/// Upper edges of the ground-truth depth bins of the second table, metres
/// (`depth_breakdown`'s): whether the error is a compressed depth range (near
/// too far and far too near) rather than a property of dark pixels.
const DEPTH_BINS_M: [f32; 5] = [5.0, 10.0, 20.0, 40.0, 80.0];
/// Yaw over two frames above which a frame counts as turning, degrees.
const TURN_DEG: f64 = 1.0;
/// Names of the turn classes of the third table.
const TURNS: [&str; 3] = ["yaw < -1°", "|yaw| ≤ 1°", "yaw > 1°"];

/// Signed yaw (about the camera's y axis) from frame `k − 1` to `k + 1`,
/// degrees; 0 at the ends or without poses.
fn yaw_deg(poses: Option<&[dpvo_trainer::datasets::Pose]>, k: usize) -> f64 {
    match poses {
        Some(p) if k >= 1 && k + 1 < p.len() => (p[k - 1].inverse() * p[k + 1]).rotation.scaled_axis().y.to_degrees(),
        _ => 0.0,
    }
}

/// `pred·s / gt` ratios of one luma bin, near and all.
#[derive(Default)]
struct Bin {
    near: Vec<f32>,
    all: Vec<f32>,
}

fn median(v: &mut [f32]) -> f32 {
    if v.is_empty() {
        return f32::NAN;
    }
    v.sort_by(f32::total_cmp);
    v[v.len() / 2]
}

fn abs_rel(v: &[f32]) -> f32 {
    v.iter().map(|r| (r - 1.0).abs()).sum::<f32>() / v.len().max(1) as f32
}

/// Lifts the shadows of an RGB8 frame in place.
fn lift_shadows(rgb: &mut [u8], gamma: f32) {
    for v in rgb.iter_mut() {
        *v = (255.0 * (f32::from(*v) / 255.0).powf(gamma)).round() as u8;
    }
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (flash, data, seq, gamma) = match args.as_slice() {
        [f, d, s] => (f, d, s, 0.6),
        [f, d, s, g] => (f, d, s, g.parse::<f32>().context("GAMMA")?),
        _ => bail!("usage: depth_bias_probe FLASH DATA SEQ [GAMMA]"),
    };
    let bytes = FlashBytes::read(flash.as_ref())?;
    let image = bytes.image(flash.as_ref())?;
    let spec = *image.spec();
    let (w, h) = (spec.width as usize, spec.height as usize);
    let seq = Sequence::open_with_depth(data.as_ref(), seq, (w as u32, h as u32))?;
    let mut arena = vec![0u8; DepthNet::arena_bytes(&image)];
    let mut net = DepthNet::new(&image, &mut arena).map_err(|e| anyhow::anyhow!("DepthNet: {e}"))?;
    let opts = DepthOptions::default();
    let mut bins: [Bin; LUMA_BINS.len()] = Default::default();
    let mut by_depth: [Vec<f32>; DEPTH_BINS_M.len()] = Default::default();
    let (mut plain, mut lifted) = (Vec::new(), Vec::new());
    // [turn class][left, right half] near ratios; frames per class.
    let mut by_turn: [[Vec<f32>; 2]; 3] = Default::default();
    let mut turn_frames = [0usize; 3];
    let mut pred = vec![0f32; w * h];
    for k in 0..seq.len() {
        let Some(gt) = seq.gt_depth(k)? else { continue };
        if (gt.width as usize, gt.height as usize) != (w, h) {
            bail!("{}: ground truth is {}×{}, the network {w}×{h}", seq.dir().display(), gt.width, gt.height);
        }
        let mut rgb = seq.frame_rgb8(k)?;
        net.run(Frame::Rgb(&rgb), &mut pred).map_err(|e| anyhow::anyhow!("frame {k}: {e}"))?;
        let Some(m) = depth_metrics(&gt.data, &pred, w, h, &opts) else { continue };
        let yaw = yaw_deg(seq.gt_poses(), k);
        let turn = if yaw < -TURN_DEG {
            0
        } else if yaw > TURN_DEG {
            2
        } else {
            1
        };
        turn_frames[turn] += 1;
        for (i, (&g, &p)) in gt.data.iter().zip(&pred).enumerate() {
            if !(g > opts.min_m && g < opts.max_m) {
                continue;
            }
            let ratio = (f64::from(p) * m.scale).clamp(f64::from(opts.min_m), f64::from(opts.max_m)) as f32 / g;
            let luma = (u32::from(rgb[3 * i]) + u32::from(rgb[3 * i + 1]) + u32::from(rgb[3 * i + 2])) as f32 / 765.0;
            let b = &mut bins[LUMA_BINS.iter().position(|&e| luma < e).unwrap_or(LUMA_BINS.len() - 1)];
            b.all.push(ratio);
            by_depth[DEPTH_BINS_M.iter().position(|&e| g < e).unwrap_or(DEPTH_BINS_M.len() - 1)].push(ratio);
            if g < NEAR_M {
                b.near.push(ratio);
                by_turn[turn][usize::from(i % w >= w / 2)].push(ratio);
            }
        }
        plain.push(m);
        lift_shadows(&mut rgb, gamma);
        net.run(Frame::Rgb(&rgb), &mut pred).map_err(|e| anyhow::anyhow!("frame {k}: {e}"))?;
        lifted.extend(depth_metrics(&gt.data, &pred, w, h, &opts));
    }
    let total: usize = bins.iter().map(|b| b.all.len()).sum();
    let total_near: usize = bins.iter().map(|b| b.near.len()).sum();
    println!("input luma   share of near  near: median ratio  AbsRel   share of all  all: median ratio  AbsRel");
    let mut lo = 0.0;
    for (b, &hi) in bins.iter_mut().zip(&LUMA_BINS) {
        println!(
            "{lo:.2}–{:<4.2}    {:>13.2}  {:>18.3}  {:>6.3}   {:>12.2}  {:>17.3}  {:>6.3}",
            hi.min(1.0),
            b.near.len() as f32 / total_near.max(1) as f32,
            median(&mut b.near),
            abs_rel(&b.near),
            b.all.len() as f32 / total.max(1) as f32,
            median(&mut b.all),
            abs_rel(&b.all)
        );
        lo = hi;
    }
    println!("ground truth   share of all  median ratio  AbsRel");
    let mut lo = 0.0;
    for (r, &hi) in by_depth.iter_mut().zip(&DEPTH_BINS_M) {
        let share = r.len() as f32 / total.max(1) as f32;
        let a = abs_rel(r);
        println!("{lo:>4.0}–{hi:<3.0} m    {share:>12.2}  {:>12.3}  {a:>6.3}", median(r));
        lo = hi;
    }
    println!("near pixels    frames  left half: median ratio  pixels   right half: median ratio  pixels");
    for ((name, [l, r]), f) in TURNS.iter().zip(by_turn.iter_mut()).zip(turn_frames) {
        let (nl, nr) = (l.len(), r.len());
        println!("{name:<12} {f:>7}  {:>23.3}  {nl:>6}   {:>24.3}  {nr:>6}", median(l), median(r));
    }
    let n = plain.len();
    for (name, all) in [("plain".to_string(), plain), (format!("shadows lifted, γ {gamma}"), lifted)] {
        let m = DepthMetrics::mean(&all).context("no frame with ground truth")?;
        println!("{name:>22}: AbsRel {:.4}  RMSE {:.3}  d<1.25 {:.3}  ({n} frames)", m.abs_rel, m.rmse, m.a1);
    }
    Ok(())
}
