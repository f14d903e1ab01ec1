//! The C interface, called as C calls it: it gives the core's own poses and
//! depth maps (network size, camera size, gray, missing frames), two
//! pipelines on two threads give the same answers, and every bad input is
//! its own status with nothing written.

#[path = "../../tests/common/mod.rs"]
mod common;

use std::ffi::CStr;
use std::ptr::{null, null_mut};

use dpvo::*;
use dpvo_core::pipeline::{quantise_depth, VoPipeline};
use dpvo_core::resize::{resize_rgb8, scratch_len};
use dpvo_core::FlashImage;

/// Arena bytes aligned to `DPVO_ARENA_ALIGN`, with `skew` bytes skipped.
struct Arena {
    buf: Vec<u8>,
    start: usize,
    len: usize,
}

impl Arena {
    fn new(len: usize, skew: usize) -> Arena {
        let buf = vec![0xa5u8; len + DPVO_ARENA_ALIGN + skew];
        let start = buf.as_ptr().align_offset(DPVO_ARENA_ALIGN) + skew;
        Arena { buf, start, len }
    }

    fn ptr(&mut self) -> *mut u8 {
        self.buf[self.start..].as_mut_ptr()
    }
}

fn arena_size(image: &[u8], camera: (u32, u32)) -> Result<usize, DpvoStatus> {
    let mut n = 0usize;
    // SAFETY: a live slice and a live out-parameter.
    match unsafe { dpvo_arena_size(image.as_ptr(), image.len(), camera.0, camera.1, &mut n) } {
        DpvoStatus::Ok => Ok(n),
        s => Err(s),
    }
}

/// An open pipeline on `image` with its arena (kept alive beside it).
fn open(image: &[u8], camera: (u32, u32)) -> (Arena, *mut DpvoPipeline) {
    let mut arena = Arena::new(arena_size(image, camera).unwrap(), 0);
    let mut p = null_mut();
    // SAFETY: image and arena outlive the pipeline in every test.
    let s = unsafe { dpvo_open(image.as_ptr(), image.len(), camera.0, camera.1, arena.ptr(), arena.len, &mut p) };
    assert_eq!(s, DpvoStatus::Ok);
    (arena, p)
}

fn poses(p: *mut DpvoPipeline) -> Vec<DpvoPose> {
    let mut out = Vec::new();
    loop {
        let mut pose = DpvoPose { frame: u32::MAX, estimated: false, camera_to_world: [0.0; 12] };
        let mut has = false;
        // SAFETY: an open pipeline and live out-parameters.
        assert_eq!(unsafe { dpvo_next_pose(p, &mut pose, &mut has) }, DpvoStatus::Ok);
        if !has {
            return out;
        }
        out.push(pose);
    }
}

fn depth(p: *mut DpvoPipeline, n: usize) -> Vec<f32> {
    let mut d = vec![0f32; n];
    // SAFETY: an open pipeline and a buffer of `n` floats.
    assert_eq!(unsafe { dpvo_depth(p, d.as_mut_ptr(), n) }, DpvoStatus::Ok);
    d
}

/// What the ABI returned for a sequence: every pose's KITTI row and every depth map.
#[derive(Debug, PartialEq)]
struct Outputs {
    poses: Vec<(u32, bool, [f64; 12])>,
    depths: Vec<Vec<f32>>,
}

/// Runs `frames` (RGB or gray at `size`; `None` missing) through the ABI.
fn through_abi(image: &[u8], camera: (u32, u32), frames: &[Option<Vec<u8>>], size: (u32, u32), format: u32) -> Outputs {
    let (_arena, p) = open(image, camera);
    let n = 64 * 32;
    let mut out = Outputs { poses: Vec::new(), depths: Vec::new() };
    for f in frames {
        // SAFETY: an open pipeline and live frame bytes.
        let s = unsafe {
            match f {
                Some(px) => dpvo_push_frame(p, px.as_ptr(), px.len(), size.0, size.1, format),
                None => dpvo_push_missing(p),
            }
        };
        assert_eq!(s, DpvoStatus::Ok);
        if f.is_some() {
            out.depths.push(depth(p, n));
        }
        out.poses.extend(poses(p).iter().map(|q| (q.frame, q.estimated, q.camera_to_world)));
    }
    // SAFETY: an open pipeline.
    assert_eq!(unsafe { dpvo_finish(p) }, DpvoStatus::Ok);
    out.poses.extend(poses(p).iter().map(|q| (q.frame, q.estimated, q.camera_to_world)));
    // SAFETY: an open pipeline, closed once.
    unsafe { dpvo_close(p) };
    out
}

/// The same frames (RGB at network size) through the core's `VoPipeline`.
fn through_core(image: &[u8], frames: &[Option<Vec<u8>>]) -> Outputs {
    let img = FlashImage::new_checked(image).unwrap();
    let mut arena = vec![0u8; VoPipeline::arena_layout(&img).total() + 2];
    let mut vo = VoPipeline::new(&img, &mut arena).unwrap();
    let mut d = vec![0f32; vo.depth_len()];
    let mut out = Outputs { poses: Vec::new(), depths: Vec::new() };
    let row = |q: dpvo_core::pose::odometry::FramePose| (q.frame, q.estimated, dpvo_core::pose::se3::kitti_row(&q.pose));
    for f in frames {
        let r = vo.push_frame(f.as_deref(), &mut d).unwrap();
        if r.depth_written {
            out.depths.push(d.clone());
        }
        out.poses.extend(r.poses.map(row));
    }
    out.poses.extend(vo.finish().map(row));
    out
}

fn image() -> Vec<u8> {
    common::random_image(&common::small_spec(), 7)
}

fn rgb_frames(n: u64) -> Vec<Option<Vec<u8>>> {
    (0..n).map(|k| Some(common::frame(64, 32, 100 + k))).collect()
}

#[test]
fn the_abi_gives_the_cores_poses_and_depth() {
    let image = image();
    let mut frames = rgb_frames(6);
    frames[3] = None;
    let core = through_core(&image, &frames);
    assert_eq!(core.poses.len(), 6);
    assert_eq!(through_abi(&image, (0, 0), &frames, (64, 32), DPVO_PIXEL_RGB8), core);
    // Gray frames are the RGB frames with R = G = B.
    let gray: Vec<_> = (0..5u64).map(|k| Some(common::frame(64, 32, 200 + k).iter().step_by(3).copied().collect::<Vec<u8>>())).collect();
    let as_rgb: Vec<_> = gray.iter().map(|g| g.as_ref().map(|g| g.iter().flat_map(|&v| [v; 3]).collect())).collect();
    assert_eq!(through_abi(&image, (0, 0), &gray, (64, 32), DPVO_PIXEL_GRAY8), through_core(&image, &as_rgb));
}

#[test]
fn camera_sized_frames_are_resized_as_dpvo_run_resizes() {
    let image = image();
    let (cw, ch) = (150usize, 70usize);
    let camera: Vec<_> = (0..4u64).map(|k| Some(common::frame(cw, ch, 300 + k))).collect();
    let mut scratch = vec![0f32; scratch_len(ch, 64)];
    let resized: Vec<_> = camera
        .iter()
        .map(|f| {
            let mut out = vec![0u8; 64 * 32 * 3];
            resize_rgb8(f.as_ref().unwrap(), cw, ch, &mut out, 64, 32, &mut scratch).unwrap();
            Some(out)
        })
        .collect();
    let want = through_core(&image, &resized);
    assert_eq!(through_abi(&image, (cw as u32, ch as u32), &camera, (cw as u32, ch as u32), DPVO_PIXEL_RGB8), want);
    // Network-size frames are still taken when a camera size is set.
    assert_eq!(through_abi(&image, (cw as u32, ch as u32), &resized, (64, 32), DPVO_PIXEL_RGB8), want);
    // Gray at camera size: made RGB, then resized.
    let gray: Vec<_> = camera.iter().map(|f| Some(f.as_ref().unwrap().iter().step_by(3).copied().collect::<Vec<u8>>())).collect();
    let gray_resized: Vec<_> = gray
        .iter()
        .map(|g| {
            let rgb: Vec<u8> = g.as_ref().unwrap().iter().flat_map(|&v| [v; 3]).collect();
            let mut out = vec![0u8; 64 * 32 * 3];
            resize_rgb8(&rgb, cw, ch, &mut out, 64, 32, &mut scratch).unwrap();
            Some(out)
        })
        .collect();
    assert_eq!(
        through_abi(&image, (cw as u32, ch as u32), &gray, (cw as u32, ch as u32), DPVO_PIXEL_GRAY8),
        through_core(&image, &gray_resized)
    );
}

#[test]
fn pipelines_on_two_threads_answer_as_one_alone() {
    let image = image();
    let frames = rgb_frames(5);
    let alone = through_abi(&image, (0, 0), &frames, (64, 32), DPVO_PIXEL_RGB8);
    let both: Vec<Outputs> = std::thread::scope(|s| {
        let runs: Vec<_> = (0..2).map(|_| s.spawn(|| through_abi(&image, (0, 0), &frames, (64, 32), DPVO_PIXEL_RGB8))).collect();
        runs.into_iter().map(|r| r.join().unwrap()).collect()
    });
    assert!(both.iter().all(|o| *o == alone));
}

#[test]
fn depth_png_and_kitti_line_are_dpvo_runs_bytes() {
    let image = image();
    let (_arena, p) = open(&image, (0, 0));
    let f = common::frame(64, 32, 9);
    // SAFETY: an open pipeline, live buffers and out-parameters throughout.
    unsafe {
        assert_eq!(dpvo_push_frame(p, f.as_ptr(), f.len(), 64, 32, DPVO_PIXEL_RGB8), DpvoStatus::Ok);
        let mut size = 0;
        assert_eq!(dpvo_depth_png_size(p, &mut size), DpvoStatus::Ok);
        let mut png = vec![0u8; size];
        let mut written = 0;
        assert_eq!(dpvo_depth_png(p, png.as_mut_ptr(), png.len(), &mut written), DpvoStatus::Ok);
        assert_eq!(written, size);
        let mut q = vec![0u16; 64 * 32];
        quantise_depth(&depth(p, 64 * 32), &mut q).unwrap();
        let mut u16s = vec![0u16; 64 * 32];
        assert_eq!(dpvo_depth_u16(p, u16s.as_mut_ptr(), u16s.len()), DpvoStatus::Ok);
        assert_eq!(u16s, q);
        assert_eq!(png, dpvo_firmware_sim::report::encode_depth_png(&q, 64, 32).unwrap());
        let pose = poses(p)[0];
        let mut line = [0 as std::ffi::c_char; DPVO_KITTI_LINE_MAX];
        assert_eq!(dpvo_pose_kitti_line(&pose, line.as_mut_ptr(), line.len(), &mut written), DpvoStatus::Ok);
        let text = CStr::from_ptr(line.as_ptr()).to_str().unwrap();
        assert_eq!(text.len(), written);
        // Frame 0 is the world: the identity, as `poses.txt` writes it.
        let (one, zero) = ("1.000000000e+00", "0.000000000e+00");
        let identity = [one, zero, zero, zero, zero, one, zero, zero, zero, zero, one, zero].join(" ");
        assert_eq!(text, identity);
        // One byte short of the line and its NUL.
        assert_eq!(dpvo_pose_kitti_line(&pose, line.as_mut_ptr(), written, &mut written), DpvoStatus::BufferTooSmall);
        dpvo_close(p);
    }
}

#[test]
fn bad_images_and_arenas_are_refused_with_their_own_status() {
    let image = image();
    let size = arena_size(&image, (0, 0)).unwrap();
    let mut p = null_mut();
    let try_open = |bytes: &[u8], arena: &mut Arena, p: &mut *mut DpvoPipeline| {
        // SAFETY: live buffers; nothing outlives the call on failure.
        unsafe { dpvo_open(bytes.as_ptr(), bytes.len(), 0, 0, arena.ptr(), arena.len, p) }
    };
    assert_eq!(try_open(&image, &mut Arena::new(size - 1, 0), &mut p), DpvoStatus::ArenaTooSmall);
    assert_eq!(try_open(&image, &mut Arena::new(size, 1), &mut p), DpvoStatus::ArenaMisaligned);
    let mut flipped = image.clone();
    *flipped.last_mut().unwrap() ^= 0x10;
    assert_eq!(try_open(&flipped, &mut Arena::new(size, 0), &mut p), DpvoStatus::ImageCrcMismatch);
    assert_eq!(try_open(&image[..40], &mut Arena::new(size, 0), &mut p), DpvoStatus::ImageTruncated);
    let mut magic = image.clone();
    magic[0] = b'X';
    assert_eq!(try_open(&magic, &mut Arena::new(size, 0), &mut p), DpvoStatus::ImageBadMagic);
    assert_eq!(arena_size(&flipped, (0, 0)), Err(DpvoStatus::ImageCrcMismatch));
    assert!(p.is_null(), "a refused open wrote a handle");
    // An image at an odd address.
    let mut shifted = vec![0u8; image.len() + 1];
    shifted[1..].copy_from_slice(&image);
    assert_eq!(try_open(&shifted[1..], &mut Arena::new(size, 0), &mut p), DpvoStatus::ImageMisaligned);
    assert_eq!(arena_size(&image, (0, 5)), Err(DpvoStatus::BadCameraSize));
    assert_eq!(arena_size(&image, (u32::MAX, u32::MAX)), Err(DpvoStatus::BadCameraSize));
    // SAFETY: null pointers where pointers are required.
    unsafe {
        let mut n = 0;
        assert_eq!(dpvo_arena_size(null(), 10, 0, 0, &mut n), DpvoStatus::NullPointer);
        assert_eq!(dpvo_arena_size(image.as_ptr(), image.len(), 0, 0, null_mut()), DpvoStatus::NullPointer);
        let mut arena = Arena::new(size, 0);
        assert_eq!(dpvo_open(image.as_ptr(), image.len(), 0, 0, null_mut(), size, &mut p), DpvoStatus::NullPointer);
        assert_eq!(dpvo_open(image.as_ptr(), image.len(), 0, 0, arena.ptr(), size, null_mut()), DpvoStatus::NullPointer);
        assert_eq!(dpvo_open(null(), 0, 0, 0, arena.ptr(), size, &mut p), DpvoStatus::NullPointer);
    }
}

#[test]
fn bad_calls_on_a_pipeline_are_refused_and_change_nothing() {
    let image = image();
    let (_arena, p) = open(&image, (0, 0));
    let f = common::frame(64, 32, 1);
    let mut d = vec![0f32; 64 * 32];
    let mut pose = DpvoPose { frame: 77, estimated: false, camera_to_world: [0.0; 12] };
    let mut has = true;
    // SAFETY: an open pipeline (then a closed one), live buffers; the
    // deliberately bad arguments are nulls and short lengths.
    unsafe {
        assert_eq!(dpvo_depth(p, d.as_mut_ptr(), d.len()), DpvoStatus::NoDepth);
        assert_eq!(dpvo_push_frame(p, f.as_ptr(), f.len(), 63, 32, DPVO_PIXEL_RGB8), DpvoStatus::BadFrameSize);
        assert_eq!(dpvo_push_frame(p, f.as_ptr(), f.len() - 1, 64, 32, DPVO_PIXEL_RGB8), DpvoStatus::BadFrameLength);
        assert_eq!(dpvo_push_frame(p, f.as_ptr(), f.len(), 64, 32, DPVO_PIXEL_GRAY8), DpvoStatus::BadFrameLength);
        assert_eq!(dpvo_push_frame(p, f.as_ptr(), f.len(), 64, 32, 7), DpvoStatus::BadPixelFormat);
        assert_eq!(dpvo_push_frame(p, null(), f.len(), 64, 32, DPVO_PIXEL_RGB8), DpvoStatus::NullPointer);
        assert_eq!(dpvo_push_frame(null_mut(), f.as_ptr(), f.len(), 64, 32, DPVO_PIXEL_RGB8), DpvoStatus::NullPointer);
        // None of those took a frame: the first real push is frame 0.
        assert_eq!(dpvo_push_frame(p, f.as_ptr(), f.len(), 64, 32, DPVO_PIXEL_RGB8), DpvoStatus::Ok);
        assert_eq!(dpvo_depth(p, d.as_mut_ptr(), d.len() - 1), DpvoStatus::BufferTooSmall);
        assert_eq!(dpvo_depth(p, null_mut(), d.len()), DpvoStatus::NullPointer);
        let mut misaligned = vec![0u16; 64 * 32 + 1];
        let odd = misaligned.as_mut_ptr().cast::<u8>().add(1).cast::<u16>();
        assert_eq!(dpvo_depth_u16(p, odd, 64 * 32), DpvoStatus::BufferMisaligned);
        let mut png = vec![0u8; 10];
        let mut written = 0;
        assert_eq!(dpvo_depth_png(p, png.as_mut_ptr(), png.len(), &mut written), DpvoStatus::BufferTooSmall);
        assert_eq!(written, 0);
        // Frame 0's pose is final and unread: the next push and the finish wait for it.
        assert_eq!(dpvo_push_frame(p, f.as_ptr(), f.len(), 64, 32, DPVO_PIXEL_RGB8), DpvoStatus::PosesUnread);
        assert_eq!(dpvo_push_missing(p), DpvoStatus::PosesUnread);
        assert_eq!(dpvo_finish(p), DpvoStatus::PosesUnread);
        assert_eq!(dpvo_next_pose(p, null_mut(), &mut has), DpvoStatus::NullPointer);
        assert_eq!(dpvo_next_pose(p, &mut pose, &mut has), DpvoStatus::Ok);
        assert!(has && pose.frame == 0 && pose.estimated);
        assert_eq!(dpvo_next_pose(p, &mut pose, &mut has), DpvoStatus::Ok);
        assert!(!has && pose.frame == 0, "no pose waiting, and *pose untouched");
        assert_eq!(dpvo_push_missing(p), DpvoStatus::Ok);
        assert_eq!(dpvo_depth(p, d.as_mut_ptr(), d.len()), DpvoStatus::NoDepth);
        assert_eq!(poses(p).iter().map(|q| (q.frame, q.estimated)).collect::<Vec<_>>(), [(1, false)]);
        assert_eq!(dpvo_finish(p), DpvoStatus::Ok);
        assert!(poses(p).is_empty());
        assert_eq!(dpvo_push_frame(p, f.as_ptr(), f.len(), 64, 32, DPVO_PIXEL_RGB8), DpvoStatus::Finished);
        assert_eq!(dpvo_finish(p), DpvoStatus::Finished);
        dpvo_close(p);
        assert_eq!(dpvo_push_missing(p), DpvoStatus::BadHandle);
        dpvo_close(p);
        dpvo_close(null_mut());
    }
}

#[test]
fn every_status_has_its_own_message() {
    let messages: Vec<String> = DpvoStatus::all()
        .iter()
        .enumerate()
        .map(|(i, &s)| {
            assert_eq!(s as i32, i as i32, "codes are 0, 1, 2, … in order");
            // SAFETY: the function returns a static NUL-terminated string.
            unsafe { CStr::from_ptr(dpvo_status_message(s as i32)) }.to_str().unwrap().to_owned()
        })
        .collect();
    let mut unique = messages.clone();
    unique.sort();
    unique.dedup();
    assert_eq!(unique.len(), messages.len(), "{messages:?}");
    // SAFETY: as above.
    let unknown = unsafe { CStr::from_ptr(dpvo_status_message(-1)) };
    assert_eq!(unknown.to_str().unwrap(), "unknown status");
}
