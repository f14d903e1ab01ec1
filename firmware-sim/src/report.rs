//! Outputs: `OUT/poses.txt`, `OUT/depth/%06d.png`, the JSON report
//! (`OUT/report.json` and, with `--json`, stdout). Every file is written
//! atomically: to a temporary file in the same directory, then renamed.
//!
//! # Byte formats the host's `dpvo run` shares
//!
//! - `poses.txt`: for every frame in order, [`dpvo_core::pipeline::KittiLine`]
//!   followed by `'\n'` (C's `%.9e` numbers, camera-to-world, KITTI).
//! - `depth/%06d.png`: [`dpvo_core::pipeline::depth_to_u16`] of every pixel,
//!   at network resolution, encoded by the core's
//!   [`dpvo_core::output_format::write_depth_png`] (16-bit gray, stored
//!   deflate blocks: the bytes the C interface and the microcontroller write
//!   too). Dropped frames have no depth file.

use std::path::Path;

use dpvo_core::output_format::{depth_png_len, write_depth_png};
use dpvo_core::pipeline::KittiLine;
use dpvo_core::pose::odometry::FramePose;
use serde::Serialize;

use crate::atomic_write::write_atomic;
use crate::cli_error::CliError;
use crate::device::{FrameTiming, RunOutput};

/// The `poses.txt` bytes: one [`KittiLine`] and `'\n'` per frame.
pub fn poses_text(poses: &[FramePose]) -> String {
    let mut s = String::with_capacity(poses.len() * 200);
    for p in poses {
        use std::fmt::Write as _;
        let _ = writeln!(s, "{}", KittiLine::of(p));
    }
    s
}

/// A 16-bit grayscale PNG of a quantised depth map (`width · height` values).
pub fn encode_depth_png(depth: &[u16], width: u32, height: u32) -> Result<Vec<u8>, CliError> {
    let (w, h) = (width as usize, height as usize);
    let len = depth_png_len(w, h).ok_or_else(|| CliError::internal(format!("a {w}x{h} depth PNG is too large")))?;
    let mut png = vec![0u8; len];
    write_depth_png(depth, w, h, &mut png).map_err(|e| CliError::internal(format!("depth PNG: {e}")))?;
    Ok(png)
}

/// Writes `OUT/poses.txt` and `OUT/depth/%06d.png`.
pub fn write_outputs(out: &Path, run: &RunOutput, width: u32, height: u32) -> Result<(), CliError> {
    write_atomic(&out.join("poses.txt"), poses_text(&run.poses).as_bytes())?;
    let depth_dir = out.join("depth");
    let hw = width as usize * height as usize;
    for (k, &has) in run.has_depth.iter().enumerate() {
        if has {
            let png = encode_depth_png(&run.depth[k * hw..(k + 1) * hw], width, height)?;
            write_atomic(&depth_dir.join(format!("{k:06}.png")), &png)?;
        }
    }
    Ok(())
}

/// p50, p99 and max of a sample, milliseconds (nearest rank; zeros when empty).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Stats {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Maximum.
    pub max: f64,
}

impl Stats {
    /// Of seconds, reported in milliseconds.
    pub fn of_seconds(mut v: Vec<f64>) -> Stats {
        if v.is_empty() {
            return Stats::default();
        }
        v.sort_by(f64::total_cmp);
        let rank = |q: f64| v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1] * 1e3;
        Stats { p50: rank(0.50), p99: rank(0.99), max: v[v.len() - 1] * 1e3 }
    }
}

/// The JSON report (docs/design.md §7 keys first).
#[derive(Debug, Serialize)]
pub struct Report {
    /// Frames run (dropped ones included).
    pub frames: usize,
    /// Heap allocations (incl. reallocations) inside the per-frame loop: 0.
    pub allocations_in_loop: u64,
    /// RAM arena bytes (from the header, or `--arena-bytes`).
    pub arena_bytes: usize,
    /// Arena bytes the pipeline uses (DepthNet + PoseNet + frame store).
    pub arena_bytes_used: usize,
    /// Flash image bytes.
    pub flash_bytes: usize,
    /// Per-frame latency, median, ms.
    pub latency_ms_p50: f64,
    /// Per-frame latency, 99th percentile, ms.
    pub latency_ms_p99: f64,
    /// Per-frame latency, maximum, ms.
    pub latency_ms_max: f64,
    /// DepthNet (with the copy into the frame store), ms, over frames it ran on.
    pub depth_ms_p50: f64,
    /// DepthNet, 99th percentile, ms.
    pub depth_ms_p99: f64,
    /// DepthNet, maximum, ms.
    pub depth_ms_max: f64,
    /// PoseNet (ego-motion head), ms, over frames it ran on.
    pub pose_ms_p50: f64,
    /// PoseNet, 99th percentile, ms.
    pub pose_ms_p99: f64,
    /// PoseNet, maximum, ms.
    pub pose_ms_max: f64,
    /// Pose integration, ms, over all frames.
    pub integration_ms_p50: f64,
    /// Integration, 99th percentile, ms.
    pub integration_ms_p99: f64,
    /// Integration, maximum, ms.
    pub integration_ms_max: f64,
    /// Frames not done before the next one was due (0 without `--fps`).
    pub deadline_misses: usize,
    /// `--fps`, if pacing.
    pub fps: Option<f64>,
    /// Frames dropped by `--drop-frames` (an unreadable frame counts as unreadable).
    pub frames_dropped: usize,
    /// Indices of the frames that could not be decoded (pushed as missing frames).
    pub frames_unreadable: Vec<usize>,
    /// Frames whose pose was estimated (the rest hold the last good pose).
    pub frames_estimated: usize,
    /// Heap deallocations inside the loop.
    pub deallocations_in_loop: u64,
    /// Arena parts: DepthNet, PoseNet, frame store.
    pub arena_depth_bytes: usize,
    /// PoseNet's part.
    pub arena_pose_bytes: usize,
    /// The frame store's part.
    pub arena_frame_store_bytes: usize,
    /// One past the last arena byte the run wrote (measured with a canary fill).
    pub arena_bytes_touched: usize,
    /// Decoding and resizing all frames before the loop, ms.
    pub feed_ms: f64,
    /// The loop's wall time, ms.
    pub loop_ms: f64,
    /// Frames per second the loop achieved.
    pub loop_fps: f64,
    /// Network preset name.
    pub preset: &'static str,
    /// Network input width.
    pub width: u32,
    /// Network input height.
    pub height: u32,
    /// The image directory read.
    pub image_dir: String,
    /// Source frame size (width, height) of frame 0.
    pub source_size: (u32, u32),
    /// The resize filter of the feed.
    pub resize_filter: &'static str,
    /// Cores the convolutions were split across.
    pub threads: usize,
    /// Whether the image's mirror-average flag made PoseNet run twice per snippet.
    pub pose_mirror_average: bool,
    /// Whether the image's photometric-refinement flag made the core align each motion.
    pub pose_photometric_refine: bool,
}

/// Inputs of [`Report::new`] that do not come from the run.
#[derive(Debug)]
pub struct Context<'a> {
    /// Flash image bytes.
    pub flash_bytes: usize,
    /// `--fps`.
    pub fps: Option<f64>,
    /// Feed time, ms.
    pub feed_ms: f64,
    /// Preset name.
    pub preset: &'static str,
    /// Network size.
    pub size: (u32, u32),
    /// Image directory.
    pub image_dir: &'a Path,
    /// Source frame size.
    pub source_size: (u32, u32),
    /// Cores the convolutions were split across.
    pub threads: usize,
    /// The image's mirror-average flag.
    pub pose_mirror_average: bool,
    /// The image's photometric-refinement flag.
    pub pose_photometric_refine: bool,
    /// Indices of the frames that could not be decoded.
    pub unreadable: &'a [usize],
}

impl Report {
    /// Summarises a run.
    pub fn new(run: &RunOutput, cx: &Context<'_>) -> Report {
        let t = &run.timings;
        let pick = |f: fn(&FrameTiming) -> Option<f64>| Stats::of_seconds(t.iter().filter_map(f).collect());
        let total = pick(|x| Some(x.total));
        let depth = pick(|x| x.depth_ran.then_some(x.depth));
        let pose = pick(|x| x.pose_ran.then_some(x.pose));
        let integ = pick(|x| Some(x.integration));
        let frames = run.poses.len();
        Report {
            frames,
            allocations_in_loop: run.heap_in_loop.allocations,
            arena_bytes: run.arena_bytes,
            arena_bytes_used: run.arena_bytes_used,
            flash_bytes: cx.flash_bytes,
            latency_ms_p50: total.p50,
            latency_ms_p99: total.p99,
            latency_ms_max: total.max,
            depth_ms_p50: depth.p50,
            depth_ms_p99: depth.p99,
            depth_ms_max: depth.max,
            pose_ms_p50: pose.p50,
            pose_ms_p99: pose.p99,
            pose_ms_max: pose.max,
            integration_ms_p50: integ.p50,
            integration_ms_p99: integ.p99,
            integration_ms_max: integ.max,
            deadline_misses: run.deadline_misses,
            fps: cx.fps,
            frames_dropped: run.has_depth.iter().filter(|&&h| !h).count() - cx.unreadable.len(),
            frames_unreadable: cx.unreadable.to_vec(),
            frames_estimated: run.poses.iter().filter(|p| p.estimated).count(),
            deallocations_in_loop: run.heap_in_loop.deallocations,
            arena_depth_bytes: run.layout.depth,
            arena_pose_bytes: run.layout.pose,
            arena_frame_store_bytes: run.layout.frames,
            arena_bytes_touched: run.arena_bytes_touched,
            feed_ms: cx.feed_ms,
            loop_ms: run.loop_s * 1e3,
            loop_fps: if run.loop_s > 0.0 { frames as f64 / run.loop_s } else { 0.0 },
            preset: cx.preset,
            width: cx.size.0,
            height: cx.size.1,
            image_dir: cx.image_dir.display().to_string(),
            source_size: cx.source_size,
            resize_filter: "dpvo_core::resize (area down, bilinear up)",
            threads: cx.threads,
            pose_mirror_average: cx.pose_mirror_average,
            pose_photometric_refine: cx.pose_photometric_refine,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::encode_depth_png;

    /// The core's depth PNG is a PNG: the `image` crate reads back every
    /// value, across a stored-block boundary (a 200×200 map is 80 200 raw
    /// bytes, two blocks) and on a one-pixel map.
    #[test]
    fn depth_pngs_decode_to_their_values() {
        for (w, h) in [(200u32, 200u32), (1, 1), (240, 80)] {
            let values: Vec<u16> = (0..w * h).map(|i| (i.wrapping_mul(2_654_435_761) >> 7) as u16).collect();
            let png = encode_depth_png(&values, w, h).unwrap();
            let img = image::load_from_memory_with_format(&png, image::ImageFormat::Png).unwrap();
            assert_eq!((img.width(), img.height()), (w, h));
            let luma = img.into_luma16();
            assert_eq!(luma.as_raw(), &values, "{w}x{h}");
        }
    }
}
