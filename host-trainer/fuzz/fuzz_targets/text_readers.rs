//! The text readers of `dpvo train`, `dpvo run` and `dpvo eval`: the first
//! byte picks one (calibration, dataset poses, timestamps, KITTI or TUM
//! trajectory), the rest is the file's text. Each returns a typed error or
//! values the rest of the program may trust: finite numbers, positive focal
//! lengths, rotations that are rotations, increasing timestamps. A parsed
//! trajectory is then evaluated against itself, which must not panic.
#![no_main]

use std::path::Path;

use dpvo_trainer::datasets::kitti::format::{parse_calib, parse_poses, parse_times};
use dpvo_trainer::eval::poses_io::{parse_kitti, parse_tum};
use dpvo_trainer::eval::{evaluate_odometry, OdometryOptions, Trajectory};
use libfuzzer_sys::fuzz_target;

/// Whether `r` is orthonormal to within rounding.
fn is_rotation(r: &nalgebra::Matrix3<f64>) -> bool {
    (r.transpose() * r - nalgebra::Matrix3::identity()).abs().max() < 1e-6
}

fn check_calib(text: &str) {
    let path = Path::new("calib.txt");
    let Ok(calib) = parse_calib(path, text) else { return };
    for m in calib.labelled.values().chain(&calib.bare) {
        assert!(m.iter().all(|v| v.is_finite()), "non-finite calibration accepted: {m:?}");
    }
    if let Ok(p) = calib.checked_projection("P2", path) {
        assert!(p[0] > 0.0 && p[5] > 0.0, "focal lengths {} {} accepted", p[0], p[5]);
    }
}

fn check_poses(text: &str) {
    let Ok(poses) = parse_poses(Path::new("poses.txt"), text) else { return };
    for p in &poses {
        let r = p.rotation.to_rotation_matrix();
        assert!(p.translation.vector.iter().all(|v| v.is_finite()) && is_rotation(r.matrix()), "pose {p:?} accepted");
    }
}

fn check_times(text: &str) {
    let Ok(times) = parse_times(Path::new("times.txt"), text) else { return };
    assert!(times.iter().all(|t| t.is_finite()), "non-finite timestamp accepted");
    assert!(times.windows(2).all(|w| w[0] < w[1]), "timestamps that do not increase accepted");
}

fn check_trajectory(t: &Trajectory) {
    assert!(t.poses().iter().all(|p| p.iter().all(|v| v.is_finite())), "non-finite pose accepted");
    assert!(t.frames().windows(2).all(|w| w[0] < w[1]), "frames out of order or repeated");
    if let Some(stamps) = t.timestamps() {
        assert!(stamps.windows(2).all(|w| w[0] < w[1]), "timestamps that do not increase accepted");
    }
    if t.len() > 2000 {
        return;
    }
    let opts = OdometryOptions { lengths_m: vec![0.5, 2.0, 10.0], step_frames: 1, ..OdometryOptions::default() };
    let _ = evaluate_odometry(t, t, &opts);
}

fuzz_target!(|data: &[u8]| {
    let Some((&which, rest)) = data.split_first() else { return };
    let text = String::from_utf8_lossy(rest);
    match which % 5 {
        0 => check_calib(&text),
        1 => check_poses(&text),
        2 => check_times(&text),
        3 => {
            if let Ok(t) = parse_kitti(&text) {
                check_trajectory(&t)
            }
        }
        _ => {
            if let Ok(t) = parse_tum(&text) {
                let r_ok = t.poses().iter().all(|p| is_rotation(&p.fixed_view::<3, 3>(0, 0).into_owned()));
                assert!(r_ok, "a TUM quaternion that gives no rotation accepted");
                check_trajectory(&t)
            }
        }
    }
});
