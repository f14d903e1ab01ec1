//! The photometric refinement's settings against the trajectory error: runs a
//! sequence through the core's pipeline once per setting (the image's refine
//! flag forced on) and prints t_err, r_err and ATE (7-DoF alignment) for each,
//! with the network's motions unrefined (the flag forced off) as the first row.
//!
//! `cargo run --release -p dpvo-trainer --example align_sweep -- FLASH DATA SEQ LENGTHS [acceptance]`
//! (LENGTHS: comma-separated segment lengths, metres; `acceptance`: only the
//! rows of the rule that keeps the network's motion, `min_gain` and
//! `max_rotation_change`).

use anyhow::{bail, Context, Result};
use dpvo_core::flash_image::FLAG_POSE_PHOTOMETRIC_REFINE;
use dpvo_core::flash_writer::set_flags;
use dpvo_core::pipeline::VoPipeline;
use dpvo_core::pose::photometric_align::AlignConfig;
use dpvo_core::FlashImage;
use dpvo_trainer::datasets::Sequence;
use dpvo_trainer::deploy::flash_file::FlashBytes;
use dpvo_trainer::eval::odometry::{evaluate_odometry, OdometryOptions};
use dpvo_trainer::eval::Trajectory;

/// One run: (t_err %, r_err °/100 m, ATE m, share of motions refined).
fn score(
    image: &FlashImage<'_>,
    config: Option<AlignConfig>,
    frames: &[Vec<u8>],
    gt: &Trajectory,
    lengths: &[f64],
) -> Result<(f64, f64, f64, f64)> {
    let mut arena = vec![0u8; VoPipeline::arena_layout(image).total() + 1];
    let mut vo = VoPipeline::new(image, &mut arena).map_err(|e| anyhow::anyhow!("pipeline: {e}"))?;
    if let Some(c) = config {
        vo.set_align_config(c);
    }
    let spec = vo.spec();
    let mut depth = vec![0f32; spec.width as usize * spec.height as usize];
    let (mut poses, mut refined, mut ran) = (Vec::new(), 0usize, 0usize);
    for f in frames {
        let r = vo.push_frame(Some(f), &mut depth).map_err(|e| anyhow::anyhow!("{e}"))?;
        if let Some(a) = vo.last_alignment() {
            ran += 1;
            refined += a.refined as usize;
        }
        poses.extend(r.poses.map(|p| p.pose.to_homogeneous()));
    }
    poses.extend(vo.finish().map(|p| p.pose.to_homogeneous()));
    let est = Trajectory::from_poses(poses);
    let opts = OdometryOptions { lengths_m: lengths.to_vec(), ..OdometryOptions::default() };
    let r = evaluate_odometry(gt, &est, &opts)?;
    Ok((r.t_err_pct, r.r_err_deg_per_100m, r.ate_rmse_m, refined as f64 / ran.max(1) as f64))
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if !(4..=5).contains(&args.len()) {
        bail!("usage: align_sweep FLASH DATA SEQ LENGTHS [acceptance]");
    }
    let acceptance_only = match args.get(4).map(String::as_str) {
        None => false,
        Some("acceptance") => true,
        Some(other) => bail!("unknown row set {other:?} (expected: acceptance)"),
    };
    let lengths: Vec<f64> = args[3].split(',').map(|s| s.parse().context("segment length")).collect::<Result<_>>()?;
    let flash = FlashBytes::read(std::path::Path::new(&args[0]))?;
    let flags = FlashImage::new_checked(flash.bytes()).map_err(|e| anyhow::anyhow!("{}: {e}", args[0]))?.flags();
    // The same image with the refine flag cleared and set, whatever it had.
    let with_flags = |f: u16| -> Result<FlashBytes> {
        let mut bytes = flash.bytes().to_vec();
        set_flags(&mut bytes, f).map_err(|e| anyhow::anyhow!("{e}"))?;
        Ok(FlashBytes::copy_of(&bytes))
    };
    let (plain, refine) = (with_flags(flags & !FLAG_POSE_PHOTOMETRIC_REFINE)?, with_flags(flags | FLAG_POSE_PHOTOMETRIC_REFINE)?);
    let plain = FlashImage::new_checked(plain.bytes()).map_err(|e| anyhow::anyhow!("{e}"))?;
    let refine = FlashImage::new_checked(refine.bytes()).map_err(|e| anyhow::anyhow!("{e}"))?;

    let spec = *plain.spec();
    let seq = Sequence::open(std::path::Path::new(&args[1]), &args[2], (spec.width as u32, spec.height as u32))?;
    let frames: Vec<Vec<u8>> = (0..seq.len()).map(|k| seq.frame_rgb8(k)).collect::<Result<_, _>>()?;
    let gt = seq.gt_poses().context("the sequence has no ground-truth poses")?;
    let gt = Trajectory::from_poses(gt.iter().map(|p| p.to_homogeneous()).collect());

    let d = AlignConfig::DEFAULT;
    let mut settings: Vec<(String, AlignConfig)> = vec![("default".into(), d)];
    if !acceptance_only {
        for translation_levels in [0, 2, 3] {
            settings.push((format!("translation on the {translation_levels} finest levels"), AlignConfig { translation_levels, ..d }));
        }
        for huber in [0.04, 0.1] {
            settings.push((format!("huber {huber}"), AlignConfig { huber, ..d }));
        }
        for (normalise, huber) in [(false, 0.04), (false, 0.2)] {
            settings.push((format!("not normalised, huber {huber}"), AlignConfig { normalise, huber, ..d }));
        }
        for iterations in [[2, 3, 4], [8, 12, 16]] {
            settings.push((format!("iterations {iterations:?}"), AlignConfig { iterations, ..d }));
        }
    }
    for min_gain in [0.01, 0.02, 0.05, 0.1, 0.2] {
        settings.push((format!("min gain {min_gain}"), AlignConfig { min_gain, ..d }));
    }
    for max_rotation_change in [0.01, 0.03] {
        settings.push((format!("max rotation change {max_rotation_change} rad"), AlignConfig { max_rotation_change, ..d }));
    }

    println!("| setting | t_err % | r_err °/100 m | ATE m | refined |");
    println!("|---|---:|---:|---:|---:|");
    let (t, r, a, _) = score(&plain, None, &frames, &gt, &lengths)?;
    println!("| network only | {t:.2} | {r:.2} | {a:.2} | — |");
    for (name, c) in settings {
        let (t, r, a, share) = score(&refine, Some(c), &frames, &gt, &lengths)?;
        println!("| {name} | {t:.2} | {r:.2} | {a:.2} | {share:.2} |");
    }
    Ok(())
}
