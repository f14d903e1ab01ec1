//! The synthetic sequence generator behind `dpvo synth`: builds a seeded scene and
//! camera trajectory, renders frames, and writes them in KITTI odometry layout.
//!
//! Output (docs/design.md §6), for dataset root `DIR` and sequence `NN`:
//! - `DIR/sequences/NN/image_2/%06d.png`: 8-bit sRGB frames;
//! - `DIR/sequences/NN/depth/%06d.png`: 16-bit depth along the optical axis, metres ×
//!   256 (rounded), 0 where there is no surface (sky) or beyond 255.99 m;
//! - `DIR/sequences/NN/calib.txt`: `P0:`–`P3:` (all `K [I | 0]`, monocular) and `Tr:`;
//! - `DIR/sequences/NN/times.txt`: 10 Hz timestamps, seconds;
//! - `DIR/poses/NN.txt`: camera-to-world `[R | t]` per frame, row-major, world = the
//!   first camera (its pose is the identity), KITTI axes (x right, y down, z forward).

pub mod camera_path;
pub mod geom;
pub mod noise;
pub mod preview;
pub mod render;
pub mod rng;
pub mod scene_tunnel;
pub mod scene_urban;
pub mod texture;
mod tunnel_materials;
mod urban_materials;
mod urban_strip;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use dpvo_core::output_format::KittiLine;
use rayon::prelude::*;

use crate::atomic_write::write_atomic;
use crate::datasets::camera::{pose_to_row_major, IndexIntrinsics, Pose};
use crate::datasets::kitti::format::{encode_depth_png, encode_rgb_png};
use camera_path::camera_poses;
use render::{render, RenderedFrame};
use scene_tunnel::TunnelScene;
use scene_urban::UrbanScene;

/// Frame rate of the synthetic sequences (KITTI's), frames per second.
pub const FPS: f64 = 10.0;

/// Scene family.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SceneKind {
    /// Street canyon in daylight: road, facades, parked cars, trees, sky.
    Urban,
    /// Mine drift lit only by a head lamp: turns, junctions, slopes, haze.
    Tunnel,
}

impl SceneKind {
    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            SceneKind::Urban => "urban",
            SceneKind::Tunnel => "tunnel",
        }
    }
}

/// What to generate.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthConfig {
    /// Scene family.
    pub scene: SceneKind,
    /// Number of frames.
    pub frames: usize,
    /// Seed: equal configs give byte-identical output.
    pub seed: u64,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Independently moving cars (urban only).
    pub movers: usize,
    /// Sudden jolts in the camera motion.
    pub abrupt: bool,
}

#[derive(Debug)]
enum World {
    Urban(UrbanScene),
    Tunnel(TunnelScene),
}

/// A ready-to-render synthetic sequence.
#[derive(Debug)]
pub struct Synthesizer {
    cfg: SynthConfig,
    world: World,
    intrinsics: IndexIntrinsics,
    /// Camera-to-map poses (the scene's own frame, y up).
    map_poses: Vec<Pose>,
    /// Camera-to-world poses, world = first camera.
    poses: Vec<Pose>,
}

impl Synthesizer {
    /// Builds the scene and trajectory for `cfg` (deterministic in `cfg.seed`).
    pub fn new(cfg: &SynthConfig) -> Synthesizer {
        let frames = cfg.frames.max(1);
        let (world, line, motion) = match cfg.scene {
            SceneKind::Urban => {
                let s = UrbanScene::new(cfg.seed, frames, cfg.movers);
                let line = s.centreline().clone();
                let m = s.motion(cfg.abrupt);
                (World::Urban(s), line, m)
            }
            SceneKind::Tunnel => {
                let s = TunnelScene::new(cfg.seed, frames);
                let line = s.centreline().clone();
                let m = s.motion(cfg.abrupt);
                (World::Tunnel(s), line, m)
            }
        };
        let (map_poses, _) = camera_poses(&line, &motion, frames, cfg.seed);
        let inv0 = map_poses[0].inverse();
        let mut poses: Vec<Pose> = map_poses.iter().map(|p| inv0 * p).collect();
        poses[0] = Pose::identity();
        Synthesizer { cfg: cfg.clone(), world, intrinsics: IndexIntrinsics::kitti_like(cfg.width, cfg.height), map_poses, poses }
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// Always false (a sequence has at least one frame).
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// The camera intrinsics (KITTI-like for the configured size).
    pub fn intrinsics(&self) -> IndexIntrinsics {
        self.intrinsics
    }

    /// Camera-to-world pose of frame `i` (world = camera of frame 0), metres.
    pub fn pose(&self, i: usize) -> Pose {
        self.poses[i]
    }

    /// Renders frame `i` (RGB and exact depth).
    pub fn render(&self, i: usize) -> RenderedFrame {
        let cam = &self.map_poses[i];
        match &self.world {
            World::Urban(s) => render(s, i, cam, &self.intrinsics),
            World::Tunnel(s) => render(s, i, cam, &self.intrinsics),
        }
    }

    /// The configuration this sequence was built from.
    pub fn config(&self) -> &SynthConfig {
        &self.cfg
    }
}

/// What [`write_sequence`] wrote.
#[derive(Debug, Clone)]
pub struct SynthSummary {
    /// `DIR/sequences/NN`.
    pub sequence_dir: PathBuf,
    /// Frames written.
    pub frames: usize,
    /// Wall-clock seconds spent.
    pub seconds: f64,
}

/// `calib.txt` contents for intrinsics `k`: `P0:`–`P3:` = `K [I | 0]` and
/// `Tr:` = identity, each 12 numbers as the core writes a KITTI pose line.
pub fn calib_text(k: &IndexIntrinsics) -> String {
    let p = KittiLine(k.projection_row_major());
    let tr = KittiLine([1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
    format!("P0: {p}\nP1: {p}\nP2: {p}\nP3: {p}\nTr: {tr}\n")
}

/// Renders `cfg` and writes it under `root` as sequence `sequence` in KITTI layout.
/// Shows a progress bar on stderr when `progress` is set (and stderr is a terminal).
pub fn write_sequence(cfg: &SynthConfig, root: &Path, sequence: &str, progress: bool) -> anyhow::Result<SynthSummary> {
    let start = Instant::now();
    let synth = Synthesizer::new(cfg);
    let seq_dir = root.join("sequences").join(sequence);
    let image_dir = seq_dir.join("image_2");
    let depth_dir = seq_dir.join("depth");
    for d in [&image_dir, &depth_dir, &root.join("poses")] {
        std::fs::create_dir_all(d).with_context(|| format!("creating directory {}", d.display()))?;
    }
    write_atomic(&seq_dir.join("calib.txt"), calib_text(&synth.intrinsics()).as_bytes())?;
    let times: String = (0..synth.len()).map(|i| format!("{:.6e}\n", i as f64 / FPS)).collect();
    write_atomic(&seq_dir.join("times.txt"), times.as_bytes())?;
    let bar = if progress {
        let b = indicatif::ProgressBar::new(synth.len() as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template("{prefix} [{bar:40}] {pos}/{len} frames, {per_sec}, eta {eta}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        b.set_prefix(format!("synth {}", cfg.scene.name()));
        b
    } else {
        indicatif::ProgressBar::hidden()
    };
    // Frames are independent: render and write a few at a time in parallel (each
    // frame is also parallel over rows), so file syncs overlap with rendering.
    let chunk = 4 * rayon::current_num_threads().max(1);
    let indices: Vec<usize> = (0..synth.len()).collect();
    for block in indices.chunks(chunk) {
        block.par_iter().try_for_each(|&i| -> anyhow::Result<()> {
            let f = synth.render(i);
            let name = format!("{i:06}.png");
            write_atomic(&image_dir.join(&name), &encode_rgb_png(f.width, f.height, &f.rgb)?)?;
            write_atomic(&depth_dir.join(&name), &encode_depth_png(f.width, f.height, &f.depth)?)?;
            bar.inc(1);
            Ok(())
        })?;
    }
    let poses: String = (0..synth.len()).map(|i| format!("{}\n", KittiLine(pose_to_row_major(&synth.pose(i))))).collect();
    write_atomic(&root.join("poses").join(format!("{sequence}.txt")), poses.as_bytes())?;
    bar.finish_and_clear();
    Ok(SynthSummary { sequence_dir: seq_dir, frames: synth.len(), seconds: start.elapsed().as_secs_f64() })
}
