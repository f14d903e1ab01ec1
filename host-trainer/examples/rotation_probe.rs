//! Does a PoseNet see rotation? Turns the cameras of the previous and the next
//! frame of real snippets by known yaws (the exact homography of
//! `dpvo_trainer::learn::train::rotation_aug`) and prints the yaw the core's PoseNet
//! predicts for each.
//!
//! A network that has learned rotation predicts about `+θ` for the previous
//! slot and `+θ` for the next slot (`T_{t→s'} = R_θ · T_{t→s}`, and the
//! frames' own motion is near zero on straight stretches).
//!
//! `cargo run --release -p dpvo-trainer --example rotation_probe -- FLASH DATA SEQ [FRAME...]`

use anyhow::{bail, Context, Result};
use dpvo_core::{FlashImage, Frame, PoseNet};
use dpvo_trainer::datasets::Sequence;
use dpvo_trainer::learn::train::rotation_aug::rotate_view;
use dpvo_trainer::learn::warp::Camera;

const YAWS_DEG: [f64; 6] = [0.0, 1.0, 2.0, 4.0, 6.0, 8.0];

/// RGB8 HWC ↔ planar f32 `[3, H, W]` for `rotate_view`.
fn turned(px: &[u8], w: usize, h: usize, cam: &Camera, yaw: f64) -> Vec<u8> {
    let hw = w * h;
    let mut planes = vec![0f32; 3 * hw];
    for (i, p) in px.chunks_exact(3).enumerate() {
        for c in 0..3 {
            planes[c * hw + i] = p[c] as f32;
        }
    }
    let mut out = vec![0f32; 3 * hw];
    rotate_view(&planes, &mut out, w, h, cam, [0.0, yaw, 0.0]);
    let mut rgb = vec![0u8; 3 * hw];
    for i in 0..hw {
        for c in 0..3 {
            rgb[3 * i + c] = out[c * hw + i].round().clamp(0.0, 255.0) as u8;
        }
    }
    rgb
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 3 {
        bail!("usage: rotation_probe FLASH DATA SEQ [FRAME...]");
    }
    let bytes = std::fs::read(&args[0]).with_context(|| format!("reading {}", args[0]))?;
    let img = FlashImage::new_checked(&bytes).map_err(|e| anyhow::anyhow!("{}: {e}", args[0]))?;
    let spec = *img.spec();
    let (w, h) = (spec.width as usize, spec.height as usize);
    let k = img.intrinsics();
    let cam = Camera { fx: k.fx, fy: k.fy, cx: k.cx, cy: k.cy };
    let seq = Sequence::open(std::path::Path::new(&args[1]), &args[2], (w as u32, h as u32))?;
    let frames: Vec<usize> = if args.len() > 3 {
        args[3..].iter().map(|s| s.parse().context("frame index")).collect::<Result<_>>()?
    } else {
        vec![seq.len() / 4, seq.len() / 2, 3 * seq.len() / 4]
    };
    let mut arena = vec![0u8; PoseNet::arena_bytes(&img) + 16];
    let mut net = PoseNet::new(&img, &mut arena).map_err(|e| anyhow::anyhow!("PoseNet: {e}"))?;
    println!("| frame | applied yaw ° | predicted yaw, prev slot ° | predicted yaw, next slot ° |");
    println!("|---|---:|---:|---:|");
    for &f in &frames {
        if f == 0 || f + 1 >= seq.len() {
            bail!("frame {f}: needs a previous and a next frame (sequence has {})", seq.len());
        }
        let (p, t, n) = (seq.frame_rgb8(f - 1)?, seq.frame_rgb8(f)?, seq.frame_rgb8(f + 1)?);
        for deg in YAWS_DEG {
            let yaw = deg.to_radians();
            let (pp, nn) = (turned(&p, w, h, &cam, yaw), turned(&n, w, h, &cam, yaw));
            let out = net.run([Frame::Rgb(&pp), Frame::Rgb(&t), Frame::Rgb(&nn)], None).map_err(|e| anyhow::anyhow!("PoseNet: {e}"))?;
            println!(
                "| {f} | {deg:.0} | {:.3} | {:.3} |",
                (out.prev.rotation[1] as f64).to_degrees(),
                (out.next.rotation[1] as f64).to_degrees()
            );
        }
    }
    Ok(())
}
