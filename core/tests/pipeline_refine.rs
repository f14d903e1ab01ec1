//! The pipeline with the image's photometric-refinement flag: it reserves the
//! alignment's scratch only then, and each frame's motion from `g2` on is
//! exactly what [`PhotometricAlign::refine`] makes of PoseNet's (inverted)
//! `next` motion with the snippet's target as reference, the new frame as
//! current and the new frame's depth — checked against that computation done
//! by hand from the bare networks, bit for bit.

mod common;

use dpvo_core::flash_image::FLAG_POSE_PHOTOMETRIC_REFINE;
use dpvo_core::flash_writer::set_flags;
use dpvo_core::pipeline::VoPipeline;
use dpvo_core::pose::odometry::{FramePose, Odometry, Source};
use dpvo_core::pose::photometric_align::PhotometricAlign;
use dpvo_core::pose::se3::isometry_from_motion;
use dpvo_core::{DepthNet, Error, FlashImage, Frame, PoseNet};

const FRAMES: usize = 6;

/// A texture panning right by 1.5 pixels a frame, as in a slow turn.
fn frames(w: usize, h: usize) -> Vec<Vec<u8>> {
    (0..FRAMES)
        .map(|k| {
            let mut f = Vec::with_capacity(3 * w * h);
            for y in 0..h {
                for x in 0..w {
                    let u = x as f32 + 1.5 * k as f32;
                    let g = 128.0 + 60.0 * (u * 0.31).sin() * (y as f32 * 0.23).cos() + 30.0 * (u * 0.11 + y as f32 * 0.07).sin();
                    f.extend_from_slice(&[g as u8; 3]);
                }
            }
            f
        })
        .collect()
}

fn images() -> (Vec<u8>, Vec<u8>) {
    let plain = common::random_image(&common::small_spec(), 31);
    let mut refine = plain.clone();
    set_flags(&mut refine, FLAG_POSE_PHOTOMETRIC_REFINE).unwrap();
    (plain, refine)
}

#[test]
fn the_scratch_is_reserved_only_with_the_flag() {
    let (plain, refine) = images();
    let (plain, refine) = (FlashImage::new_checked(&plain).unwrap(), FlashImage::new_checked(&refine).unwrap());
    let (a, b) = (VoPipeline::arena_layout(&plain), VoPipeline::arena_layout(&refine));
    assert_eq!(a.align, 0);
    let spec = refine.spec();
    assert!(b.align >= PhotometricAlign::scratch_bytes(spec.width as usize, spec.height as usize));
    assert_eq!((a.depth, a.pose, a.frames), (b.depth, b.pose, b.frames));
    assert_eq!(b.total(), a.total() + b.align);

    let mut arena = vec![0u8; b.total() - 1];
    assert!(matches!(VoPipeline::new(&refine, &mut arena), Err(Error::ArenaTooSmall { .. })));
    let mut arena = vec![0u8; b.total()];
    let vo = VoPipeline::new(&refine, &mut arena).unwrap();
    assert!(vo.photometric_refine());
    let mut arena = vec![0u8; a.total()];
    assert!(!VoPipeline::new(&plain, &mut arena).unwrap().photometric_refine());
}

#[test]
fn each_motion_from_g2_on_is_the_alignment_of_posenets_next_motion() {
    let (plain_bytes, refine_bytes) = images();
    let (plain, refine) = (FlashImage::new_checked(&plain_bytes).unwrap(), FlashImage::new_checked(&refine_bytes).unwrap());
    let spec = *refine.spec();
    let (w, h) = (spec.width as usize, spec.height as usize);
    let frames = frames(w, h);

    // The pipeline, with the flag.
    let mut arena = vec![0u8; VoPipeline::arena_layout(&refine).total()];
    let mut vo = VoPipeline::new(&refine, &mut arena).unwrap();
    let mut depth = vec![0f32; w * h];
    let mut poses: Vec<FramePose> = vec![];
    for (k, f) in frames.iter().enumerate() {
        poses.extend(vo.push_frame(Some(f), &mut depth).unwrap().poses);
        assert_eq!(vo.last_alignment().is_some(), k >= 2, "frame {k}: the alignment runs from the third frame on");
    }
    // A missing frame runs nothing.
    poses.extend(vo.push_frame(None, &mut depth).unwrap().poses);
    assert!(vo.last_alignment().is_none());
    poses.extend(vo.finish());

    // By hand, from the bare networks.
    let mut darena = vec![0u8; DepthNet::arena_bytes(&plain)];
    let mut dnet = DepthNet::new(&plain, &mut darena).unwrap();
    let mut parena = vec![0u8; PoseNet::arena_bytes(&plain)];
    let mut pnet = PoseNet::new(&plain, &mut parena).unwrap();
    let mut scratch = vec![0u8; PhotometricAlign::scratch_bytes(w, h)];
    let mut align = PhotometricAlign::new(refine.intrinsics(), w, h, &mut scratch).unwrap();
    let mut odo: Odometry<4> = Odometry::new();
    let mut want = vec![*odo.current()];
    let mut refined = 0;
    for k in 2..FRAMES {
        let m = pnet.run([Frame::Rgb(&frames[k - 2]), Frame::Rgb(&frames[k - 1]), Frame::Rgb(&frames[k])], None).unwrap();
        if k == 2 {
            want.push(*odo.advance_by_net(Some(&m.prev), Source::Prev));
        }
        dnet.run(Frame::Rgb(&frames[k]), &mut depth).unwrap();
        let net = isometry_from_motion(&m.next).inverse();
        let (mk, report) = align.refine(&frames[k - 1], &frames[k], &depth, &net).unwrap();
        refined += report.refined as usize;
        want.push(*odo.advance(Some(mk)));
    }
    assert!(refined > 0, "the alignment changed no motion, so this test would not see its wiring");
    assert_eq!(poses.len(), FRAMES + 1);
    for (k, (got, want)) in poses.iter().zip(&want).enumerate() {
        assert_eq!(got.pose, want.pose, "frame {k}");
    }
    assert_eq!(poses[FRAMES].pose, poses[FRAMES - 1].pose, "the missing frame holds the last pose");
}
