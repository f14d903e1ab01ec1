//! Where a sequence's dark pixels are in ground-truth depth: whether
//! darkness could tell a depth net near from far, or is just common.
//!
//! A pixel is dark when its input luma (the mean of R, G and B over 0–1,
//! `depth_bias_probe`'s rule) is below `DARK` (default 0.2). For each
//! sequence it prints the share of the valid ground-truth pixels that are
//! dark, how the dark pixels split over `depth_breakdown`'s depth bins (and
//! beyond 80 m), and per bin the share of its pixels that are dark.
//!
//! `cargo run --release -p dpvo-trainer --example dark_depth -- DATA SEQ[,SEQ...] [DARK]`
//! (`DATA/sequences/SEQ/` with `image_2/` and `depth/`, as `dpvo synth` writes them).

use anyhow::{bail, Context, Result};
use dpvo_trainer::datasets::Sequence;

/// Upper edges of the ground-truth depth bins, metres (`depth_breakdown`'s);
/// a last bin takes everything beyond.
const BINS_M: [f32; 5] = [5.0, 10.0, 20.0, 40.0, 80.0];
/// Bin names, the last one past `BINS_M`.
const LABELS: [&str; 6] = ["0-5", "5-10", "10-20", "20-40", "40-80", ">80"];

/// Per depth bin: (valid pixels, dark pixels) over the whole sequence.
fn sequence_counts(seq: &Sequence, dark: f32) -> Result<[(u64, u64); LABELS.len()]> {
    let mut counts = [(0u64, 0u64); LABELS.len()];
    for k in 0..seq.len() {
        let Some(gt) = seq.gt_depth(k)? else { continue };
        let rgb = seq.frame_rgb8(k)?;
        for (i, &g) in gt.data.iter().enumerate() {
            if g <= 0.0 {
                continue;
            }
            let c = &mut counts[BINS_M.iter().position(|&e| g < e).unwrap_or(BINS_M.len())];
            c.0 += 1;
            let luma = (u32::from(rgb[3 * i]) + u32::from(rgb[3 * i + 1]) + u32::from(rgb[3 * i + 2])) as f32 / 765.0;
            if luma < dark {
                c.1 += 1;
            }
        }
    }
    Ok(counts)
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (data, seqs, dark) = match args.as_slice() {
        [d, s] => (d, s, 0.2),
        [d, s, t] => (d, s, t.parse::<f32>().context("DARK")?),
        _ => bail!("usage: dark_depth DATA SEQ[,SEQ...] [DARK]"),
    };
    println!("dark: luma < {dark}; bins in metres of ground-truth depth");
    println!("sequence  dark share | dark pixels by depth: {} | dark share within each bin", LABELS.join(" / "));
    for name in seqs.split(',') {
        // Opened once to learn the files' size, then read at that size.
        let native = Sequence::open_with_depth(data.as_ref(), name, (1, 1))?.native_size();
        let seq = Sequence::open_with_depth(data.as_ref(), name, native)?;
        let counts = sequence_counts(&seq, dark)?;
        let total: u64 = counts.iter().map(|c| c.0).sum();
        let dark_total: u64 = counts.iter().map(|c| c.1).sum();
        let ratio = |a: u64, b: u64| a as f64 / b.max(1) as f64;
        let split: Vec<String> = counts.iter().map(|c| format!("{:.2}", ratio(c.1, dark_total))).collect();
        let within: Vec<String> = counts.iter().map(|c| if c.0 == 0 { "-".into() } else { format!("{:.2}", ratio(c.1, c.0)) }).collect();
        println!("{name}  {:.2} | {} | {}", ratio(dark_total, total), split.join(" / "), within.join(" / "));
    }
    Ok(())
}
