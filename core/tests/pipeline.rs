//! The VO pipeline on random-weight images: every frame gets exactly one
//! finite pose, in order; missing frames hold the last good pose; the first
//! snippet and the later ones chain exactly as the module docs say (checked
//! against the nets and the integrator driven by hand); the same bits twice;
//! arena sizing.

mod common;

use dpvo_core::pipeline::{depth_to_u16, ArenaLayout, KittiLine, Stage, VoPipeline};
use dpvo_core::pose::odometry::{FramePose, Odometry, Source};
use dpvo_core::{DepthNet, Error, FlashImage, Frame, NetSpec, PoseNet, Preset};

/// `tiny` widths at 96×64.
fn tiny_spec() -> NetSpec {
    NetSpec::preset(Preset::Tiny).with_size(96, 64)
}

struct Run {
    poses: Vec<FramePose>,
    depth_bits: Vec<Vec<u32>>,
    lines: String,
}

/// Pushes `present.len()` frames (frame k = `common::frame(.., seed + k)`,
/// `None` where `present[k]` is false), then finishes.
fn run(img: &FlashImage<'_>, present: &[bool], seed: u64) -> Run {
    let spec = *img.spec();
    let (w, h) = (spec.width as usize, spec.height as usize);
    let mut arena = vec![0u8; VoPipeline::arena_layout(img).total()];
    let mut vo = VoPipeline::new(img, &mut arena).unwrap();
    let mut depth = vec![0f32; w * h];
    let mut out = Run { poses: vec![], depth_bits: vec![], lines: String::new() };
    for (k, &p) in present.iter().enumerate() {
        let frame = common::frame(w, h, seed + k as u64);
        let mut stages = vec![];
        let r = vo.push_frame_observed(p.then_some(&frame[..]), &mut depth, |s| stages.push(s)).unwrap();
        assert_eq!(stages, [Stage::Depth, Stage::Pose, Stage::Integration]);
        assert_eq!(r.frame, k as u32);
        assert_eq!(r.depth_written, p);
        if p {
            out.depth_bits.push(depth.iter().map(|v| v.to_bits()).collect());
        }
        out.poses.extend(r.poses);
    }
    assert!(vo.pending() <= present.len() as u32);
    out.poses.extend(vo.finish());
    for p in &out.poses {
        out.lines.push_str(&format!("{}\n", KittiLine::of(p)));
    }
    out
}

fn assert_one_finite_pose_each(poses: &[FramePose], n: usize) {
    assert_eq!(poses.len(), n, "one pose per frame");
    for (k, p) in poses.iter().enumerate() {
        assert_eq!(p.frame, k as u32, "poses in frame order");
        let row = dpvo_core::pose::se3::kitti_row(&p.pose);
        assert!(row.iter().all(|v| v.is_finite()), "frame {k}: {row:?}");
    }
}

fn same_pose(a: &FramePose, b: &FramePose) -> bool {
    a.pose == b.pose
}

#[test]
fn tiny_every_frame_gets_a_finite_pose_and_depth_the_same_bits_twice() {
    let spec = tiny_spec();
    let bytes = common::random_image(&spec, 7);
    let img = FlashImage::new_checked(&bytes).unwrap();
    let present = [true; 5];
    let a = run(&img, &present, 100);
    assert_one_finite_pose_each(&a.poses, 5);
    assert!(a.poses.iter().all(|p| p.estimated));
    assert_eq!(a.poses[0].pose, nalgebra::Isometry3::identity());
    assert!(a.poses[1..].iter().all(|p| p.pose != nalgebra::Isometry3::identity()), "motions are non-zero");
    assert_eq!(a.depth_bits.len(), 5);
    for d in &a.depth_bits {
        assert!(d.iter().all(|&b| f32::from_bits(b).is_finite() && depth_to_u16(f32::from_bits(b)) > 0));
    }
    let b = run(&img, &present, 100);
    assert_eq!(a.lines, b.lines, "poses.txt differs between two runs");
    assert_eq!(a.depth_bits, b.depth_bits, "depth differs between two runs");
    assert_eq!(a.lines.lines().count(), 5);
    assert!(a.lines.lines().all(|l| l.split(' ').count() == 12 && l.split(' ').all(|v| v.parse::<f64>().is_ok())));
}

/// The pipeline equals the nets and the integrator driven by hand with the
/// documented scheme: (0,1,2) → frame 1 by `prev`, frame 2 by `next`; then
/// (k−2, k−1, k) → frame k by `next`.
#[test]
fn snippets_chain_as_documented() {
    let spec = common::small_spec();
    let bytes = common::random_image(&spec, 3);
    let img = FlashImage::new_checked(&bytes).unwrap();
    let (w, h) = (spec.width as usize, spec.height as usize);
    let n = 6;
    let got = run(&img, &vec![true; n], 50);
    assert_one_finite_pose_each(&got.poses, n);

    let frames: Vec<Vec<u8>> = (0..n).map(|k| common::frame(w, h, 50 + k as u64)).collect();
    let mut da = vec![0u8; DepthNet::arena_bytes(&img)];
    let mut dn = DepthNet::new(&img, &mut da).unwrap();
    let mut pa = vec![0u8; PoseNet::arena_bytes(&img)];
    let mut pn = PoseNet::new(&img, &mut pa).unwrap();
    let mut depth = vec![0f32; w * h];
    for (k, f) in frames.iter().enumerate() {
        dn.run(Frame::Rgb(f), &mut depth).unwrap();
        let bits: Vec<u32> = depth.iter().map(|v| v.to_bits()).collect();
        assert_eq!(bits, got.depth_bits[k], "depth of frame {k}");
    }
    let snip = |pn: &mut PoseNet<'_>, k: usize| {
        pn.run([Frame::Rgb(&frames[k - 2]), Frame::Rgb(&frames[k - 1]), Frame::Rgb(&frames[k])], None).unwrap()
    };
    let mut odo = Odometry::<4>::new();
    let mut want = vec![*odo.current()];
    let first = snip(&mut pn, 2);
    want.push(*odo.advance_by_net(Some(&first.prev), Source::Prev));
    want.push(*odo.advance_by_net(Some(&first.next), Source::Next));
    for k in 3..n {
        let m = snip(&mut pn, k);
        want.push(*odo.advance_by_net(Some(&m.next), Source::Next));
    }
    assert_eq!(got.poses, want);
}

#[test]
fn missing_frames_hold_the_last_good_pose_and_the_window_spans_the_gap() {
    let spec = common::small_spec();
    let bytes = common::random_image(&spec, 5);
    let img = FlashImage::new_checked(&bytes).unwrap();
    let (w, h) = (spec.width as usize, spec.height as usize);
    //              0     1      2     3     4      5      6     7
    let present = [true, true, true, false, true, false, false, true];
    let got = run(&img, &present, 9);
    assert_one_finite_pose_each(&got.poses, present.len());
    for (k, p) in got.poses.iter().enumerate() {
        assert_eq!(p.estimated, present[k], "frame {k}");
        if !present[k] {
            assert!(same_pose(p, &got.poses[k - 1]), "frame {k} holds the pose before it");
        }
    }
    assert_eq!(got.depth_bits.len(), 5);

    // By hand: frame 4 from snippet (1, 2, 4), frame 7 from (2, 4, 7).
    let f = |k: usize| common::frame(w, h, 9 + k as u64);
    let mut pa = vec![0u8; PoseNet::arena_bytes(&img)];
    let mut pn = PoseNet::new(&img, &mut pa).unwrap();
    let mut odo = Odometry::<4>::new();
    let m = pn.run([Frame::Rgb(&f(0)), Frame::Rgb(&f(1)), Frame::Rgb(&f(2))], None).unwrap();
    odo.advance_by_net(Some(&m.prev), Source::Prev);
    odo.advance_by_net(Some(&m.next), Source::Next);
    odo.advance(None);
    let m = pn.run([Frame::Rgb(&f(1)), Frame::Rgb(&f(2)), Frame::Rgb(&f(4))], None).unwrap();
    let p4 = *odo.advance_by_net(Some(&m.next), Source::Next);
    odo.advance(None);
    odo.advance(None);
    let m = pn.run([Frame::Rgb(&f(2)), Frame::Rgb(&f(4)), Frame::Rgb(&f(7))], None).unwrap();
    let p7 = *odo.advance_by_net(Some(&m.next), Source::Next);
    assert_eq!(got.poses[4], p4);
    assert_eq!(got.poses[7], p7);
}

#[test]
fn missing_frames_at_the_start_and_before_the_first_snippet() {
    let spec = common::small_spec();
    let bytes = common::random_image(&spec, 6);
    let img = FlashImage::new_checked(&bytes).unwrap();
    let (w, h) = (spec.width as usize, spec.height as usize);
    let id = nalgebra::Isometry3::identity();

    // g0 = 1, g1 = 3, g2 = 6: frames 0 and 2 hold the identity at once; 3, 4, 5 wait for 6.
    let present = [false, true, false, true, false, false, true, true];
    let mut arena = vec![0u8; VoPipeline::arena_layout(&img).total()];
    let mut vo = VoPipeline::new(&img, &mut arena).unwrap();
    let mut depth = vec![0f32; w * h];
    let mut emitted = vec![];
    let mut all = vec![];
    for (k, &p) in present.iter().enumerate() {
        let frame = common::frame(w, h, 70 + k as u64);
        let r = vo.push_frame(p.then_some(&frame[..]), &mut depth).unwrap();
        emitted.push(r.poses.len());
        all.extend(r.poses);
    }
    assert_eq!(vo.world_frame(), Some(1));
    assert_eq!(emitted, [1, 1, 1, 0, 0, 0, 4, 1]);
    assert_eq!(vo.finish().len(), 0);
    assert_one_finite_pose_each(&all, present.len());
    let flags: Vec<bool> = all.iter().map(|p| p.estimated).collect();
    assert_eq!(flags, [false, true, false, true, false, false, true, true]);
    assert!(all[..3].iter().all(|p| p.pose == id));
    assert!(all[4].pose == all[3].pose && all[5].pose == all[3].pose);
    assert!(all[3].pose != id);

    // The sequence ends before g2: finish gives g1 and the rest P_g0, not estimated.
    for present in [&[true, true][..], &[true, true, false, false], &[false, true, true]] {
        let got = run(&img, present, 1);
        assert_one_finite_pose_each(&got.poses, present.len());
        let g0 = present.iter().position(|&p| p).unwrap();
        for (k, p) in got.poses.iter().enumerate() {
            assert_eq!(p.pose, id);
            assert_eq!(p.estimated, k == g0, "{present:?} frame {k}");
        }
    }
    // Nothing at all.
    let got = run(&img, &[false, false, false], 1);
    assert_one_finite_pose_each(&got.poses, 3);
    assert!(got.poses.iter().all(|p| !p.estimated && p.pose == id));
}

#[test]
fn arena_sizing_and_bad_lengths() {
    let spec = common::small_spec();
    let bytes = common::random_image(&spec, 8);
    let img = FlashImage::new_checked(&bytes).unwrap();
    let layout = ArenaLayout::of(&img);
    assert_eq!(layout.frames, (3 * 3 * 64 * 32usize).div_ceil(64) * 64);
    assert!(layout.depth >= DepthNet::arena_bytes(&img) && layout.pose >= PoseNet::arena_bytes(&img));
    let total = layout.total();

    let mut small = vec![0u8; 1024];
    assert_eq!(VoPipeline::new(&img, &mut small).unwrap_err(), Error::ArenaTooSmall { needed: total, got: 1024 });
    // An odd start skips one byte (the `got` of the error says so) and then needs one more.
    let mut exact = vec![0u8; total + 2];
    assert_eq!(VoPipeline::new(&img, &mut exact[1..total + 1]).unwrap_err(), Error::ArenaTooSmall { needed: total, got: total - 1 });
    let mut vo = VoPipeline::new(&img, &mut exact[1..]).unwrap();
    let mut depth = vec![0f32; 64 * 32];
    assert_eq!(vo.push_frame(Some(&[0u8; 10]), &mut depth).unwrap_err(), Error::BadLength("RGB frame"));
    assert_eq!(vo.push_frame(None, &mut depth[1..]).unwrap_err(), Error::BadLength("depth output"));
    assert_eq!(vo.frames_pushed(), 0, "a refused push changes nothing");
    let frame = common::frame(64, 32, 2);
    let r = vo.push_frame(Some(&frame), &mut depth).unwrap();
    assert_eq!(r.frame, 0);
    assert!(r.depth_written && !r.pose_ran);
}
