//! Pose integration against an independent f64 chain (Rodrigues matrices,
//! plain 4×4 products) on a 1 000-step synthetic trajectory.

use dpvo_core::flash_writer::SplitMix64;
use dpvo_core::pose::odometry::{Odometry, Source};
use dpvo_core::pose::se3::{isometry_from_motion, kitti_row, orthonormality_error};
use dpvo_core::Motion;
use nalgebra::{Matrix3, Matrix4, Vector3};

fn rodrigues(r: [f64; 3]) -> Matrix3<f64> {
    let v = Vector3::new(r[0], r[1], r[2]);
    let th = v.norm();
    if th < 1e-12 {
        return Matrix3::identity();
    }
    let k = v / th;
    let kx = Matrix3::new(0.0, -k.z, k.y, k.z, 0.0, -k.x, -k.y, k.x, 0.0);
    Matrix3::identity() + kx * th.sin() + kx * kx * (1.0 - th.cos())
}

fn homogeneous(m: &Motion) -> Matrix4<f64> {
    let mut t = Matrix4::identity();
    t.fixed_view_mut::<3, 3>(0, 0).copy_from(&rodrigues(m.rotation.map(|v| v as f64)));
    for i in 0..3 {
        t[(i, 3)] = m.translation[i] as f64;
    }
    t
}

fn motions(n: usize) -> Vec<Motion> {
    let mut rng = SplitMix64(99);
    (0..n)
        .map(|i| {
            let turn = 0.02 * (i as f32 * 0.01).sin();
            Motion {
                rotation: [0.002 * rng.uniform_pm1(), turn + 0.002 * rng.uniform_pm1(), 0.002 * rng.uniform_pm1()],
                translation: [0.05 * rng.uniform_pm1(), 0.02 * rng.uniform_pm1(), 1.0 + 0.1 * rng.uniform_pm1()],
            }
        })
        .collect()
}

#[test]
fn chain_of_1000_motions_matches_f64_reference() {
    let ms = motions(1000);
    let mut odo = Odometry::<16>::new();
    let mut reference = Matrix4::<f64>::identity();
    let mut path = 0.0;
    for (k, m) in ms.iter().enumerate() {
        // Alternate the two PoseNet sources: Prev gives M = T, Next gives M = T⁻¹.
        let (fed, source) = if k % 2 == 0 {
            (*m, Source::Prev)
        } else {
            let inv = isometry_from_motion(m).inverse();
            (dpvo_core::pose::se3::motion_from_isometry(&inv), Source::Next)
        };
        let p = odo.advance_by_net(Some(&fed), source);
        assert!(p.estimated);
        let step = if source == Source::Prev { homogeneous(&fed) } else { homogeneous(&fed).try_inverse().unwrap() };
        reference *= step;
        path += step.fixed_view::<3, 1>(0, 3).norm();
        let row = kitti_row(&p.pose);
        let pos_err =
            ((row[3] - reference[(0, 3)]).powi(2) + (row[7] - reference[(1, 3)]).powi(2) + (row[11] - reference[(2, 3)]).powi(2)).sqrt();
        // Bound: 1e-6 of the distance travelled (the f32 round trip of every second motion dominates).
        assert!(pos_err <= 1e-6 * path + 1e-9, "step {k}: position error {pos_err} m after {path} m");
        assert!(orthonormality_error(&p.pose) < 1e-6, "step {k}: rotation not orthonormal");
    }
    assert_eq!(odo.current().frame, 1000);
    assert_eq!(odo.window().count(), 16);
    assert_eq!(odo.window().last().unwrap().frame, 1000);
}

#[test]
fn skipped_and_corrupt_frames_hold_the_last_good_pose() {
    let ms = motions(5);
    let mut odo = Odometry::<4>::new();
    odo.advance_by_net(Some(&ms[0]), Source::Prev);
    let held = odo.current().pose;
    let p = *odo.advance_by_net(None, Source::Next);
    assert!(!p.estimated);
    assert_eq!(p.pose, held);
    let bad = Motion { rotation: [f32::NAN, 0.0, 0.0], translation: [0.0; 3] };
    let p = *odo.advance_by_net(Some(&bad), Source::Next);
    assert!(!p.estimated && p.pose == held && p.frame == 3);
    let p = *odo.advance_by_net(Some(&ms[1]), Source::Next);
    assert!(p.estimated && p.pose != held);
    assert_eq!(odo.skipped(), 2);
    assert!(kitti_row(&p.pose).iter().all(|v| v.is_finite()));
}
