//! Golden figures of the kitti-odom-eval tool and properties of the metric.

use std::path::PathBuf;

use nalgebra::{Rotation3, Vector3};
use proptest::prelude::*;

use super::*;
use crate::eval::poses_io::{parse_kitti, read_kitti, to_kitti_string};

/// A file of the shared test data (`<repo>/../shared/data/<rel>`).
fn shared_data(rel: &str) -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/data")).join(rel)
}

fn kitti(rel: &str) -> Trajectory {
    read_kitti(&shared_data(&format!("kitti-odometry/{rel}"))).unwrap()
}

fn opts(align: AlignMode) -> OdometryOptions {
    OdometryOptions { align, ..OdometryOptions::default() }
}

/// `(file, t_err %, r_err °/100m, ATE m, RPE m, RPE °)` printed by the tool for `--align 7dof`.
const GOLDEN: [(&str, &str, [&str; 5]); 4] = [
    ("example_0/09.txt", "gt_poses/09.txt", ["2.884", "0.249", "8.387", "0.343", "0.063"]),
    ("example_0/10.txt", "gt_poses/10.txt", ["3.298", "0.305", "6.630", "0.047", "0.066"]),
    ("example_1/09.txt", "gt_poses/09.txt", ["2.528", "0.288", "10.729", "0.054", "0.037"]),
    ("example_1/10.txt", "gt_poses/10.txt", ["2.221", "0.369", "3.356", "0.047", "0.043"]),
];

#[test]
fn golden_kitti_odom_eval_7dof() {
    for (est, gt, want) in GOLDEN {
        let r = evaluate_odometry(&kitti(gt), &kitti(est), &opts(AlignMode::SevenDof)).unwrap();
        let got = [r.t_err_pct, r.r_err_deg_per_100m, r.ate_rmse_m, r.rpe_trans_m, r.rpe_rot_deg].map(|v| format!("{v:.3}"));
        assert_eq!(got, want, "{est}: {r:?}");
        assert_eq!(r.segments, r.per_length.iter().map(|l| l.segments).sum::<usize>());
    }
}

#[test]
fn golden_estimate_covers_the_listed_frames() {
    let r = evaluate_odometry(&kitti("gt_poses/09.txt"), &kitti("example_0/09.txt"), &opts(AlignMode::SevenDof)).unwrap();
    assert_eq!(r.frame_range, (2, 1590));
    assert_eq!(r.poses_matched, 1589);
    assert_eq!(r.rpe_pairs, 1588);
    assert!(r.lengths_without_segments().is_empty());
}

/// A drive of `n` frames, about 1 m apart, turning and climbing a little.
fn drive(n: usize) -> Trajectory {
    let (mut yaw, mut c) = (0.0f64, Vector3::zeros());
    let poses = (0..n)
        .map(|i| {
            let f = i as f64;
            yaw += 0.02 * (0.05 * f).sin();
            let r = Rotation3::from_euler_angles(0.01 * (0.3 * f).sin(), yaw, 0.005 * (0.2 * f).cos());
            c += r * Vector3::new(0.0, 0.01 * (0.1 * f).sin(), 1.0);
            let mut p = PoseMatrix::identity();
            p.fixed_view_mut::<3, 3>(0, 0).copy_from(r.matrix());
            p.fixed_view_mut::<3, 1>(0, 3).copy_from(&c);
            p
        })
        .collect();
    Trajectory::from_poses(poses)
}

fn short_opts(align: AlignMode) -> OdometryOptions {
    OdometryOptions { align, lengths_m: vec![10.0, 20.0, 40.0], step_frames: 5, ..OdometryOptions::default() }
}

/// All five figures zero: within `tol` for t_err, ATE and RPE translation, and
/// within 1e-4 for the rotations (`acos` near 1 turns rounding noise of 1e-16
/// into angles of 1e-8 rad).
fn assert_zero(r: &OdometryReport, tol: f64) {
    for v in [r.t_err_pct, r.ate_rmse_m, r.rpe_trans_m] {
        assert!(v.abs() < tol, "not zero: {}", r.summary_json());
    }
    for v in [r.r_err_deg_per_100m, r.rpe_rot_deg] {
        assert!(v.abs() < 1e-4, "not zero: {}", r.summary_json());
    }
}

fn map_poses(t: &Trajectory, f: impl Fn(&PoseMatrix) -> PoseMatrix) -> Trajectory {
    Trajectory::new(t.frames().to_vec(), t.poses().iter().map(f).collect()).unwrap()
}

fn scaled(t: &Trajectory, s: f64) -> Trajectory {
    map_poses(t, |p| {
        let mut q = *p;
        (0..3).for_each(|r| q[(r, 3)] *= s);
        q
    })
}

#[test]
fn estimate_equal_to_ground_truth_scores_zero_in_every_mode() {
    let gt = kitti("gt_poses/09.txt");
    for mode in [AlignMode::None, AlignMode::Scale, AlignMode::Scale7Dof, AlignMode::SevenDof, AlignMode::SixDof] {
        let r = evaluate_odometry(&gt, &gt, &opts(mode)).unwrap();
        assert_zero(&r, 1e-6);
        assert!(r.segments > 500, "{}", r.segments);
    }
}

#[test]
fn scaled_copy_scores_zero_under_7dof_and_scale() {
    let gt = kitti("gt_poses/10.txt");
    let est = scaled(&gt, 3.0);
    for mode in [AlignMode::SevenDof, AlignMode::Scale, AlignMode::Scale7Dof] {
        let r = evaluate_odometry(&gt, &est, &opts(mode)).unwrap();
        assert_zero(&r, 1e-6);
        assert!((r.alignment.scale - 1.0 / 3.0).abs() < 1e-12, "{mode:?}");
    }
    let r = evaluate_odometry(&gt, &est, &opts(AlignMode::SixDof)).unwrap();
    assert!(r.t_err_pct > 100.0, "6dof must not hide a scale error");
}

#[test]
fn rigidly_moved_copy_scores_zero_under_6dof_and_7dof() {
    let gt = kitti("gt_poses/09.txt");
    let mut m = PoseMatrix::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(Rotation3::from_euler_angles(0.4, -2.0, 1.0).matrix());
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(&Vector3::new(120.0, -4.0, 33.0));
    let est = map_poses(&gt, |p| m * p);
    for mode in [AlignMode::SixDof, AlignMode::SevenDof] {
        let r = evaluate_odometry(&gt, &est, &opts(mode)).unwrap();
        assert_zero(&r, 1e-6);
    }
}

#[test]
fn thirteen_number_file_equals_its_twelve_number_twin() {
    let est12 = kitti("example_1/09.txt");
    let est13 = parse_kitti(&to_kitti_string(&est12, true)).unwrap();
    let text13 = to_kitti_string(&est13, true);
    assert!(text13.lines().all(|l| l.split_whitespace().count() == 13));
    let gt = kitti("gt_poses/09.txt");
    let a = evaluate_odometry(&gt, &est12, &opts(AlignMode::SevenDof)).unwrap();
    let b = evaluate_odometry(&gt, &est13, &opts(AlignMode::SevenDof)).unwrap();
    assert_eq!(a.summary_json(), b.summary_json());
    assert_eq!(a.segment_errors, b.segment_errors);
}

#[test]
fn late_start_and_early_stop_are_evaluated_on_the_overlap() {
    let gt = drive(300);
    let frames: Vec<usize> = (40..250).collect();
    let poses = frames.iter().map(|&f| gt.poses()[f]).collect();
    let est = Trajectory::new(frames, poses).unwrap();
    let r = evaluate_odometry(&gt, &scaled(&est, 0.5), &short_opts(AlignMode::SevenDof)).unwrap();
    assert_zero(&r, 1e-6);
    assert_eq!(r.frame_range, (40, 249));
    assert!(r.segment_errors.iter().all(|s| s.first_frame >= 40 && s.last_frame <= 249));
}

#[test]
fn bad_inputs_are_reported() {
    let gt = drive(100);
    let too_many = drive(101);
    let e = evaluate_odometry(&gt, &too_many, &short_opts(AlignMode::SevenDof)).unwrap_err();
    assert!(e.to_string().contains("101 estimated poses but only 100"), "{e}");
    let stray = Trajectory::new(vec![0, 500], vec![PoseMatrix::identity(); 2]).unwrap();
    let e = evaluate_odometry(&gt, &stray, &short_opts(AlignMode::SevenDof)).unwrap_err();
    assert!(e.to_string().contains("frame 500 has no ground truth"), "{e}");
    let o = OdometryOptions { lengths_m: vec![150.0, 400.0], ..short_opts(AlignMode::SevenDof) };
    let e = evaluate_odometry(&gt, &gt, &o).unwrap_err().to_string();
    assert!(e.contains("[150, 400]") && e.contains("too long") && e.contains("99.0 m"), "{e}");
    let o = OdometryOptions { step_frames: 0, ..short_opts(AlignMode::None) };
    assert!(evaluate_odometry(&gt, &gt, &o).is_err());
    let one = Trajectory::new(vec![3], vec![PoseMatrix::identity()]).unwrap();
    assert!(evaluate_odometry(&gt, &one, &short_opts(AlignMode::SevenDof)).is_err());
}

#[test]
fn known_drift_is_measured() {
    // Estimate that under-reports forward motion by 10 % (no alignment): every
    // segment's translation error is 10 % of its length, rotation error zero.
    let gt = drive(200);
    let est = scaled(&gt, 0.9);
    let r = evaluate_odometry(&gt, &est, &short_opts(AlignMode::None)).unwrap();
    assert!((r.t_err_pct - 10.0).abs() < 0.3, "{}", r.t_err_pct);
    assert!(r.r_err_deg_per_100m.abs() < 1e-6);
    let l10 = r.per_length[0];
    assert_eq!(l10.length_m, 10.0);
    assert!(l10.segments > 0 && l10.t_err_pct.is_some());
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]
    #[test]
    fn similarity_copies_score_zero_under_7dof(
        s in 0.05f64..20.0,
        (a, b, c) in (-3.1f64..3.1, -1.5f64..1.5, -3.1f64..3.1),
        t in prop::array::uniform3(-500.0f64..500.0),
    ) {
        let gt = drive(120);
        let mut m = PoseMatrix::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(Rotation3::from_euler_angles(a, b, c).matrix());
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&Vector3::from(t));
        let est = map_poses(&scaled(&gt, s), |p| m * p);
        let r = evaluate_odometry(&gt, &est, &short_opts(AlignMode::SevenDof)).unwrap();
        prop_assert!(r.t_err_pct.abs() < 1e-6 && r.ate_rmse_m < 1e-6 && r.rpe_rot_deg < 1e-6);
    }
}
