//! `dpvo eval odometry|depth` (docs/design.md §7): the library evaluation with a
//! readable report on stdout, or with `--json` exactly one JSON object on stdout
//! (and a one-line account of what was done on stderr).

use std::path::{Path, PathBuf};

use super::depth::{evaluate_depth_dirs, DepthOptions, DepthReport};
use super::odometry::{evaluate_odometry, AlignMode, OdometryOptions, OdometryReport};
use super::poses_io::{associate_by_timestamp, read_kitti, read_tum, PoseFormat};
use super::{plot, EvalError, Trajectory};
use crate::cli_error::{CliError, CliResult};

/// Largest timestamp difference (s) when matching TUM estimates to ground truth.
const TUM_MAX_DT_S: f64 = 0.02;

/// `dpvo eval` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum EvalCommand {
    /// KITTI odometry metrics (t_err, r_err, ATE, RPE) as the kitti-odom-eval tool computes them.
    Odometry(OdometryArgs),
    /// Depth metrics (AbsRel, SqRel, RMSE, RMSE log, δ<1.25ᵏ) of 16-bit PNG depth maps.
    Depth(DepthArgs),
}

/// Arguments of `dpvo eval odometry`.
#[derive(Debug, clap::Args)]
pub struct OdometryArgs {
    /// Ground-truth poses.
    pub gt: PathBuf,
    /// Estimated poses.
    pub est: PathBuf,
    /// Alignment of the estimate to the ground truth before measuring.
    #[arg(long, value_enum, default_value_t = AlignMode::SevenDof)]
    pub align: AlignMode,
    /// Segment lengths in metres, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "100,200,300,400,500,600,700,800")]
    pub lengths: Vec<f64>,
    /// Start a segment every STEP ground-truth frames.
    #[arg(long, default_value_t = 10)]
    pub step: usize,
    /// Window of the scale drift, metres of ground-truth travel.
    #[arg(long, default_value_t = crate::eval::scale_drift::DEFAULT_WINDOW_M)]
    pub scale_window: f64,
    /// Format of both pose files.
    #[arg(long, value_enum, default_value_t = PoseFormat::Kitti)]
    pub format: PoseFormat,
    /// Write trajectory.png, segment_errors.png and scale_drift.png into this directory.
    #[arg(long, value_name = "DIR")]
    pub plot: Option<PathBuf>,
    /// Print one JSON object (t_err_pct, r_err_deg_per_100m, ate_rmse_m, rpe_trans_m, rpe_rot_deg, segments,
    /// scale_drift_pct_per_100m, scale_spread_pct, scale_windows).
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `dpvo eval depth`.
#[derive(Debug, clap::Args)]
pub struct DepthArgs {
    /// Directory of ground-truth depth PNGs (metres × 256, 0 = none), e.g. 000000.png.
    pub gt_dir: PathBuf,
    /// Directory of predicted depth PNGs with the same names.
    pub pred_dir: PathBuf,
    /// Ground truth is valid above this depth (m); predictions are clamped to it.
    #[arg(long, default_value_t = 1e-3)]
    pub min: f32,
    /// Ground truth is valid below this depth (m); predictions are clamped to it.
    #[arg(long, default_value_t = 80.0)]
    pub max: f32,
    /// Do not scale each prediction by median(gt) / median(pred).
    #[arg(long)]
    pub no_median_scaling: bool,
    /// Evaluate only inside the crop of Garg et al.
    #[arg(long)]
    pub garg_crop: bool,
    /// Print one JSON object (abs_rel, sq_rel, rmse, rmse_log, a1, a2, a3, images).
    #[arg(long)]
    pub json: bool,
}

/// Runs `dpvo eval`.
pub fn run(cmd: &EvalCommand) -> CliResult {
    match cmd {
        EvalCommand::Odometry(a) => run_odometry(a),
        EvalCommand::Depth(a) => run_depth(a),
    }
}

/// Maps a library error to the CLI's: bad input (exit 2) names the files.
fn cli_error(e: EvalError, context: &str) -> CliError {
    match e {
        EvalError::File { .. } => CliError::usage(e),
        EvalError::Invalid(msg) => CliError::usage(format!("{context}: {msg}")),
        EvalError::Internal(e) => CliError::Internal(e),
    }
}

fn read_poses(path: &Path, format: PoseFormat) -> CliResult<Trajectory> {
    let t = match format {
        PoseFormat::Kitti => read_kitti(path),
        PoseFormat::Tum => read_tum(path),
    }
    .map_err(|e| cli_error(e, &path.display().to_string()))?;
    if t.is_empty() {
        return Err(CliError::input(path, "no poses"));
    }
    Ok(t)
}

fn run_odometry(a: &OdometryArgs) -> CliResult {
    let pair = format!("{} against {}", a.est.display(), a.gt.display());
    if a.step == 0 {
        return Err(CliError::usage("--step must be at least 1 frame"));
    }
    let gt = read_poses(&a.gt, a.format)?;
    let mut est = read_poses(&a.est, a.format)?;
    if a.format == PoseFormat::Tum {
        est = associate_by_timestamp(&gt, &est, TUM_MAX_DT_S).map_err(|e| cli_error(e, &pair))?;
    }
    let opts = OdometryOptions { align: a.align, lengths_m: a.lengths.clone(), step_frames: a.step, scale_window_m: a.scale_window };
    let r = evaluate_odometry(&gt, &est, &opts).map_err(|e| cli_error(e, &pair))?;
    if let Some(dir) = &a.plot {
        plot::plot_trajectory_report(&dir.join("trajectory.png"), &r)?;
        plot::plot_segment_errors(&dir.join("segment_errors.png"), &r.per_length)?;
        plot::plot_scale_drift(&dir.join("scale_drift.png"), &r.scale_drift)?;
    }
    let short = lengths_note(&r);
    if a.json {
        eprintln!("dpvo eval odometry: {}{short}", what_was_done(&r));
        println!("{}", r.summary_json());
    } else {
        print!("{}", odometry_table(a, &r));
        if let Some(dir) = &a.plot {
            let names = ["trajectory.png", "segment_errors.png", "scale_drift.png"].map(|f| dir.join(f).display().to_string());
            println!("plots        {}", names.join(", "));
        }
        if !short.is_empty() {
            eprintln!("dpvo eval odometry: note{short}");
        }
    }
    Ok(())
}

fn lengths_note(r: &OdometryReport) -> String {
    let none = r.lengths_without_segments();
    if none.is_empty() {
        return String::new();
    }
    let l: Vec<String> = none.iter().map(|l| format!("{l}")).collect();
    format!("; no segment of {} m fits (too long), those lengths are left out of the means", l.join(", "))
}

/// Rotation angle of an alignment, degrees.
fn angle_deg(r: &OdometryReport) -> f64 {
    let m = &r.alignment.rotation;
    (0.5 * (m.trace() - 1.0)).clamp(-1.0, 1.0).acos().to_degrees()
}

fn what_was_done(r: &OdometryReport) -> String {
    let align = match r.align {
        AlignMode::None => "no alignment".to_string(),
        AlignMode::Scale => format!("scale-only fit, scale {:.6}", r.alignment.scale),
        AlignMode::Scale7Dof => format!("7-DoF Umeyama fit, only its scale {:.6} applied", r.alignment.scale),
        AlignMode::SevenDof => format!(
            "7-DoF Umeyama alignment: scale {:.6}, rotation {:.3}°, translation {:.3} m",
            r.alignment.scale,
            angle_deg(r),
            r.alignment.translation.norm()
        ),
        AlignMode::SixDof => {
            format!("6-DoF Umeyama alignment: rotation {:.3}°, translation {:.3} m", angle_deg(r), r.alignment.translation.norm())
        }
    };
    format!(
        "{} of {} ground-truth poses matched (frames {}..={}), both rebased on frame {}; {align}; {} segments",
        r.poses_matched, r.gt_poses, r.frame_range.0, r.frame_range.1, r.frame_range.0, r.segments
    )
}

fn odometry_table(a: &OdometryArgs, r: &OdometryReport) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let opt = |v: Option<f64>| v.map_or_else(|| "-".to_string(), |v| format!("{v:.3}"));
    let _ = writeln!(s, "ground truth {} ({} poses)", a.gt.display(), r.gt_poses);
    let _ = writeln!(
        s,
        "estimate     {} ({} poses; {} of {} ground-truth poses matched, frames {}..={})",
        a.est.display(),
        r.poses_matched,
        r.poses_matched,
        r.gt_poses,
        r.frame_range.0,
        r.frame_range.1
    );
    let _ = writeln!(s, "rebased      both on frame {}", r.frame_range.0);
    let _ = writeln!(s, "alignment    --align {}: {}", r.align.name(), what_was_done(r).split("; ").nth(1).unwrap_or(""));
    let _ = writeln!(s, "segments     {} (starting every {} frames)\n", r.segments, a.step);
    let _ = writeln!(s, "{:>12} {:>9} {:>10} {:>15}", "length (m)", "segments", "t_err (%)", "r_err (°/100m)");
    for l in &r.per_length {
        let _ =
            writeln!(s, "{:>12} {:>9} {:>10} {:>15}", format!("{}", l.length_m), l.segments, opt(l.t_err_pct), opt(l.r_err_deg_per_100m));
    }
    let _ = writeln!(s, "{:>12} {:>9} {:>10.3} {:>15.3}\n", "all", r.segments, r.t_err_pct, r.r_err_deg_per_100m);
    let _ = writeln!(s, "ATE RMSE     {:.3} m", r.ate_rmse_m);
    let _ = writeln!(s, "RPE          {:.3} m, {:.3}° ({} consecutive frame pairs)", r.rpe_trans_m, r.rpe_rot_deg, r.rpe_pairs);
    let d = &r.scale_drift;
    let _ = writeln!(
        s,
        "scale drift  {:.2} % per 100 m, spread {:.2} % ({} windows of {} m)",
        d.drift_pct_per_100m,
        d.spread_pct,
        d.windows.len(),
        d.window_m
    );
    s
}

fn run_depth(a: &DepthArgs) -> CliResult {
    if !(a.min.is_finite() && a.max.is_finite() && a.min >= 0.0 && a.min < a.max) {
        return Err(CliError::usage(format!("--min {} --max {}: need 0 <= min < max", a.min, a.max)));
    }
    let opts = DepthOptions { min_m: a.min, max_m: a.max, median_scaling: !a.no_median_scaling, garg_crop: a.garg_crop };
    let ctx = format!("{} against {}", a.pred_dir.display(), a.gt_dir.display());
    let r = evaluate_depth_dirs(&a.gt_dir, &a.pred_dir, &opts).map_err(|e| cli_error(e, &ctx))?;
    let done = depth_done(&opts, &r);
    if a.json {
        eprintln!("dpvo eval depth: {done}");
        println!("{}", r.summary_json());
    } else {
        let m = &r.mean;
        println!("{done}\n");
        println!("{:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}", "abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3");
        println!("{:>8.4} {:>8.4} {:>8.3} {:>8.4} {:>8.4} {:>8.4} {:>8.4}", m.abs_rel, m.sq_rel, m.rmse, m.rmse_log, m.a1, m.a2, m.a3);
    }
    Ok(())
}

fn depth_done(o: &DepthOptions, r: &DepthReport) -> String {
    let mut s = format!(
        "{} images ({} predictions resized to the ground truth's size), {} valid pixels with {} < gt < {} m, \
         predictions clamped to [{}, {}] m, median scaling {}, Garg crop {}",
        r.per_image.len(),
        r.resized,
        r.mean.valid_pixels,
        o.min_m,
        o.max_m,
        o.min_m,
        o.max_m,
        if o.median_scaling { format!("on (mean factor {:.4})", r.mean.scale) } else { "off".into() },
        if o.garg_crop { "on" } else { "off" }
    );
    if !r.skipped.is_empty() {
        s += &format!("; {} images without valid ground truth skipped", r.skipped.len());
    }
    if r.unmatched_predictions > 0 {
        s += &format!("; {} predictions without ground truth ignored", r.unmatched_predictions);
    }
    s
}
