//! The simulated edge computer: a read-only flash region, one static RAM
//! arena, the boot check, and the per-frame loop around the core's
//! [`VoPipeline`].
//!
//! Memory, as on the device:
//! - **flash**: the image file, read once into a `Vec<u8>` that is never
//!   written again after loading (and the optional fault injection) and is
//!   handed to the core as `&[u8]`;
//! - **RAM**: one arena (`Vec<u8>`, allocated once at boot) holding both
//!   nets' activations and the three-frame store ([`ArenaLayout`]); it is
//!   filled with [`ARENA_CANARY`] first so the report can say how much of it
//!   the run actually touched;
//! - **outputs**: the depth maps (quantised, u16) and poses of the whole run
//!   and the per-frame timings live in buffers allocated before the loop;
//!   files are written after it.
//!
//! Nothing in the loop allocates; [`crate::alloc_guard`] counts it.

use std::path::Path;
use std::time::{Duration, Instant};

use dpvo_core::flash_writer::SplitMix64;
use dpvo_core::kernels::Backend;
use dpvo_core::nets::parallel::Parallelism;
use dpvo_core::pipeline::{quantise_depth, ArenaLayout, Stage, VoPipeline};
use dpvo_core::pose::odometry::FramePose;
use dpvo_core::FlashImage;

use crate::alloc_guard::{self, Counts};
use crate::cli_error::CliError;
use crate::feed::Frames;

/// The byte the arena is filled with at boot.
pub const ARENA_CANARY: u8 = 0xA5;

/// Reads the flash image once; `flip_bit` flips bit `k` (byte `k / 8`, bit
/// `k % 8`, LSB first) after loading, to emulate a corrupted flash.
/// Only a regular file is read (a FIFO or a device would block or never end).
pub fn load_flash(path: &Path, flip_bit: Option<u64>) -> Result<Vec<u8>, CliError> {
    let meta = std::fs::metadata(path).map_err(|e| CliError::input(path, format!("cannot read flash image: {e}")))?;
    if !meta.is_file() {
        return Err(CliError::input(path, "the flash image is not a regular file"));
    }
    let mut bytes = std::fs::read(path).map_err(|e| CliError::input(path, format!("cannot read flash image: {e}")))?;
    if let Some(k) = flip_bit {
        let bits = bytes.len() as u64 * 8;
        if k >= bits {
            return Err(CliError::input(path, format!("--flip-bit {k} is outside the image ({bits} bits)")));
        }
        bytes[(k / 8) as usize] ^= 1 << (k % 8);
    }
    Ok(bytes)
}

/// The boot check: the core validates the whole image (magic, version,
/// lengths, CRC, spec, tensor table) or the device refuses to start.
pub fn boot<'f>(path: &Path, flash: &'f [u8]) -> Result<FlashImage<'f>, CliError> {
    FlashImage::new_checked(flash).map_err(|e| CliError::input(path, format!("flash image refused: {e}")))
}

/// Run settings.
#[derive(Debug, Clone, Copy)]
pub struct Settings {
    /// Arena bytes (default: [`ArenaLayout::total`] from the header).
    pub arena_bytes: Option<usize>,
    /// Fraction of frames dropped, seeded.
    pub drop_frames: f64,
    /// Camera rate: frame k arrives at `k / fps` seconds and must be done by `(k + 1) / fps`.
    pub fps: Option<f64>,
    /// Seed of the drop pattern.
    pub seed: u64,
    /// How convolutions are split across cores ([`crate::core_pool`]).
    pub parallelism: Parallelism,
    /// Which kernels the nets run.
    pub kernels: &'static Backend,
}

/// Wall times of one frame, seconds.
#[derive(Debug, Clone, Copy, Default)]
pub struct FrameTiming {
    /// From the frame's start to its depth, pose and bookkeeping done.
    pub total: f64,
    /// Frame store + DepthNet.
    pub depth: f64,
    /// PoseNet.
    pub pose: f64,
    /// Pose integration.
    pub integration: f64,
    /// Whether DepthNet ran (frame not dropped).
    pub depth_ran: bool,
    /// Whether PoseNet ran.
    pub pose_ran: bool,
}

/// What a run produced.
#[derive(Debug)]
pub struct RunOutput {
    /// One pose per frame, in order.
    pub poses: Vec<FramePose>,
    /// Quantised depth (metres × 256), `frames · width · height`.
    pub depth: Vec<u16>,
    /// Whether frame k has a depth map (not dropped).
    pub has_depth: Vec<bool>,
    /// Per-frame timings.
    pub timings: Vec<FrameTiming>,
    /// Heap activity inside the loop.
    pub heap_in_loop: Counts,
    /// Frames that finished after the next one was due.
    pub deadline_misses: usize,
    /// Arena bytes allocated.
    pub arena_bytes: usize,
    /// The split the pipeline uses.
    pub layout: ArenaLayout,
    /// Bytes the pipeline uses (layout + alignment skip).
    pub arena_bytes_used: usize,
    /// One past the last arena byte that differs from the canary after the run.
    pub arena_bytes_touched: usize,
    /// Wall time of the loop, seconds.
    pub loop_s: f64,
}

/// The seeded drop pattern: frame k is dropped when a uniform draw is below `p`.
pub fn drop_mask(n: usize, p: f64, seed: u64) -> Vec<bool> {
    let mut rng = SplitMix64(seed ^ 0x6472_6f70); // "drop"
    (0..n).map(|_| ((rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64) < p).collect()
}

/// Boots the pipeline on one arena and runs every frame through it.
pub fn run(image: &FlashImage<'_>, frames: &Frames, s: &Settings) -> Result<RunOutput, CliError> {
    let layout = VoPipeline::arena_layout(image);
    let arena_bytes = s.arena_bytes.unwrap_or(layout.total());
    let mut arena = Vec::new();
    arena
        .try_reserve_exact(arena_bytes)
        .map_err(|e| CliError::usage(format!("--arena-bytes {arena_bytes}: cannot allocate the arena: {e}")))?;
    arena.resize(arena_bytes, ARENA_CANARY);
    let skip = arena.as_ptr().align_offset(2).min(arena.len());
    let spec = *image.spec();
    let hw = spec.width as usize * spec.height as usize;
    let n = frames.count;
    let dropped = drop_mask(n, s.drop_frames, s.seed);

    // Everything the loop writes, allocated now.
    let mut poses: Vec<FramePose> = Vec::with_capacity(n);
    // Filled with a non-zero value, so its pages are committed now: a zeroed
    // allocation would be mapped lazily and grow the resident memory frame
    // by frame inside the loop. Only frames with depth are written out.
    let mut depth_q = vec![u16::MAX; n * hw];
    let mut has_depth = vec![false; n];
    let mut depth_f = vec![0f32; hw];
    let mut timings: Vec<FrameTiming> = Vec::with_capacity(n);
    let period = s.fps.map(|f| Duration::try_from_secs_f64(1.0 / f)).transpose().map_err(|e| CliError::usage(format!("--fps: {e}")))?;
    let mut misses = 0usize;

    let (heap, loop_s, used) = {
        let mut vo = VoPipeline::new(image, &mut arena).map_err(|e| CliError::usage(format!("arena refused: {e}")))?;
        vo.set_parallelism(s.parallelism);
        vo.set_kernels(s.kernels);
        if frames.frame_bytes != vo.frame_bytes() {
            return Err(CliError::internal(format!(
                "feed gives {} bytes a frame, the core wants {}",
                frames.frame_bytes,
                vo.frame_bytes()
            )));
        }
        let used = skip + vo.layout().total();

        let window = alloc_guard::Window::open();
        let t0 = Instant::now();
        for k in 0..n {
            let due = period.map(|p| t0 + p * k as u32);
            if let Some(due) = due {
                let now = Instant::now();
                if due > now {
                    std::thread::sleep(due - now);
                }
            }
            let start = Instant::now();
            let mut marks = [start; 3];
            let mut i = 0;
            let frame = if dropped[k] { None } else { frames.frame(k) };
            let r = vo.push_frame_observed(frame, &mut depth_f, |_: Stage| {
                if i < 3 {
                    marks[i] = Instant::now();
                    i += 1;
                }
            });
            let r = match r {
                Ok(r) => r,
                Err(e) => return Err(CliError::internal(format!("frame {k}: {e}"))),
            };
            if r.depth_written {
                if let Err(e) = quantise_depth(&depth_f, &mut depth_q[k * hw..(k + 1) * hw]) {
                    return Err(CliError::internal(format!("frame {k}: {e}")));
                }
                has_depth[k] = true;
            }
            for p in r.poses {
                poses.push(p);
            }
            let end = Instant::now();
            if let (Some(p), Some(due)) = (period, due) {
                if end > due + p {
                    misses += 1;
                }
            }
            timings.push(FrameTiming {
                total: (end - start).as_secs_f64(),
                depth: (marks[0] - start).as_secs_f64(),
                pose: (marks[1] - marks[0]).as_secs_f64(),
                integration: (marks[2] - marks[1]).as_secs_f64(),
                depth_ran: r.depth_written,
                pose_ran: r.pose_ran,
            });
        }
        let loop_s = t0.elapsed().as_secs_f64();
        let heap = window.close();
        poses.extend(vo.finish());
        (heap, loop_s, used)
    };

    if poses.len() != n || poses.iter().enumerate().any(|(k, p)| p.frame as usize != k) {
        return Err(CliError::internal(format!("the pipeline gave {} poses for {n} frames", poses.len())));
    }
    let touched = arena.iter().rposition(|&b| b != ARENA_CANARY).map_or(0, |i| i + 1);
    Ok(RunOutput {
        poses,
        depth: depth_q,
        has_depth,
        timings,
        heap_in_loop: heap,
        deadline_misses: misses,
        arena_bytes,
        layout,
        arena_bytes_used: used,
        arena_bytes_touched: touched,
        loop_s,
    })
}
