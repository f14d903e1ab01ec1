//! Mirror-averaged pose (the image's `FLAG_POSE_MIRROR_AVERAGE`): the
//! pipeline's motion is the mean of PoseNet on each snippet and on its mirror
//! image mirrored back, for every snippet of a sequence (so the frame store is
//! restored); a mirrored sequence gives exactly the mirrored trajectory; a
//! mirror-symmetric sequence has no yaw, roll or sideways motion. Without the
//! flag the last two fail for the same random weights, so they test the
//! averaging and not the network.

mod common;

use dpvo_core::flash_image::FLAG_POSE_MIRROR_AVERAGE;
use dpvo_core::flash_writer::set_flags;
use dpvo_core::nets::frame::mirror_rgb_rows;
use dpvo_core::nets::pose_net::Motion;
use dpvo_core::pose::odometry::{FramePose, Odometry, Source};
use dpvo_core::pose::se3::isometry_from_motion;
use dpvo_core::{FlashImage, Frame, PoseNet};
use nalgebra::{Isometry3, Matrix4};

const FRAMES: usize = 6;

/// The same random weights without and with the mirror-average flag.
fn images() -> (Vec<u8>, Vec<u8>) {
    let plain = common::random_image(&common::small_spec(), 21);
    let mut mirrored = plain.clone();
    set_flags(&mut mirrored, FLAG_POSE_MIRROR_AVERAGE).unwrap();
    (plain, mirrored)
}

fn frames(seed: u64) -> Vec<Vec<u8>> {
    let s = common::small_spec();
    (0..FRAMES).map(|k| common::frame(s.width as usize, s.height as usize, seed + k as u64)).collect()
}

fn mirror(frame: &[u8]) -> Vec<u8> {
    let mut m = frame.to_vec();
    mirror_rgb_rows(&mut m, common::small_spec().width as usize);
    m
}

/// Every frame's pose from the pipeline of `image`.
fn trajectory(image: &[u8], frames: &[Vec<u8>]) -> Vec<FramePose> {
    let img = FlashImage::new_checked(image).unwrap();
    let mut arena = vec![0u8; dpvo_core::pipeline::VoPipeline::arena_layout(&img).total()];
    let mut vo = dpvo_core::pipeline::VoPipeline::new(&img, &mut arena).unwrap();
    assert_eq!(vo.mirror_average(), img.pose_mirror_average(), "the pipeline follows the image's flag");
    let mut depth = vec![0f32; vo.depth_len()];
    let mut poses = vec![];
    for f in frames {
        poses.extend(vo.push_frame(Some(f), &mut depth).unwrap().poses);
    }
    poses.extend(vo.finish());
    assert_eq!(poses.len(), frames.len());
    poses
}

/// `S = diag(−1, 1, 1)` as a homogeneous matrix.
fn s() -> Matrix4<f64> {
    Matrix4::from_diagonal(&nalgebra::Vector4::new(-1.0, 1.0, 1.0, 1.0))
}

fn max_abs_diff(a: &Matrix4<f64>, b: &Matrix4<f64>) -> f64 {
    (a - b).abs().max()
}

#[test]
fn motion_mirrored_is_conjugation_by_the_mirror() {
    let motions = [
        Motion { rotation: [0.01, -0.02, 0.03], translation: [0.5, -0.1, 1.2] },
        Motion { rotation: [-0.3, 0.2, 0.1], translation: [-1.0, 2.0, 0.3] },
        Motion { rotation: [0.0, 0.7, 0.0], translation: [0.0, 0.0, -2.0] },
    ];
    for m in motions {
        let want = s() * isometry_from_motion(&m).to_homogeneous() * s();
        let got = isometry_from_motion(&m.mirrored()).to_homogeneous();
        assert!(max_abs_diff(&got, &want) < 1e-6, "{m:?}: {got} against {want}");
        assert_eq!(m.mirrored().mirrored(), m, "its own inverse");
    }
}

#[test]
fn each_snippet_gives_the_mean_of_posenet_on_it_and_on_its_mirror_image() {
    let (_, image) = images();
    let frames = frames(70);
    let got = trajectory(&image, &frames);

    let img = FlashImage::new_checked(&image).unwrap();
    let mut pa = vec![0u8; PoseNet::arena_bytes(&img)];
    let mut pn = PoseNet::new(&img, &mut pa).unwrap();
    let averaged = |pn: &mut PoseNet<'_>, k: usize| {
        let snippet = [&frames[k - 2], &frames[k - 1], &frames[k]];
        let plain = pn.run(snippet.map(|f| Frame::Rgb(f)), None).unwrap();
        let m = snippet.map(|f| mirror(f));
        let back = pn.run([Frame::Rgb(&m[0]), Frame::Rgb(&m[1]), Frame::Rgb(&m[2])], None).unwrap().mirrored();
        assert_ne!(plain, back, "snippet {k}: random weights are not mirror-symmetric");
        (plain.prev.mean(&back.prev), plain.next.mean(&back.next))
    };
    let mut odo = Odometry::<4>::new();
    let mut want = vec![*odo.current()];
    let (prev, next) = averaged(&mut pn, 2);
    want.push(*odo.advance_by_net(Some(&prev), Source::Prev));
    want.push(*odo.advance_by_net(Some(&next), Source::Next));
    for k in 3..FRAMES {
        let (_, next) = averaged(&mut pn, k);
        want.push(*odo.advance_by_net(Some(&next), Source::Next));
    }
    assert_eq!(got, want);
}

#[test]
fn a_mirrored_sequence_gives_the_mirrored_trajectory() {
    let (plain, averaged) = images();
    let frames = frames(90);
    let mirrored: Vec<Vec<u8>> = frames.iter().map(|f| mirror(f)).collect();
    let worst = |image: &[u8]| {
        let a = trajectory(image, &frames);
        let b = trajectory(image, &mirrored);
        let h = |p: &Isometry3<f64>| p.to_homogeneous();
        a.iter().zip(&b).map(|(a, b)| max_abs_diff(&(s() * h(&a.pose) * s()), &h(&b.pose))).fold(0.0, f64::max)
    };
    let with = worst(&averaged);
    let without = worst(&plain);
    assert!(with < 1e-12, "mirror-averaged: the mirrored sequence's poses differ from S·P·S by {with:e}");
    assert!(without > 1e-6, "without averaging the random weights are not equivariant ({without:e}), so the test is vacuous");
}

#[test]
fn a_mirror_symmetric_sequence_has_no_yaw_roll_or_sideways_motion() {
    let (plain, averaged) = images();
    let w = common::small_spec().width as usize;
    // Each row made left-right symmetric: pixel x copies pixel w−1−x on the right half.
    let symmetric: Vec<Vec<u8>> = frames(110)
        .into_iter()
        .map(|mut f| {
            for row in f.chunks_exact_mut(3 * w) {
                for x in w / 2..w {
                    let src = 3 * (w - 1 - x);
                    row.copy_within(src..src + 3, 3 * x);
                }
            }
            assert_eq!(mirror(&f), f);
            f
        })
        .collect();
    // Yaw, roll and sideways motion live in these pose entries: R01, R02, R10, R20, t_x.
    let off_plane = |poses: &[FramePose]| {
        poses
            .iter()
            .map(|p| {
                let m = p.pose.to_homogeneous();
                [m[(0, 1)], m[(0, 2)], m[(1, 0)], m[(2, 0)], m[(0, 3)]].iter().fold(0f64, |a, v| a.max(v.abs()))
            })
            .fold(0.0, f64::max)
    };
    let with = off_plane(&trajectory(&averaged, &symmetric));
    let without = off_plane(&trajectory(&plain, &symmetric));
    assert!(with < 1e-12, "mirror-averaged yaw/roll/sideways entries reach {with:e}");
    assert!(without > 1e-6, "the random weights are biased without averaging ({without:e}), so the test is vacuous");
}
