//! `dpvo run`: the main job on a host — a KITTI-layout sequence through the
//! core's [`VoPipeline`] (the same code, and so the same bits, as the device
//! `dpvo-fw`), with depth maps, a trajectory, previews and, where ground truth
//! exists, the evaluation figures.
//!
//! Outputs under `OUT/`:
//! - `poses.txt` — one camera-to-world pose per frame, KITTI (`--format kitti`,
//!   [`KittiLine`], byte-identical to `dpvo-fw`) or TUM (`--format tum`);
//! - `depth/%06d.png` — 16-bit depth at network resolution, network units × 256
//!   (byte-identical to `dpvo-fw`); `depth_preview/%06d.png` — colour-mapped;
//! - `trajectory.png` — top view (x–z), the estimate aligned to the ground truth
//!   when `poses/NN.txt` exists; `segment_errors.png` and `scale_drift.png`
//!   ([`crate::eval::scale_drift`]) then too;
//! - `report.json` — what ran and the figures.
//!
//! # Scale
//! Monocular depth and translation share one unknown global scale: `poses.txt`
//! and `depth/` hold **network units**, exactly what the device would report.
//! With ground truth, the odometry figures use the 7-DoF (similarity) alignment
//! of the KITTI tools and the depth figures per-image median scaling; the report
//! gives the alignment's scale factor (`scale_to_gt`), which turns network units
//! into metres for this camera and can be reused on sequences without ground truth.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use dpvo_core::nets::parallel::{ConvPart, Parallelism, MAX_PARTS};
use dpvo_core::pipeline::{quantise_depth, KittiLine, VoPipeline};
use dpvo_core::pose::odometry::FramePose;
use dpvo_core::pose::photometric_align::AlignReport;
use dpvo_core::FlashImage;
use serde_json::json;

use crate::atomic_write::write_atomic;
use crate::cli_error::{CliError, CliResult};
use crate::datasets::kitti::Sequence;
use crate::datasets::synth::{write_sequence, SceneKind, SynthConfig};
use crate::deploy::flash_file::FlashBytes;
use crate::eval::depth::{evaluate_depth_dirs, DepthOptions};
use crate::eval::odometry::{evaluate_odometry, trajectory_distances, OdometryOptions};
use crate::eval::poses_io::PoseFormat;
use crate::eval::{plot, poses_io, Trajectory};

/// The shipped model, relative to the repository root.
pub const SHIPPED_MODEL: &str = "models/tiny.dpvo";

/// `dpvo run`.
#[derive(Debug, Clone, Args)]
pub struct RunArgs {
    /// Flash image (`dpvo export`); default: the shipped model `models/tiny.dpvo`.
    #[arg(long)]
    pub flash: Option<PathBuf>,
    /// Dataset root in KITTI layout; without it a short synthetic tunnel
    /// sequence is generated in a temporary directory (the demo).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Sequence name under DIR/sequences/.
    #[arg(long, default_value = "00")]
    pub sequence: String,
    /// Output directory.
    #[arg(long, default_value = "out/run")]
    pub out: PathBuf,
    /// Run only the first K frames.
    #[arg(long)]
    pub frames: Option<usize>,
    /// Format of `OUT/poses.txt`.
    #[arg(long, value_enum, default_value_t = PoseFormat::Kitti)]
    pub format: PoseFormat,
    /// Segment lengths (m) of the odometry figures; default: 10, 20, … 50 % of
    /// the ground-truth path, or KITTI's 100…800 m for paths of 800 m and more.
    #[arg(long, value_delimiter = ',')]
    pub lengths: Option<Vec<f64>>,
    /// Frames of the demo sequence (without --data; at least 3, one snippet).
    #[arg(long, default_value_t = 150, conflicts_with = "data")]
    pub demo_frames: usize,
    /// Seed of the demo sequence (one the shipped model never saw).
    #[arg(long, default_value_t = 9001, conflicts_with = "data")]
    pub demo_seed: u64,
    /// Cores to split each convolution across (outputs are bit-identical for any count).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Print the report as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// The shipped model's path: `models/tiny.dpvo` under the current directory,
/// else under the repository this binary was built from.
fn shipped_model() -> PathBuf {
    let local = PathBuf::from(SHIPPED_MODEL);
    if local.is_file() {
        return local;
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(SHIPPED_MODEL)
}

/// Default segment lengths for a ground-truth path of `len` metres.
pub fn default_lengths(len: f64) -> Vec<f64> {
    if len >= 800.0 {
        (1..=8).map(|i| 100.0 * i as f64).collect()
    } else {
        (1..=5).map(|k| round_2sig(len * k as f64 / 10.0)).collect()
    }
}

fn round_2sig(x: f64) -> f64 {
    if x <= 0.0 {
        return x;
    }
    let p = 10f64.powf(x.log10().floor() - 1.0);
    (x / p).round() * p
}

/// `OUT/poses.txt` bytes in KITTI format: [`KittiLine`] + `'\n'` per frame,
/// the device's format byte for byte.
pub fn kitti_text(poses: &[FramePose]) -> String {
    poses.iter().map(|p| format!("{}\n", KittiLine::of(p))).collect()
}

fn trajectory_of(poses: &[FramePose]) -> Trajectory {
    Trajectory::from_poses(poses.iter().map(|p| p.pose.to_homogeneous()).collect())
}

/// A [`dpvo_core::nets::parallel::Runner`] on rayon's global pool: its
/// worker threads persist, so a split convolution costs no thread start (a
/// scoped thread per part cost tens of µs per layer, 51 convolutions a frame).
pub fn pool_threads(parts: &mut [ConvPart<'_>], work: &(dyn Fn(&mut ConvPart<'_>) + Sync)) {
    use rayon::prelude::*;
    parts.par_iter_mut().for_each(|p| work(p));
}

/// What `run` did, for the caller and `report.json`.
#[derive(Debug, Clone)]
pub struct RunReport {
    /// The JSON written to `OUT/report.json`.
    pub json: serde_json::Value,
}

/// Runs `dpvo run`.
pub fn run(args: &RunArgs) -> CliResult {
    let report = run_sequence(args)?;
    let text = serde_json::to_string_pretty(&report.json).context("report JSON")?;
    if args.json {
        println!("{text}");
    }
    Ok(())
}

/// Runs a sequence and writes every output; see the module docs.
pub fn run_sequence(args: &RunArgs) -> CliResult<RunReport> {
    if args.frames == Some(0) {
        return Err(CliError::usage("--frames must be at least 1"));
    }
    let (flash_path, flash) = read_flash(args)?;
    let image = flash.image(&flash_path)?;
    let spec = *image.spec();
    let size = (u32::from(spec.width), u32::from(spec.height));
    // Held to the end: a demo sequence lives in this temporary directory.
    let (_demo_dir, data) = sequence_root(args, size)?;
    let seq = Sequence::open(&data, &args.sequence, size)?;
    let n = args.frames.map_or(seq.len(), |k| k.min(seq.len()));
    eprintln!(
        "dpvo run: {} (preset {}, {}x{}{}{}) on {} frames of {} ({}x{} {})",
        flash_path.display(),
        spec.preset.name(),
        size.0,
        size.1,
        if image.pose_mirror_average() { ", pose mirror-averaged" } else { "" },
        if image.pose_photometric_refine() { ", photometric refinement" } else { "" },
        n,
        seq.dir().display(),
        seq.native_size().0,
        seq.native_size().1,
        if seq.is_grayscale() { "gray" } else { "RGB" }
    );

    let camera = intrinsics_mismatch(&image, &seq);
    if let (true, Some(m)) = (image.pose_photometric_refine(), &camera) {
        eprintln!(
            "dpvo run: warning: the image's intrinsics ({}) are not this sequence's ({}); the photometric refinement uses the image's. `dpvo configure --flash F --out F2 --camera-of {},{}` sets the sequence's",
            m.image,
            m.sequence,
            data.display(),
            args.sequence
        );
    }
    let out = &args.out;
    let FramesRun { poses, unreadable, core_s, aligned, wall_s, arena_bytes } = run_frames(&image, &seq, n, args)?;

    let est = trajectory_of(&poses);
    let pose_text = match args.format {
        PoseFormat::Kitti => kitti_text(&poses),
        PoseFormat::Tum => {
            let times: Vec<f64> = match seq.timestamps() {
                Some(t) if t.len() >= n => t[..n].to_vec(),
                _ => (0..n).map(|k| k as f64 / 10.0).collect(),
            };
            poses_io::to_tum_string(&est, &times)?
        }
    };
    write_atomic(&out.join("poses.txt"), pose_text.as_bytes())?;

    let odometry = odometry_figures(&seq, &est, n, args.lengths.clone(), out)?;
    let depth = depth_figures(&seq, &out.join("depth"));

    if aligned.ran > 0 {
        eprintln!(
            "dpvo run: photometric refinement: {} of {} motions refined ({:.1} LM steps each on average)",
            aligned.refined,
            aligned.ran,
            aligned.steps as f64 / aligned.ran as f64
        );
    }
    let ms: Vec<f64> = core_s.iter().map(|s| s * 1e3).collect();
    let json = json!({
        "frames": n,
        "frames_estimated": poses.iter().filter(|p| p.estimated).count(),
        "frames_unreadable": unreadable,
        "flash": flash_path.display().to_string(),
        "flash_bytes": flash.len(),
        "preset": spec.preset.name(),
        "width": size.0,
        "height": size.1,
        "arena_bytes": arena_bytes,
        "threads": args.threads,
        "pose_mirror_average": image.pose_mirror_average(),
        "pose_photometric_refine": image.pose_photometric_refine(),
        "photometric_refine": aligned.json(),
        "intrinsics_mismatch": camera.as_ref().map(|m| json!({ "image": m.image, "sequence": m.sequence })),
        "core_ms_per_frame_mean": ms.iter().sum::<f64>() / ms.len().max(1) as f64,
        "wall_s": wall_s,
        "units": "network units (poses.txt, depth/); scale_to_gt converts to metres",
        "odometry": odometry,
        "depth": depth,
    });
    let text = serde_json::to_string_pretty(&json).context("report JSON")?;
    write_atomic(&out.join("report.json"), format!("{text}\n").as_bytes())?;
    eprintln!("dpvo run: wrote {} ({n} frames in {wall_s:.1} s)", out.display());
    Ok(RunReport { json })
}

/// The flash image `dpvo run` runs: `--flash`, or the shipped model.
fn read_flash(args: &RunArgs) -> CliResult<(PathBuf, FlashBytes)> {
    let flash_path = args.flash.clone().unwrap_or_else(shipped_model);
    if !flash_path.is_file() {
        return Err(CliError::input(
            &flash_path,
            if args.flash.is_some() {
                "no such flash image"
            } else {
                "the shipped model is missing; pass --flash model.dpvo (from `dpvo export`)"
            },
        ));
    }
    let flash = FlashBytes::read(&flash_path)?;
    Ok((flash_path, flash))
}

/// The dataset root: `--data`, or, without it, the demo sequence rendered at
/// the network's `size` into a temporary directory (returned too: the
/// sequence lives as long as it does).
fn sequence_root(args: &RunArgs, size: (u32, u32)) -> CliResult<(Option<tempfile::TempDir>, PathBuf)> {
    if let Some(d) = &args.data {
        return Ok((None, d.clone()));
    }
    if args.demo_frames < 3 {
        return Err(CliError::usage(format!("--demo-frames {}: the demo needs at least 3 frames", args.demo_frames)));
    }
    let demo_dir = tempfile::tempdir().context("creating a temporary directory for the demo")?;
    let cfg = SynthConfig {
        scene: SceneKind::Tunnel,
        frames: args.demo_frames,
        seed: args.demo_seed,
        width: size.0,
        height: size.1,
        movers: 0,
        abrupt: false,
    };
    eprintln!("dpvo run: no --data: rendering a {}-frame synthetic tunnel (seed {}) as the demo", cfg.frames, cfg.seed);
    write_sequence(&cfg, demo_dir.path(), &args.sequence, !args.quiet)?;
    let root = demo_dir.path().to_path_buf();
    Ok((Some(demo_dir), root))
}

/// What the frame loop of [`run_frames`] gives back.
struct FramesRun {
    poses: Vec<FramePose>,
    unreadable: Vec<usize>,
    /// Core time of each frame, seconds.
    core_s: Vec<f64>,
    aligned: Alignments,
    wall_s: f64,
    arena_bytes: usize,
}

/// The first `n` frames of `seq` through the core: writes `OUT/depth/` and
/// `OUT/depth_preview/`; an undecodable frame is a missing frame, and a
/// sequence where none decodes is refused with no output left behind.
fn run_frames(image: &FlashImage<'_>, seq: &Sequence, n: usize, args: &RunArgs) -> CliResult<FramesRun> {
    let size = (u32::from(image.spec().width), u32::from(image.spec().height));
    let out = &args.out;
    let depth_dir = out.join("depth");
    let preview_dir = out.join("depth_preview");
    for d in [&depth_dir, &preview_dir] {
        std::fs::create_dir_all(d).map_err(|e| CliError::input(d, format!("cannot create output directory: {e}")))?;
    }

    let layout = VoPipeline::arena_layout(image);
    let mut arena = vec![0u8; layout.total() + 1];
    let mut vo = VoPipeline::new(image, &mut arena).map_err(|e| anyhow::anyhow!("binding the arena: {e}"))?;
    if args.threads != 1 {
        let par = Parallelism::new(args.threads, pool_threads)
            .map_err(|_| CliError::usage(format!("--threads {}: must be 1 to {MAX_PARTS}", args.threads)))?;
        vo.set_parallelism(par);
    }
    let hw = size.0 as usize * size.1 as usize;
    let mut depth_f = vec![0f32; hw];
    let mut depth_q = vec![0u16; hw];
    let mut poses: Vec<FramePose> = Vec::with_capacity(n);
    let mut unreadable = Vec::new();
    let mut core_s = Vec::with_capacity(n);
    let mut aligned = Alignments::default();
    let bar = progress_bar(n, args.quiet);
    let t0 = Instant::now();
    for k in 0..n {
        let frame = match seq.frame_rgb8(k) {
            Ok(f) => Some(f),
            Err(e) => {
                bar.suspend(|| eprintln!("dpvo run: frame {k} skipped: {e}"));
                unreadable.push(k);
                None
            }
        };
        let t = Instant::now();
        let r = vo.push_frame(frame.as_deref(), &mut depth_f).map_err(|e| anyhow::anyhow!("frame {k}: {e}"))?;
        core_s.push(t.elapsed().as_secs_f64());
        aligned.add(vo.last_alignment());
        poses.extend(r.poses);
        if r.depth_written {
            quantise_depth(&depth_f, &mut depth_q).map_err(|e| anyhow::anyhow!("frame {k}: {e}"))?;
            let name = format!("{k:06}.png");
            write_atomic(&depth_dir.join(&name), &dpvo_firmware_sim::report::encode_depth_png(&depth_q, size.0, size.1)?)?;
            plot::write_depth_preview(&preview_dir.join(&name), &depth_f, size.0 as usize, size.1 as usize)?;
        }
        bar.inc(1);
    }
    poses.extend(vo.finish());
    bar.finish_and_clear();
    if n > 0 && unreadable.len() == n {
        // Nothing was computed: leave no output behind (the directories made
        // above are empty; `remove_dir` removes only empty ones).
        for d in [&depth_dir, &preview_dir, out] {
            let _ = std::fs::remove_dir(d);
        }
        let images = seq.image_path(0).parent().unwrap_or(seq.dir()).to_path_buf();
        return Err(CliError::input(images, format!("none of the {n} frames could be decoded")));
    }
    let wall_s = t0.elapsed().as_secs_f64();
    if poses.len() != n {
        return Err(anyhow::anyhow!("the pipeline gave {} poses for {n} frames", poses.len()).into());
    }
    Ok(FramesRun { poses, unreadable, core_s, aligned, wall_s, arena_bytes: layout.total() })
}

/// The odometry figures against `seq`'s ground truth (JSON `null` without
/// it), and `trajectory.png`, `segment_errors.png`, `scale_drift.png`.
fn odometry_figures(seq: &Sequence, est: &Trajectory, n: usize, lengths: Option<Vec<f64>>, out: &Path) -> CliResult<serde_json::Value> {
    let mut odometry = serde_json::Value::Null;
    let traj_png = out.join("trajectory.png");
    match seq.gt_poses() {
        Some(gt) => {
            let gt = Trajectory::from_poses(gt[..n].iter().map(|p| p.to_homogeneous()).collect());
            let path_len = trajectory_distances(gt.poses()).last().copied().unwrap_or(0.0);
            let lengths = lengths.unwrap_or_else(|| default_lengths(path_len));
            let opts = OdometryOptions { lengths_m: lengths.clone(), ..OdometryOptions::default() };
            match evaluate_odometry(&gt, est, &opts) {
                Ok(r) => {
                    plot::plot_trajectory_report(&traj_png, &r)?;
                    plot::plot_segment_errors(&out.join("segment_errors.png"), &r.per_length)?;
                    plot::plot_scale_drift(&out.join("scale_drift.png"), &r.scale_drift)?;
                    let mut j = r.summary_json();
                    j["align"] = json!(r.align.name());
                    j["lengths_m"] = json!(lengths);
                    j["scale_to_gt"] = json!(r.alignment.scale);
                    j["gt_path_m"] = json!(path_len);
                    eprintln!(
                        "dpvo run: odometry (7dof, lengths {:?} m): t_err {:.3} %, r_err {:.3} °/100m, ATE {:.3} m, RPE {:.4} m / {:.4} °; scale to ground truth {:.4}, scale drift {:.2} % per 100 m (spread {:.2} %, {} windows of {} m)",
                        lengths,
                        r.t_err_pct,
                        r.r_err_deg_per_100m,
                        r.ate_rmse_m,
                        r.rpe_trans_m,
                        r.rpe_rot_deg,
                        r.alignment.scale,
                        r.scale_drift.drift_pct_per_100m,
                        r.scale_drift.spread_pct,
                        r.scale_drift.windows.len(),
                        r.scale_drift.window_m
                    );
                    odometry = j;
                }
                Err(e) => {
                    eprintln!("dpvo run: no odometry figures: {e}");
                    plot_estimate(&traj_png, est)?;
                }
            }
        }
        None => plot_estimate(&traj_png, est)?,
    }
    Ok(odometry)
}

/// The depth figures of `depth_dir` against `seq`'s ground-truth depth (JSON
/// `null` without it).
fn depth_figures(seq: &Sequence, depth_dir: &Path) -> serde_json::Value {
    let mut depth = serde_json::Value::Null;
    let gt_depth = seq.dir().join("depth");
    if seq.has_depth() {
        match evaluate_depth_dirs(&gt_depth, depth_dir, &DepthOptions::default()) {
            Ok(r) => {
                depth = r.summary_json();
                eprintln!("dpvo run: depth (median scaling, {} images): {}", depth["images"], depth);
            }
            Err(e) => eprintln!("dpvo run: no depth figures: {e}"),
        }
    }
    depth
}

/// The image's and the sequence's intrinsics, as `fx fy cx cy` text, when they
/// differ by more than 1 % of the focal length.
struct Mismatch {
    image: String,
    sequence: String,
}

fn intrinsics_mismatch(image: &FlashImage<'_>, seq: &Sequence) -> Option<Mismatch> {
    let a = image.intrinsics();
    let b = crate::learn::warp::Camera::from_index_intrinsics(&seq.intrinsics());
    let (x, y) = ([a.fx, a.fy, a.cx, a.cy], [b.fx, b.fy, b.cx, b.cy]);
    let tol = 0.01 * a.fx.min(a.fy);
    let text = |k: [f32; 4]| format!("fx {:.2} fy {:.2} cx {:.2} cy {:.2}", k[0], k[1], k[2], k[3]);
    x.iter().zip(&y).any(|(p, q)| (p - q).abs() > tol).then(|| Mismatch { image: text(x), sequence: text(y) })
}

/// What the photometric refinement did over a run.
#[derive(Debug, Default)]
struct Alignments {
    ran: usize,
    refined: usize,
    steps: u64,
    cost_drop: f64,
}

impl Alignments {
    fn add(&mut self, report: Option<&AlignReport>) {
        let Some(a) = report else { return };
        self.ran += 1;
        self.steps += u64::from(a.steps);
        if a.refined {
            self.refined += 1;
            self.cost_drop += f64::from(1.0 - a.cost_after / a.cost_before);
        }
    }

    fn json(&self) -> serde_json::Value {
        if self.ran == 0 {
            return serde_json::Value::Null;
        }
        json!({
            "motions": self.ran,
            "refined": self.refined,
            "lm_steps_mean": self.steps as f64 / self.ran as f64,
            "cost_drop_mean_of_refined": if self.refined > 0 { self.cost_drop / self.refined as f64 } else { 0.0 },
        })
    }
}

fn plot_estimate(path: &Path, est: &Trajectory) -> anyhow::Result<()> {
    let xz: Vec<(f64, f64)> = est.poses().iter().map(|p| (p[(0, 3)], p[(2, 3)])).collect();
    plot::plot_trajectory(path, &[], &xz, "estimate (network units, no ground truth)")
}

fn progress_bar(n: usize, quiet: bool) -> indicatif::ProgressBar {
    if quiet {
        return indicatif::ProgressBar::hidden();
    }
    let b = indicatif::ProgressBar::new(n as u64);
    b.set_style(
        indicatif::ProgressStyle::with_template("dpvo run [{bar:40}] {pos}/{len} frames, {per_sec}, eta {eta}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    b
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_lengths_follow_the_path() {
        assert_eq!(default_lengths(1000.0), vec![100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0]);
        assert_eq!(default_lengths(70.0), vec![7.0, 14.0, 21.0, 28.0, 35.0]);
        assert_eq!(default_lengths(253.0), vec![25.0, 51.0, 76.0, 100.0, 130.0]);
    }
}
