//! Writes the documentation previews `docs/synth_urban.png` and `docs/synth_tunnel.png`
//! (RGB above colour-mapped depth, three frames of each scene at 416×128; urban with
//! four moving cars).
//!
//! ```text
//! cargo run --release -p dpvo-trainer --example synth_preview
//! ```
//!
//! Environment: `DPVO_PREVIEW_DIR` overrides the output directory (default: the
//! workspace's `docs/`), `DPVO_PREVIEW_FRAMES` the frames (default `0,60,140`),
//! `DPVO_PREVIEW_SEED` the seed (default 1).

use std::path::{Path, PathBuf};

use anyhow::Context;
use dpvo_trainer::datasets::kitti::format::encode_rgb_png;
use dpvo_trainer::datasets::synth::preview::strip;
use dpvo_trainer::datasets::{SceneKind, SynthConfig, Synthesizer};

fn write_preview(dir: &Path, scene: SceneKind, seed: u64, frames: &[usize], movers: usize) -> anyhow::Result<()> {
    let last = frames.iter().max().context("no frames to preview")?;
    let cfg = SynthConfig { scene, frames: last + 1, seed, width: 416, height: 128, movers, abrupt: false };
    let synth = Synthesizer::new(&cfg);
    let rendered: Vec<_> = frames.iter().map(|&i| synth.render(i)).collect();
    let (w, h, rgb) = strip(&rendered);
    let path = dir.join(format!("synth_{}.png", scene.name()));
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    std::fs::write(&path, encode_rgb_png(w, h, &rgb)?).with_context(|| format!("writing {}", path.display()))?;
    eprintln!("wrote {}", path.display());
    Ok(())
}

fn main() -> anyhow::Result<()> {
    let dir = std::env::var_os("DPVO_PREVIEW_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs")));
    let frames: Vec<usize> = match std::env::var("DPVO_PREVIEW_FRAMES") {
        Ok(s) => s
            .split(',')
            .map(|f| f.trim().parse().with_context(|| format!("DPVO_PREVIEW_FRAMES: not a frame index: {f:?}")))
            .collect::<anyhow::Result<_>>()?,
        Err(_) => vec![0, 60, 140],
    };
    let seed = match std::env::var("DPVO_PREVIEW_SEED") {
        Ok(s) => s.parse().with_context(|| format!("DPVO_PREVIEW_SEED: not a seed: {s:?}"))?,
        Err(_) => 1,
    };
    write_preview(&dir, SceneKind::Urban, seed, &frames, 4)?;
    write_preview(&dir, SceneKind::Tunnel, seed, &frames, 0)?;
    Ok(())
}
