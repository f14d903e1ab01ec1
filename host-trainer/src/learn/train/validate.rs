//! Validation on held-out sequences through the evaluation library: depth
//! metrics with median scaling ([`crate::eval::depth_metrics`]) and KITTI
//! odometry metrics with 7-DoF alignment ([`crate::eval::evaluate_odometry`]),
//! plus the score of a constant-velocity straight-line estimate for reference.

use burn::tensor::{Device, Tensor};
use dpvo_core::pose::odometry::{Odometry, Source};
use dpvo_core::{Motion, PoseOutput};
use nalgebra::{Isometry3, Matrix4};
use serde::Serialize;

use super::data::{frame_tensor, LoadedSequence};
use super::step::Nets;
use crate::eval::{depth_metrics, evaluate_odometry, AlignMode, DepthMetrics, DepthOptions, OdometryOptions, Trajectory};

/// Validation metrics of one sequence (NaN where there is no ground truth).
#[derive(Debug, Clone, Serialize)]
pub struct ValMetrics {
    /// Sequence name.
    pub sequence: String,
    /// Depth AbsRel (median scaling).
    pub abs_rel: f64,
    /// Depth RMSE, m.
    pub rmse: f64,
    /// δ < 1.25.
    pub a1: f64,
    /// KITTI t_err, % (7-DoF).
    pub t_err_pct: f64,
    /// KITTI r_err, °/100 m.
    pub r_err_deg_per_100m: f64,
    /// ATE RMSE, m.
    pub ate_rmse_m: f64,
    /// t_err of a constant-velocity straight line on the same segments.
    pub cv_t_err_pct: f64,
}

const BATCH: usize = 8;

/// The camera-to-world trajectory PoseNet's ego-motion head gives for `seq`
/// (frame 0 at the origin; `T_{i→i+1}` from the snippet centred at `i`, the
/// first step from the "prev" slot of the snippet centred at 1). With
/// `mirror_average` each snippet's motions are the mean of PoseNet on it and
/// on its left-right flip mirrored back, as the core's pipeline computes them
/// for an image with the mirror-average flag.
pub fn predict_trajectory(nets: &Nets, seq: &LoadedSequence, device: &Device, mirror_average: bool) -> Vec<Matrix4<f64>> {
    let (w, h) = (seq.seq.size().0 as usize, seq.seq.size().1 as usize);
    let n = seq.frames.len();
    if n < 3 {
        return vec![Matrix4::identity(); n];
    }
    let centres: Vec<usize> = (1..n - 1).collect();
    let mut outs: Vec<PoseOutput> = Vec::new();
    for chunk in centres.chunks(BATCH) {
        let f = |k: usize| Tensor::cat(chunk.iter().map(|&c| frame_tensor(&seq.frames[c + k - 1], w, h, device)).collect(), 0);
        let motions = |[p, t, n]: [Tensor<4>; 3]| -> Vec<PoseOutput> {
            let o = nets.pose.forward_images(p, t, n, false);
            let r: Vec<f32> = o.rotation.into_data().try_into_vec_as::<f32>().expect("f32");
            let t: Vec<f32> = o.translation.into_data().try_into_vec_as::<f32>().expect("f32");
            let g = |v: &[f32], k: usize, s: usize| [v[k * 6 + s * 3], v[k * 6 + s * 3 + 1], v[k * 6 + s * 3 + 2]];
            let m = |k: usize, s: usize| Motion { rotation: g(&r, k, s), translation: g(&t, k, s) };
            (0..chunk.len()).map(|k| PoseOutput { prev: m(k, 0), next: m(k, 1) }).collect()
        };
        let frames = [f(0), f(1), f(2)];
        let plain = motions(frames.clone());
        if mirror_average {
            // The core's convention (`Motion::mirrored`, `Motion::mean`), so both compute the same average.
            let mirrored = motions(frames.map(|x| x.flip([3])));
            outs.extend(plain.iter().zip(&mirrored).map(|(a, b)| {
                let back = b.mirrored();
                PoseOutput { prev: a.prev.mean(&back.prev), next: a.next.mean(&back.next) }
            }));
        } else {
            outs.extend(plain);
        }
    }
    chain_snippets(&outs).iter().map(|p| p.to_homogeneous()).collect()
}

/// Camera-to-world poses of frames `0..=snippets.len() + 1` (frame 0 alone
/// without snippets) chained by the core's integrator ([`Odometry`], as `dpvo run` and the device chain them):
/// frame 1 from the first snippet's "prev" motion `T_{1→0}`, frame `c + 1`
/// from the "next" motion `T_{c→c+1}` of the snippet centred at `c`. A
/// non-finite motion holds the last pose, as on the device.
pub fn chain_snippets(snippets: &[PoseOutput]) -> Vec<Isometry3<f64>> {
    let mut odometry = Odometry::<1>::new();
    let mut poses = vec![odometry.current().pose];
    if let Some(first) = snippets.first() {
        poses.push(odometry.advance_by_net(Some(&first.prev), Source::Prev).pose);
    }
    for s in snippets {
        poses.push(odometry.advance_by_net(Some(&s.next), Source::Next).pose);
    }
    poses
}

/// Length of the path through the poses' positions (network units or metres).
pub fn path_length(poses: &[Matrix4<f64>]) -> f64 {
    poses.windows(2).map(|p| (p[1].fixed_view::<3, 1>(0, 3) - p[0].fixed_view::<3, 1>(0, 3)).norm()).sum()
}

/// Validates `nets` (in inference mode, on `device`) on `seq`; the trajectory
/// as [`predict_trajectory`] gives it with `mirror_average`.
pub fn validate_sequence(
    nets: &Nets,
    seq: &LoadedSequence,
    name: &str,
    depth_frames: usize,
    mirror_average: bool,
    device: &Device,
) -> ValMetrics {
    let (w, h) = (seq.seq.size().0 as usize, seq.seq.size().1 as usize);
    let n = seq.frames.len();
    let mut m = ValMetrics {
        sequence: name.to_string(),
        abs_rel: f64::NAN,
        rmse: f64::NAN,
        a1: f64::NAN,
        t_err_pct: f64::NAN,
        r_err_deg_per_100m: f64::NAN,
        ate_rmse_m: f64::NAN,
        cv_t_err_pct: f64::NAN,
    };
    if seq.seq.has_depth() && depth_frames > 0 {
        let step = n.div_ceil(depth_frames).max(1);
        let idx: Vec<usize> = (0..n).step_by(step).collect();
        let mut all: Vec<DepthMetrics> = Vec::new();
        for chunk in idx.chunks(BATCH) {
            let x = Tensor::cat(chunk.iter().map(|&i| frame_tensor(&seq.frames[i], w, h, device)).collect(), 0);
            let d: Vec<f32> = nets.depth.forward_images(x).into_data().try_into_vec_as::<f32>().expect("f32");
            for (k, &i) in chunk.iter().enumerate() {
                if let Ok(Some(gt)) = seq.seq.gt_depth(i) {
                    let gt = gt.resize_nearest(w as u32, h as u32);
                    if let Some(dm) = depth_metrics(&gt.data, &d[k * w * h..(k + 1) * w * h], w, h, &DepthOptions::default()) {
                        all.push(dm);
                    }
                }
            }
        }
        if let Some(mean) = DepthMetrics::mean(&all) {
            m.abs_rel = mean.abs_rel;
            m.rmse = mean.rmse;
            m.a1 = mean.a1;
        }
    }
    if let Some(gt) = seq.seq.gt_poses() {
        let gt: Vec<Matrix4<f64>> = gt.iter().map(|p| p.to_homogeneous()).collect();
        let est = predict_trajectory(nets, seq, device, mirror_average);
        let len = path_length(&gt);
        // Segment lengths suited to the sequence: 10 %, 20 %, …, 50 % of its path.
        let opts = OdometryOptions {
            align: AlignMode::SevenDof,
            lengths_m: (1..=5).map(|k| (len * k as f64 / 10.0).max(1e-3)).collect(),
            step_frames: 10.min(n.max(2) / 2).max(1),
            ..OdometryOptions::default()
        };
        let gt_t = Trajectory::from_poses(gt);
        if let Ok(r) = evaluate_odometry(&gt_t, &Trajectory::from_poses(est), &opts) {
            m.t_err_pct = r.t_err_pct;
            m.r_err_deg_per_100m = r.r_err_deg_per_100m;
            m.ate_rmse_m = r.ate_rmse_m;
        }
        let cv: Vec<Matrix4<f64>> = (0..n)
            .map(|i| {
                let mut p = Matrix4::identity();
                p[(2, 3)] = i as f64;
                p
            })
            .collect();
        if let Ok(r) = evaluate_odometry(&gt_t, &Trajectory::from_poses(cv), &opts) {
            m.cv_t_err_pct = r.t_err_pct;
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use dpvo_core::pose::se3::motion_from_isometry;
    use nalgebra::{Isometry3, Vector3};

    use super::*;

    /// Motions taken from a known camera-to-world trajectory (`T_{t→s} =
    /// P_s⁻¹ · P_t`, both slots of every snippet) chain back to it: the
    /// convention shared with the core's pipeline, whose chaining this is.
    #[test]
    fn chained_snippets_give_back_the_trajectory() {
        let truth: Vec<Isometry3<f64>> = (0..9)
            .map(|k| {
                let k = k as f64;
                Isometry3::new(Vector3::new(0.3 * k.sin(), -0.05 * k, 1.1 * k), Vector3::new(0.01 * k, 0.04 * k, -0.02 * k))
            })
            .collect();
        let motion = |t: usize, s: usize| motion_from_isometry(&(truth[s].inverse() * truth[t]));
        let snippets: Vec<PoseOutput> =
            (1..truth.len() - 1).map(|c| PoseOutput { prev: motion(c, c - 1), next: motion(c, c + 1) }).collect();
        let chained = chain_snippets(&snippets);
        assert_eq!(chained.len(), truth.len());
        for (k, (a, b)) in chained.iter().zip(&truth).enumerate() {
            let err = (a.translation.vector - b.translation.vector).norm() + a.rotation.angle_to(&b.rotation);
            assert!(err < 1e-5, "frame {k}: {a:?} vs {b:?}");
        }
        assert_eq!(chain_snippets(&[]).len(), 1);
    }
}
