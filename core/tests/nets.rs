//! DepthNet and PoseNet on seeded random-weight flash images: output shapes,
//! finiteness, determinism, arena sizing, and an arena plan that never lets
//! two live buffers share memory (checked by poisoning freed regions).

mod common;

use dpvo_core::graph::Program;
use dpvo_core::{DepthNet, Error, FlashImage, Frame, NetSpec, PoseNet, Preset};
use half::f16;

/// `tiny` widths at a smaller input (96×64) to keep the test fast.
fn spec() -> NetSpec {
    NetSpec::preset(Preset::Tiny).with_size(96, 64)
}

fn depth_bits(img: &FlashImage<'_>, frame: &[u8], poison: bool) -> Vec<u32> {
    let spec = img.spec();
    let mut arena = vec![0u8; DepthNet::arena_bytes(img)];
    if poison {
        // A NaN everywhere: any read of memory that was never written shows up.
        for c in arena.chunks_exact_mut(2) {
            c.copy_from_slice(&f16::NAN.to_le_bytes());
        }
    }
    let mut net = DepthNet::new(img, &mut arena).unwrap();
    let mut depth = vec![0f32; spec.width as usize * spec.height as usize];
    net.run_observed(Frame::Rgb(frame), &mut depth, |op, arena, plan, prog| {
        if poison {
            poison_dead(op, arena, plan, prog);
        }
    })
    .unwrap();
    depth.iter().map(|v| v.to_bits()).collect()
}

/// After op `op` (time op + 1) fills every buffer whose last read was this op
/// with NaN: its memory is free from now on, so no later read may see it.
fn poison_dead(op: usize, arena: &mut [f16], plan: &dpvo_core::arena::Plan, prog: &Program) {
    let now = op as u16 + 1;
    for (id, b) in prog.buffers.iter().enumerate() {
        if b.last == now {
            let r = plan.region(id as u8);
            let is_output = id as u8 == prog.output || prog.pose.and_then(|p| p.field) == Some(id as u8);
            if !is_output {
                arena[r.start..r.start + r.len].fill(f16::NAN);
            }
        }
    }
}

#[test]
fn depth_net_gives_finite_positive_depth_the_same_bits_twice() {
    let spec = spec();
    let bytes = common::random_image(&spec, 42);
    let img = FlashImage::new_checked(&bytes).unwrap();
    let frame = common::frame(96, 64, 1);
    let a = depth_bits(&img, &frame, false);
    assert_eq!(a.len(), 96 * 64);
    assert!(a.iter().all(|&b| f32::from_bits(b).is_finite() && f32::from_bits(b) >= spec.depth_offset));
    assert!(a == depth_bits(&img, &frame, false), "two runs differ");
    assert!(a == depth_bits(&img, &frame, true), "a freed region was still read (plan overlap)");
    let other = depth_bits(&img, &common::frame(96, 64, 2), false);
    assert!(a != other, "output does not depend on the input");
}

fn pose_run(img: &FlashImage<'_>, frames: &[Vec<u8>; 3], poison: bool) -> (dpvo_core::PoseOutput, Vec<f32>) {
    let mut arena = vec![0u8; PoseNet::arena_bytes(img)];
    if poison {
        for c in arena.chunks_exact_mut(2) {
            c.copy_from_slice(&f16::NAN.to_le_bytes());
        }
    }
    let mut net = PoseNet::new(img, &mut arena).unwrap();
    assert!(net.has_field());
    let hw = img.spec().width as usize * img.spec().height as usize;
    let mut field = vec![0f32; 6 * hw];
    let f = [Frame::Rgb(&frames[0]), Frame::Rgb(&frames[1]), Frame::Rgb(&frames[2])];
    let out = net
        .run_observed(f, Some(&mut field), |op, arena, plan, prog| {
            if poison {
                poison_dead(op, arena, plan, prog)
            }
        })
        .unwrap();
    (out, field)
}

#[test]
fn pose_net_gives_finite_motions_and_field_the_same_bits_twice() {
    let spec = spec();
    let bytes = common::random_image(&spec, 43);
    let img = FlashImage::new_checked(&bytes).unwrap();
    let frames = [common::frame(96, 64, 1), common::frame(96, 64, 2), common::frame(96, 64, 3)];
    let (a, fa) = pose_run(&img, &frames, false);
    assert!(a.prev.is_finite() && a.next.is_finite());
    assert!(fa.iter().all(|v| v.is_finite()));
    let (b, fb) = pose_run(&img, &frames, true);
    assert_eq!(a, b);
    let bits = |f: &[f32]| f.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert!(bits(&fa) == bits(&fb), "residual field differs after poisoning freed regions");
    // Without the field only the head runs, with the same motions.
    let mut arena = vec![0u8; PoseNet::arena_bytes(&img)];
    let mut net = PoseNet::new(&img, &mut arena).unwrap();
    let f = [Frame::Rgb(&frames[0]), Frame::Rgb(&frames[1]), Frame::Rgb(&frames[2])];
    assert_eq!(net.run(f, None).unwrap(), a);
}

/// The field output is `t0 + σ(m)·δt` of the decoder's last buffer (δt in
/// channels `3s .. 3s + 3`, the mask logit m in channel `6 + s` for source
/// `s`), with t0 the motion's translation, in f32 with the core's sigmoid.
#[test]
fn pose_field_is_t0_plus_sigmoid_mask_times_delta() {
    let spec = spec();
    let bytes = common::random_image(&spec, 46);
    let img = FlashImage::new_checked(&bytes).unwrap();
    let frames = [common::frame(96, 64, 7), common::frame(96, 64, 8), common::frame(96, 64, 9)];
    let hw = 96 * 64;
    let mut arena = vec![0u8; PoseNet::arena_bytes(&img)];
    let mut net = PoseNet::new(&img, &mut arena).unwrap();
    let mut field = vec![0f32; 6 * hw];
    let mut decoder = Vec::new();
    let f = [Frame::Rgb(&frames[0]), Frame::Rgb(&frames[1]), Frame::Rgb(&frames[2])];
    let out = net
        .run_observed(f, Some(&mut field), |op, arena, plan, prog| {
            if op + 1 == prog.ops.len() {
                let r = plan.region(prog.pose.and_then(|p| p.field).unwrap());
                decoder = arena[r.start..r.start + r.len].to_vec();
            }
        })
        .unwrap();
    assert_eq!(decoder.len(), 8 * hw);
    for (s, m) in [out.prev, out.next].iter().enumerate() {
        for axis in 0..3 {
            for i in 0..hw {
                let g = dpvo_core::kernels::sigmoid(decoder[(6 + s) * hw + i].to_f32());
                let want = m.translation[axis] + g * decoder[(3 * s + axis) * hw + i].to_f32();
                let got = field[(3 * s + axis) * hw + i];
                assert!(got.to_bits() == want.to_bits(), "source {s} axis {axis} pixel {i}: {got} vs {want}");
            }
        }
    }
}

#[test]
fn arena_of_reported_size_works_one_byte_less_is_refused() {
    let spec = spec();
    let bytes = common::random_image(&spec, 44);
    let img = FlashImage::new_checked(&bytes).unwrap();
    for (needed, which) in [(DepthNet::arena_bytes(&img), 0), (PoseNet::arena_bytes(&img), 1)] {
        // u64 storage keeps the start aligned, so the usable size is exactly `n`.
        let mut store = vec![0u64; needed / 8 + 1];
        let arena: &mut [u8] = bytemuck::cast_slice_mut(&mut store);
        let short = &mut arena[..needed - 1];
        let e = if which == 0 { DepthNet::new(&img, short).map(|_| ()) } else { PoseNet::new(&img, short).map(|_| ()) };
        assert_eq!(e.unwrap_err(), Error::ArenaTooSmall { needed, got: needed - 2 });
        let exact = &mut arena[..needed];
        let ok = if which == 0 { DepthNet::new(&img, exact).map(|_| ()) } else { PoseNet::new(&img, exact).map(|_| ()) };
        ok.unwrap();
    }
}

#[test]
fn wrong_frame_and_output_lengths_are_errors() {
    let spec = spec();
    let bytes = common::random_image(&spec, 45);
    let img = FlashImage::new_checked(&bytes).unwrap();
    let mut arena = vec![0u8; DepthNet::arena_bytes(&img)];
    let mut net = DepthNet::new(&img, &mut arena).unwrap();
    let mut depth = vec![0f32; 96 * 64];
    assert_eq!(net.run(Frame::Rgb(&[0; 10]), &mut depth), Err(Error::BadLength("RGB frame")));
    assert_eq!(net.run(Frame::Gray(&[0; 96 * 64]), &mut depth[1..]), Err(Error::BadLength("depth output")));
    // Gray is replicated to three channels: same result as the equal RGB frame.
    let gray: Vec<u8> = (0..96 * 64).map(|i| (i % 251) as u8).collect();
    let rgb: Vec<u8> = gray.iter().flat_map(|&g| [g, g, g]).collect();
    let mut d2 = vec![0f32; 96 * 64];
    net.run(Frame::Gray(&gray), &mut depth).unwrap();
    net.run(Frame::Rgb(&rgb), &mut d2).unwrap();
    assert!(depth == d2, "gray and replicated RGB differ");
}
