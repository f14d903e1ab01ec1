//! The photometric alignment on scenes rendered exactly: a textured box (a
//! corridor: walls, floor, ceiling, end wall) seen from a reference camera at
//! the origin and from a current camera at a known motion. Both images and
//! the current frame's depth come from analytic ray–box intersections, so the
//! only error is the 8-bit quantisation of the images.

use dpvo_core::pose::photometric_align::{AlignConfig, PhotometricAlign};
use dpvo_core::{Error, Intrinsics};
use nalgebra::{Isometry3, Point3, Vector3};

const W: usize = 96;
const H: usize = 48;
const K: Intrinsics = Intrinsics { fx: 60.0, fy: 60.0, cx: 48.0, cy: 24.0 };

/// Solid texture: smooth at several scales, so that every pyramid level sees structure.
fn texture(p: &Point3<f64>) -> f64 {
    0.5 + 0.16 * (1.7 * p.x + 0.9 * p.z).sin()
        + 0.12 * (2.3 * p.y - 1.1 * p.z + 0.5).sin()
        + 0.08 * (4.1 * (p.x + p.y) + 2.9 * p.z).sin()
        + 0.05 * (0.6 * p.z + 0.4 * p.x).sin()
}

/// Distance along `dir` from `origin` (inside the box) to the box's inside.
fn to_box(origin: &Point3<f64>, dir: &Vector3<f64>) -> f64 {
    let planes = [(0, -2.0), (0, 2.0), (1, -1.5), (1, 1.5), (2, 14.0)];
    planes
        .iter()
        .filter_map(|&(axis, at)| {
            let t = (at - origin[axis]) / dir[axis];
            (dir[axis] != 0.0 && t > 0.0).then_some(t)
        })
        .fold(f64::INFINITY, f64::min)
}

/// The RGB image (gray in all three channels) of a camera at `pose`
/// (camera-to-reference), and its depth (z in that camera).
fn render(pose: &Isometry3<f64>) -> (Vec<u8>, Vec<f32>) {
    let (mut rgb, mut depth) = (Vec::with_capacity(3 * W * H), Vec::with_capacity(W * H));
    for v in 0..H {
        for u in 0..W {
            let ray = Vector3::new((u as f64 + 0.5 - K.cx as f64) / K.fx as f64, (v as f64 + 0.5 - K.cy as f64) / K.fy as f64, 1.0);
            let origin = Point3::from(pose.translation.vector);
            let dir = pose.rotation * ray;
            let lambda = to_box(&origin, &dir);
            let g = (255.0 * texture(&(origin + dir * lambda))).round().clamp(0.0, 255.0) as u8;
            rgb.extend_from_slice(&[g, g, g]);
            depth.push(lambda as f32);
        }
    }
    (rgb, depth)
}

/// The current camera in the reference camera: 3° of yaw, 0.5° of pitch and a step forward and aside.
fn truth() -> Isometry3<f64> {
    Isometry3::new(Vector3::new(0.06, 0.02, 0.35), Vector3::new(0.5f64.to_radians(), 3f64.to_radians(), 0.0))
}

fn rotation_error_deg(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    (a.rotation * b.rotation.inverse()).angle().to_degrees()
}

fn translation_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    (a.translation.vector - b.translation.vector).norm()
}

fn scratch() -> Vec<u8> {
    vec![0u8; PhotometricAlign::scratch_bytes(W, H)]
}

#[test]
fn an_under_turned_motion_is_brought_to_the_true_turn_and_step() {
    let (reference, _) = render(&Isometry3::identity());
    let (current, depth) = render(&truth());
    // What an under-turning PoseNet gives: a third of the yaw, the step a bit off.
    let net = Isometry3::new(Vector3::new(0.03, 0.0, 0.30), Vector3::new(0.5f64.to_radians(), 1f64.to_radians(), 0.0));
    let mut buf = scratch();
    let mut align = PhotometricAlign::new(K, W, H, &mut buf).unwrap();
    let (m, report) = align.refine(&reference, &current, &depth, &net).unwrap();
    assert!(report.refined && report.cost_after < report.cost_before, "{report:?}");
    let (before, after) = (rotation_error_deg(&net, &truth()), rotation_error_deg(&m, &truth()));
    assert!(after < 0.1, "rotation error {before:.3}° → {after:.3}°");
    let (before, after) = (translation_error(&net, &truth()), translation_error(&m, &truth()));
    assert!(after < 0.25 * before, "translation error {before:.4} → {after:.4}");
}

#[test]
fn the_true_motion_stays_where_it_is() {
    let (reference, _) = render(&Isometry3::identity());
    let (current, depth) = render(&truth());
    let mut buf = scratch();
    let mut align = PhotometricAlign::new(K, W, H, &mut buf).unwrap();
    let (m, _) = align.refine(&reference, &current, &depth, &truth()).unwrap();
    assert!(rotation_error_deg(&m, &truth()) < 0.05, "{}", rotation_error_deg(&m, &truth()));
    assert!(translation_error(&m, &truth()) < 0.01, "{}", translation_error(&m, &truth()));
}

#[test]
fn with_no_translation_levels_only_the_rotation_moves() {
    let (reference, _) = render(&Isometry3::identity());
    let (current, depth) = render(&truth());
    let net = Isometry3::new(truth().translation.vector, Vector3::new(0.0, 1f64.to_radians(), 0.0));
    let mut buf = scratch();
    let mut align = PhotometricAlign::new(K, W, H, &mut buf).unwrap();
    align.set_config(AlignConfig { translation_levels: 0, ..AlignConfig::DEFAULT });
    let (m, report) = align.refine(&reference, &current, &depth, &net).unwrap();
    assert!(report.refined);
    assert_eq!(m.translation, net.translation, "the network's translation is kept bit for bit");
    assert!(rotation_error_deg(&m, &truth()) < 0.1, "{}", rotation_error_deg(&m, &truth()));
}

#[test]
fn the_network_motion_is_kept_when_the_pair_says_nothing_or_the_change_is_too_large() {
    let (reference, _) = render(&Isometry3::identity());
    let (current, depth) = render(&truth());
    let net = Isometry3::new(Vector3::new(0.03, 0.0, 0.3), Vector3::new(0.0, 1f64.to_radians(), 0.0));
    let mut buf = scratch();
    let mut align = PhotometricAlign::new(K, W, H, &mut buf).unwrap();

    // A blank wall: every warp explains it equally well.
    let blank = vec![128u8; 3 * W * H];
    let (m, report) = align.refine(&blank, &blank, &depth, &net).unwrap();
    assert!(!report.refined);
    assert_eq!(m, net);

    // No valid depth (0, negative, NaN, infinite): no pixel to align.
    let bad: Vec<f32> = (0..W * H).map(|i| [0.0, -1.0, f32::NAN, f32::INFINITY][i % 4]).collect();
    let (m, report) = align.refine(&reference, &current, &bad, &net).unwrap();
    assert!(!report.refined && report.pixels == 0 && report.cost_before.is_nan(), "{report:?}");
    assert_eq!(m, net);

    // A non-finite motion is handed back as it came, without a panic.
    let nan = Isometry3::new(Vector3::new(f64::NAN, 0.0, 0.0), Vector3::zeros());
    let (m, report) = align.refine(&reference, &current, &depth, &nan).unwrap();
    assert!(!report.refined && m.translation.vector.x.is_nan());

    // The 2° correction exceeds a 0.5° bound on the change.
    align.set_config(AlignConfig { max_rotation_change: 0.5f64.to_radians(), ..AlignConfig::DEFAULT });
    let (m, report) = align.refine(&reference, &current, &depth, &net).unwrap();
    assert!(!report.refined);
    assert_eq!(m, net);
}

/// The refined motion replaces the network's only when the cost drops by
/// `min_gain` of itself at least: a margin just above the drop the refinement
/// finds keeps the network's motion bit for bit, one just below takes the
/// refined motion.
#[test]
fn a_refinement_that_gains_less_than_min_gain_keeps_the_network_motion() {
    let (reference, _) = render(&Isometry3::identity());
    let (current, depth) = render(&truth());
    let net = Isometry3::new(Vector3::new(0.03, 0.0, 0.3), Vector3::new(0.0, 1f64.to_radians(), 0.0));
    let mut buf = scratch();
    let mut align = PhotometricAlign::new(K, W, H, &mut buf).unwrap();
    align.set_config(AlignConfig { min_gain: 0.0, ..AlignConfig::DEFAULT });
    let (free, report) = align.refine(&reference, &current, &depth, &net).unwrap();
    assert!(report.refined, "{report:?}");
    let gain = 1.0 - report.cost_after / report.cost_before;
    assert!(gain > 0.02, "the test pair gains {gain}");

    align.set_config(AlignConfig { min_gain: gain + 0.01, ..AlignConfig::DEFAULT });
    let (m, report) = align.refine(&reference, &current, &depth, &net).unwrap();
    assert!(!report.refined, "{report:?}");
    assert_eq!(m, net);

    align.set_config(AlignConfig { min_gain: gain - 0.01, ..AlignConfig::DEFAULT });
    let (m, report) = align.refine(&reference, &current, &depth, &net).unwrap();
    assert!(report.refined, "{report:?}");
    assert_eq!(m, free);
}

#[test]
fn bad_buffers_and_cameras_are_typed_errors() {
    let mut buf = scratch();
    let short = buf.len() - 4;
    assert!(matches!(PhotometricAlign::new(K, W, H, &mut buf[..short]), Err(Error::ArenaTooSmall { .. })));
    assert!(matches!(PhotometricAlign::new(K, 8, 4, &mut buf), Err(Error::BadSpec(_))));
    let bad = Intrinsics { fx: 0.0, ..K };
    assert!(matches!(PhotometricAlign::new(bad, W, H, &mut buf), Err(Error::BadSpec("intrinsics"))));
    let nan = Intrinsics { cy: f32::NAN, ..K };
    assert!(matches!(PhotometricAlign::new(nan, W, H, &mut buf), Err(Error::BadSpec("intrinsics"))));

    // Any start address works: the scratch is aligned inside the buffer.
    for skip in 0..3 {
        let mut big = vec![0u8; PhotometricAlign::scratch_bytes(W, H) + 3];
        assert!(PhotometricAlign::new(K, W, H, &mut big[skip..]).is_ok(), "skip {skip}");
    }

    let mut align = PhotometricAlign::new(K, W, H, &mut buf).unwrap();
    let (frame, depth) = (vec![0u8; 3 * W * H], vec![1f32; W * H]);
    let m = Isometry3::identity();
    assert_eq!(align.refine(&frame[1..], &frame, &depth, &m).unwrap_err(), Error::BadLength("alignment reference frame"));
    assert_eq!(align.refine(&frame, &frame[1..], &depth, &m).unwrap_err(), Error::BadLength("alignment current frame"));
    assert_eq!(align.refine(&frame, &frame, &depth[1..], &m).unwrap_err(), Error::BadLength("alignment depth"));
}
