//! Odometry metrics exactly as the kitti-odom-eval tool computes them
//! (Huangying Zhan's `kitti_odometry.py`, itself the KITTI devkit's segment
//! metric plus alignment, ATE and RPE). docs/design.md §8.
//!
//! Frames and units: poses are camera-to-world `T_wc` (metres). Steps:
//! 1. **Rebase**: with `k` the first estimated frame, every estimated pose becomes
//!    `T_est(k)⁻¹ T_est(i)` and every ground-truth pose `T_gt(k)⁻¹ T_gt(i)`, so
//!    both start at the identity. (The tool rebases only the ground-truth frames
//!    the estimate has; that gives the same numbers for every estimate it accepts,
//!    a contiguous run of frames.)
//! 2. **Align** on camera centres of the estimated frames, see [`AlignMode`].
//! 3. **Segments**: path length `dist` along the ground truth (all its frames);
//!    from every `step`-th ground-truth frame `f` and for every length `L`, the last
//!    frame `l` is the first with `dist[l] > dist[f] + L`; the segment counts when
//!    the estimate has both `f` and `l`. Error `E = (T_est(f)⁻¹ T_est(l))⁻¹ (T_gt(f)⁻¹ T_gt(l))`;
//!    `t = |trans(E)| / L`, `r = acos(clamp((tr R(E) − 1)/2)) / L`; t_err and r_err
//!    are the means over all segments of all lengths (reported as % and °/100 m).
//! 4. **ATE**: RMSE over estimated frames of `|c_gt − c_est|` (camera centres, m).
//! 5. **RPE**: mean over consecutive estimated frames `(i, i+1)` of the translation
//!    (m) and rotation (°) of `(T_gt(i)⁻¹ T_gt(i+1))⁻¹ (T_est(i)⁻¹ T_est(i+1))`.

use nalgebra::Vector3;
use serde::Serialize;

use super::align::{scale_only, umeyama, Similarity};
use super::scale_drift::{scale_drift, ScaleDrift, DEFAULT_WINDOW_M};
use super::{EvalError, PoseMatrix, Trajectory};

/// How the estimate is fitted to the ground truth before measuring (the tool's `--align`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum, Serialize)]
pub enum AlignMode {
    /// No alignment (only the rebasing on the first frame).
    #[value(name = "none")]
    #[serde(rename = "none")]
    None,
    /// Scale only: `s = Σ x·y / Σ x·x` on the rebased camera centres; translations × s.
    #[value(name = "scale")]
    #[serde(rename = "scale")]
    Scale,
    /// Fit a 7-DoF similarity (Umeyama) but apply only its scale.
    #[value(name = "scale_7dof")]
    #[serde(rename = "scale_7dof")]
    Scale7Dof,
    /// Fit and apply a 7-DoF similarity: `T ← [R|t] · (translation × s)`.
    #[default]
    #[value(name = "7dof")]
    #[serde(rename = "7dof")]
    SevenDof,
    /// Fit and apply a rigid 6-DoF transform (scale 1).
    #[value(name = "6dof")]
    #[serde(rename = "6dof")]
    SixDof,
}

impl AlignMode {
    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            AlignMode::None => "none",
            AlignMode::Scale => "scale",
            AlignMode::Scale7Dof => "scale_7dof",
            AlignMode::SevenDof => "7dof",
            AlignMode::SixDof => "6dof",
        }
    }
}

/// Settings of [`evaluate_odometry`].
#[derive(Debug, Clone, PartialEq)]
pub struct OdometryOptions {
    /// Alignment mode (default 7-DoF, as the paper).
    pub align: AlignMode,
    /// Segment lengths in metres (default 100, 200, …, 800).
    pub lengths_m: Vec<f64>,
    /// Start a segment at every `step_frames`-th ground-truth frame (default 10).
    pub step_frames: usize,
    /// Window of the scale drift, metres of ground-truth travel (default 10;
    /// [`scale_drift`](super::scale_drift)).
    pub scale_window_m: f64,
}

impl Default for OdometryOptions {
    fn default() -> Self {
        OdometryOptions {
            align: AlignMode::SevenDof,
            lengths_m: (1..=8).map(|i| 100.0 * i as f64).collect(),
            step_frames: 10,
            scale_window_m: DEFAULT_WINDOW_M,
        }
    }
}

/// One segment's error.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SegmentError {
    /// First frame index.
    pub first_frame: usize,
    /// Last frame index.
    pub last_frame: usize,
    /// Nominal segment length, metres.
    pub length_m: f64,
    /// Translation error divided by the length (m/m).
    pub t_err: f64,
    /// Rotation error divided by the length (rad/m).
    pub r_err: f64,
}

/// Mean errors of the segments of one length.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LengthErrors {
    /// Segment length, metres.
    pub length_m: f64,
    /// Number of segments of this length.
    pub segments: usize,
    /// Mean translation error, % (`None` without segments).
    pub t_err_pct: Option<f64>,
    /// Mean rotation error, °/100 m (`None` without segments).
    pub r_err_deg_per_100m: Option<f64>,
}

/// The result of [`evaluate_odometry`].
#[derive(Debug, Clone)]
pub struct OdometryReport {
    /// Mean translational segment error, %.
    pub t_err_pct: f64,
    /// Mean rotational segment error, °/100 m.
    pub r_err_deg_per_100m: f64,
    /// Absolute trajectory error, RMSE of camera centres, m.
    pub ate_rmse_m: f64,
    /// Mean frame-to-frame translation error, m (NaN without consecutive frames).
    pub rpe_trans_m: f64,
    /// Mean frame-to-frame rotation error, ° (NaN without consecutive frames).
    pub rpe_rot_deg: f64,
    /// Number of segments, all lengths together.
    pub segments: usize,
    /// Per segment length, in the order of the options.
    pub per_length: Vec<LengthErrors>,
    /// Every segment.
    pub segment_errors: Vec<SegmentError>,
    /// The alignment mode used.
    pub align: AlignMode,
    /// The transform applied to the rebased estimate (identity rotation and zero
    /// translation for `none`, `scale`, `scale_7dof`).
    pub alignment: Similarity,
    /// Estimated poses matched with ground truth (all of them).
    pub poses_matched: usize,
    /// Ground-truth poses.
    pub gt_poses: usize,
    /// First and last estimated frame.
    pub frame_range: (usize, usize),
    /// Frame pairs behind the RPE.
    pub rpe_pairs: usize,
    /// Rebased ground truth at the estimated frames (for plots).
    pub gt_rebased: Trajectory,
    /// Rebased and aligned estimate (for plots).
    pub est_aligned: Trajectory,
    /// The estimate's scale along the path and its drift.
    pub scale_drift: ScaleDrift,
}

impl OdometryReport {
    /// Exactly the keys of docs/design.md §7: `t_err_pct`, `r_err_deg_per_100m`,
    /// `ate_rmse_m`, `rpe_trans_m`, `rpe_rot_deg`, `segments`,
    /// `scale_drift_pct_per_100m`, `scale_spread_pct` (null when too few
    /// windows), `scale_windows`.
    pub fn summary_json(&self) -> serde_json::Value {
        serde_json::json!({
            "t_err_pct": self.t_err_pct,
            "r_err_deg_per_100m": self.r_err_deg_per_100m,
            "ate_rmse_m": self.ate_rmse_m,
            "rpe_trans_m": self.rpe_trans_m,
            "rpe_rot_deg": self.rpe_rot_deg,
            "segments": self.segments,
            "scale_drift_pct_per_100m": self.scale_drift.drift_pct_per_100m,
            "scale_spread_pct": self.scale_drift.spread_pct,
            "scale_windows": self.scale_drift.windows.len(),
        })
    }

    /// Segment lengths that no segment fitted.
    pub fn lengths_without_segments(&self) -> Vec<f64> {
        self.per_length.iter().filter(|l| l.segments == 0).map(|l| l.length_m).collect()
    }
}

/// Rotation angle of a relative pose, radians: `acos(clamp((tr R − 1)/2, −1, 1))`.
pub fn rotation_error(e: &PoseMatrix) -> f64 {
    let d = 0.5 * (e[(0, 0)] + e[(1, 1)] + e[(2, 2)] - 1.0);
    d.clamp(-1.0, 1.0).acos()
}

/// Length of the translation of a relative pose, metres.
pub fn translation_error(e: &PoseMatrix) -> f64 {
    (e[(0, 3)].powi(2) + e[(1, 3)].powi(2) + e[(2, 3)].powi(2)).sqrt()
}

/// Cumulative path length (m) of the camera centres, 0 at the first pose.
pub fn trajectory_distances(poses: &[PoseMatrix]) -> Vec<f64> {
    let mut dist = Vec::with_capacity(poses.len());
    let mut acc = 0.0;
    for (i, p) in poses.iter().enumerate() {
        if i > 0 {
            let q = &poses[i - 1];
            let (dx, dy, dz) = (q[(0, 3)] - p[(0, 3)], q[(1, 3)] - p[(1, 3)], q[(2, 3)] - p[(2, 3)]);
            acc += (dx * dx + dy * dy + dz * dz).sqrt();
        }
        dist.push(acc);
    }
    dist
}

fn inv(p: &PoseMatrix) -> Result<PoseMatrix, EvalError> {
    p.try_inverse().ok_or_else(|| EvalError::Invalid("a pose matrix is not invertible".into()))
}

fn centre(p: &PoseMatrix) -> Vector3<f64> {
    p.fixed_view::<3, 1>(0, 3).into_owned()
}

/// Steps 1–2 of the module docs: returns the rebased ground truth (all frames),
/// the rebased and aligned estimate, and the applied transform.
pub fn rebase_and_align(gt: &Trajectory, est: &Trajectory, mode: AlignMode) -> Result<(Trajectory, Trajectory, Similarity), EvalError> {
    if est.is_empty() {
        return Err(EvalError::Invalid("the estimate has no poses".into()));
    }
    if est.len() > gt.len() {
        return Err(EvalError::Invalid(format!("{} estimated poses but only {} ground-truth poses", est.len(), gt.len())));
    }
    let mut gt_at_est = Vec::with_capacity(est.len());
    for &f in est.frames() {
        match gt.get(f) {
            Some(p) => gt_at_est.push(*p),
            None => {
                return Err(EvalError::Invalid(format!(
                    "estimated frame {f} has no ground truth (ground-truth frames {}..={})",
                    gt.frames()[0],
                    gt.frames()[gt.len() - 1]
                )))
            }
        }
    }
    let gt0 = inv(&gt_at_est[0])?;
    let est0 = inv(&est.poses()[0])?;
    let mut gt_r = gt.clone();
    gt_r.poses_mut().iter_mut().for_each(|p| *p = gt0 * *p);
    let mut est_r = est.clone();
    est_r.poses_mut().iter_mut().for_each(|p| *p = est0 * *p);

    let x: Vec<Vector3<f64>> = est_r.poses().iter().map(centre).collect();
    let y: Vec<Vector3<f64>> = est.frames().iter().map(|&f| centre(gt_r.get(f).unwrap())).collect();
    let fail = |e| EvalError::Invalid(format!("{} alignment: {e}", mode.name()));
    let mut sim = Similarity::identity();
    let (scale, apply_rigid) = match mode {
        AlignMode::None => (1.0, None),
        AlignMode::Scale => (scale_only(&x, &y).map_err(fail)?, None),
        AlignMode::Scale7Dof | AlignMode::SevenDof | AlignMode::SixDof => {
            let s = umeyama(&x, &y, mode != AlignMode::SixDof).map_err(fail)?;
            let rigid = (mode != AlignMode::Scale7Dof).then(|| s.rigid_matrix());
            if rigid.is_some() {
                sim = s;
            }
            (s.scale, rigid)
        }
    };
    sim.scale = scale;
    for p in est_r.poses_mut() {
        for r in 0..3 {
            p[(r, 3)] *= scale;
        }
        if let Some(a) = &apply_rigid {
            *p = a * *p;
        }
    }
    Ok((gt_r, est_r, sim))
}

/// Step 3: the errors of every segment. `gt` and `est` are rebased and aligned.
pub fn segment_errors(gt: &Trajectory, est: &Trajectory, lengths_m: &[f64], step_frames: usize) -> Result<Vec<SegmentError>, EvalError> {
    let dist = trajectory_distances(gt.poses());
    let mut out = Vec::new();
    for p in (0..gt.len()).step_by(step_frames.max(1)) {
        let first = gt.frames()[p];
        let Some(e_first) = est.get(first) else {
            continue;
        };
        let g_first_inv = inv(&gt.poses()[p])?;
        let e_first_inv = inv(e_first)?;
        for &len in lengths_m {
            let target = dist[p] + len;
            let q = p + dist[p..].partition_point(|&d| d <= target);
            if q >= gt.len() {
                continue;
            }
            let last = gt.frames()[q];
            let Some(e_last) = est.get(last) else {
                continue;
            };
            let d_gt = g_first_inv * gt.poses()[q];
            let d_est = e_first_inv * e_last;
            let err = inv(&d_est)? * d_gt;
            out.push(SegmentError {
                first_frame: first,
                last_frame: last,
                length_m: len,
                t_err: translation_error(&err) / len,
                r_err: rotation_error(&err) / len,
            });
        }
    }
    Ok(out)
}

/// Step 4: ATE RMSE (m) over the frames of `est`; `gt` must have them all.
pub fn ate_rmse(gt: &Trajectory, est: &Trajectory) -> f64 {
    let sum: f64 =
        est.frames().iter().zip(est.poses()).map(|(&f, p)| (centre(gt.get(f).expect("frame checked")) - centre(p)).norm_squared()).sum();
    (sum / est.len() as f64).sqrt()
}

/// Step 5: mean RPE translation (m) and rotation (rad), and the number of pairs.
pub fn rpe(gt: &Trajectory, est: &Trajectory) -> Result<(f64, f64, usize), EvalError> {
    let (mut t, mut r, mut n) = (0.0, 0.0, 0usize);
    let (fr, ps) = (est.frames(), est.poses());
    for k in 0..fr.len().saturating_sub(1) {
        if fr[k + 1] != fr[k] + 1 {
            continue;
        }
        let (g1, g2) = (gt.get(fr[k]).expect("frame checked"), gt.get(fr[k + 1]).unwrap());
        let gt_rel = inv(g1)? * g2;
        let est_rel = inv(&ps[k])? * ps[k + 1];
        let e = inv(&gt_rel)? * est_rel;
        t += translation_error(&e);
        r += rotation_error(&e);
        n += 1;
    }
    let nf = n as f64;
    Ok(if n == 0 { (f64::NAN, f64::NAN, 0) } else { (t / nf, r / nf, n) })
}

fn list(lengths: &[f64]) -> String {
    lengths.iter().map(|l| format!("{l}")).collect::<Vec<_>>().join(", ")
}

/// Evaluates `est` against `gt` as the kitti-odom-eval tool does (module docs).
///
/// Errors: more estimated poses than ground truth, an estimated frame without
/// ground truth, bad options, a degenerate alignment, or no segment of any
/// requested length fitting (the message lists the lengths and the path length).
pub fn evaluate_odometry(gt: &Trajectory, est: &Trajectory, opts: &OdometryOptions) -> Result<OdometryReport, EvalError> {
    if opts.lengths_m.is_empty() || opts.lengths_m.iter().any(|l| !(l.is_finite() && *l > 0.0)) {
        return Err(EvalError::Invalid(format!("segment lengths must be positive metres, got [{}]", list(&opts.lengths_m))));
    }
    if opts.step_frames == 0 {
        return Err(EvalError::Invalid("the segment step must be at least 1 frame".into()));
    }
    if !(opts.scale_window_m.is_finite() && opts.scale_window_m > 0.0) {
        return Err(EvalError::Invalid(format!("the scale window must be positive metres, got {}", opts.scale_window_m)));
    }
    let (gt_r, est_a, alignment) = rebase_and_align(gt, est, opts.align)?;
    let segs = segment_errors(&gt_r, &est_a, &opts.lengths_m, opts.step_frames)?;
    let frame_range = (est.frames()[0], est.frames()[est.len() - 1]);
    if segs.is_empty() {
        let dist = trajectory_distances(gt_r.poses());
        let (a, b) = (gt_r.index_of(frame_range.0).unwrap(), gt_r.index_of(frame_range.1).unwrap());
        return Err(EvalError::Invalid(format!(
            "no segment fits: lengths [{}] m are all too long for the ground-truth path over \
             estimated frames {}..={} ({:.1} m, segments start every {} frames)",
            list(&opts.lengths_m),
            frame_range.0,
            frame_range.1,
            dist[b] - dist[a],
            opts.step_frames
        )));
    }
    let per_length = opts
        .lengths_m
        .iter()
        .map(|&len| {
            let s: Vec<_> = segs.iter().filter(|s| s.length_m == len).collect();
            let n = s.len();
            let mean = |f: fn(&SegmentError) -> f64| s.iter().map(|x| f(x)).sum::<f64>() / n as f64;
            LengthErrors {
                length_m: len,
                segments: n,
                t_err_pct: (n > 0).then(|| mean(|x| x.t_err) * 100.0),
                r_err_deg_per_100m: (n > 0).then(|| mean(|x| x.r_err).to_degrees() * 100.0),
            }
        })
        .collect();
    let n = segs.len() as f64;
    let t_err = segs.iter().map(|s| s.t_err).sum::<f64>() / n;
    let r_err = segs.iter().map(|s| s.r_err).sum::<f64>() / n;
    let ate = ate_rmse(&gt_r, &est_a);
    let (rpe_t, rpe_r, rpe_pairs) = rpe(&gt_r, &est_a)?;
    let gt_at_est: Vec<PoseMatrix> = est.frames().iter().map(|&f| *gt_r.get(f).unwrap()).collect();
    let gt_rebased = Trajectory::new(est.frames().to_vec(), gt_at_est)?;
    let scale_drift = scale_drift(&gt_rebased, &est_a, opts.scale_window_m);
    Ok(OdometryReport {
        t_err_pct: t_err * 100.0,
        r_err_deg_per_100m: r_err.to_degrees() * 100.0,
        ate_rmse_m: ate,
        rpe_trans_m: rpe_t,
        rpe_rot_deg: rpe_r.to_degrees(),
        segments: segs.len(),
        per_length,
        segment_errors: segs,
        align: opts.align,
        alignment,
        poses_matched: est.len(),
        gt_poses: gt.len(),
        frame_range,
        rpe_pairs,
        gt_rebased,
        est_aligned: est_a,
        scale_drift,
    })
}

#[cfg(test)]
mod tests;
