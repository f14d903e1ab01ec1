//! What a `dpvo_pipeline *` points at, and how it and its buffers are carved
//! out of the caller's one arena.
//!
//! Arena, from its `DPVO_ARENA_ALIGN`-aligned start, each part starting at a
//! multiple of `DPVO_ARENA_ALIGN`:
//! `[handle | depth f32 | depth u16 | network frame | camera RGB | resize scratch | VoPipeline arena]`.
//! The camera parts are empty when no camera size is given; "camera RGB" is
//! where a gray frame at camera size becomes RGB before the resize.

use core::mem::size_of;

use dpvo_core::pipeline::{FrameResult, PoseRuns, VoPipeline};
use dpvo_core::resize::{checked_rgb_len, checked_scratch_len, rgb_len};
use dpvo_core::FlashImage;

use crate::status::DpvoStatus;
use crate::DPVO_ARENA_ALIGN as ARENA_ALIGN;

/// Written into an open pipeline's handle and cleared by `dpvo_close`, so
/// that a closed or foreign pointer is refused rather than used.
const OPEN: u64 = 0x4450_564f_5049_5045; // "DPVOPIPE"

fn round_up(n: usize) -> Option<usize> {
    Some(n.checked_add(ARENA_ALIGN - 1)? / ARENA_ALIGN * ARENA_ALIGN)
}

/// Bytes of each part of the arena, each rounded up to `DPVO_ARENA_ALIGN`.
#[derive(Debug, Clone, Copy)]
pub struct HandleLayout {
    handle: usize,
    depth: usize,
    depth_u16: usize,
    frame: usize,
    camera_rgb: usize,
    scratch: usize,
    pipeline: usize,
    /// Elements of one depth map (network width × height).
    depth_len: usize,
    /// Bytes of a camera-size RGB frame (0 without a camera size).
    camera_rgb_len: usize,
    /// f32 values of the resize scratch (0 without a camera size).
    scratch_len: usize,
}

impl HandleLayout {
    /// The layout for `image` taking frames at network size and, when
    /// `camera` is given, at that size too. [`DpvoStatus::BadCameraSize`] for
    /// a zero or overflowing camera size.
    pub fn of(image: &FlashImage<'_>, camera: Option<(usize, usize)>) -> Result<HandleLayout, DpvoStatus> {
        let spec = image.spec();
        let (w, h) = (spec.width as usize, spec.height as usize);
        let depth_len = w * h;
        let bad = DpvoStatus::BadCameraSize;
        let (camera_rgb_len, scratch_len) = match camera {
            None => (0, 0),
            Some((cw, ch)) if cw == 0 || ch == 0 => return Err(bad),
            Some((cw, ch)) => (checked_rgb_len(cw, ch).ok_or(bad)?, checked_scratch_len(ch, w).ok_or(bad)?),
        };
        Ok(HandleLayout {
            handle: round_up(size_of::<DpvoPipeline>()).ok_or(bad)?,
            depth: round_up(depth_len * size_of::<f32>()).ok_or(bad)?,
            depth_u16: round_up(depth_len * size_of::<u16>()).ok_or(bad)?,
            frame: round_up(rgb_len(w, h)).ok_or(bad)?,
            camera_rgb: round_up(camera_rgb_len).ok_or(bad)?,
            scratch: round_up(scratch_len.checked_mul(size_of::<f32>()).ok_or(bad)?).ok_or(bad)?,
            pipeline: round_up(VoPipeline::arena_layout(image).total()).ok_or(bad)?,
            depth_len,
            camera_rgb_len,
            scratch_len,
        })
    }

    /// The whole arena, bytes.
    pub fn total(&self) -> Result<usize, DpvoStatus> {
        [self.depth, self.depth_u16, self.frame, self.camera_rgb, self.scratch, self.pipeline]
            .iter()
            .try_fold(self.handle, |sum, &part| sum.checked_add(part))
            .ok_or(DpvoStatus::BadCameraSize)
    }
}

/// An open pipeline: the core's [`VoPipeline`] and the buffers the C
/// interface needs around it, all in the caller's arena. C sees it as the
/// opaque `dpvo_pipeline`.
#[derive(Debug)]
pub struct DpvoPipeline {
    open: u64,
    /// `None` once `dpvo_finish` has run.
    pipeline: Option<VoPipeline<'static>>,
    /// Network width and height.
    net: (usize, usize),
    camera: Option<(usize, usize)>,
    depth: &'static mut [f32],
    depth_u16: &'static mut [u16],
    /// Whether `depth` holds the last pushed frame's map.
    depth_valid: bool,
    frame: &'static mut [u8],
    camera_rgb: &'static mut [u8],
    scratch: &'static mut [f32],
    /// Poses of the last push (or of the finish) not yet read.
    poses: Option<PoseRuns>,
}

/// The first `len` bytes of `bytes` (one part of the arena), and the rest.
fn take(bytes: &'static mut [u8], len: usize) -> (&'static mut [u8], &'static mut [u8]) {
    bytes.split_at_mut(len)
}

/// The first `n` values of `T` in `bytes`, a part of the arena (its start
/// aligned to `DPVO_ARENA_ALIGN`, its length rounded up from `n` values).
fn values<T: bytemuck::Pod>(bytes: &'static mut [u8], n: usize) -> Result<&'static mut [T], DpvoStatus> {
    let bytes = bytes.get_mut(..n * size_of::<T>()).ok_or(DpvoStatus::Internal)?;
    bytemuck::try_cast_slice_mut(bytes).map_err(|_| DpvoStatus::Internal)
}

impl DpvoPipeline {
    /// Carves `arena` (aligned to `DPVO_ARENA_ALIGN`, at least
    /// `layout.total()` bytes) for `image` and returns the handle's value
    /// and the handle's own bytes (the first part), where the caller moves
    /// it.
    pub fn carve(
        image: &FlashImage<'static>,
        layout: &HandleLayout,
        camera: Option<(usize, usize)>,
        arena: &'static mut [u8],
    ) -> Result<(DpvoPipeline, &'static mut [u8]), DpvoStatus> {
        let (handle, rest) = take(arena, layout.handle);
        let (depth, rest) = take(rest, layout.depth);
        let (depth_u16, rest) = take(rest, layout.depth_u16);
        let (frame, rest) = take(rest, layout.frame);
        let (camera_rgb, rest) = take(rest, layout.camera_rgb);
        let (scratch, rest) = take(rest, layout.scratch);
        let spec = image.spec();
        let net = (spec.width as usize, spec.height as usize);
        let pipeline = VoPipeline::new(image, rest).map_err(DpvoStatus::from)?;
        let value = DpvoPipeline {
            open: OPEN,
            pipeline: Some(pipeline),
            net,
            camera,
            depth: values(depth, layout.depth_len)?,
            depth_u16: values(depth_u16, layout.depth_len)?,
            depth_valid: false,
            frame: &mut frame[..rgb_len(net.0, net.1)],
            camera_rgb: &mut camera_rgb[..layout.camera_rgb_len],
            scratch: values(scratch, layout.scratch_len)?,
            poses: None,
        };
        Ok((value, handle))
    }

    /// Whether this is an open pipeline.
    pub fn is_open(&self) -> bool {
        self.open == OPEN
    }

    /// Marks the handle closed.
    pub fn close(&mut self) {
        self.open = 0;
        self.pipeline = None;
    }

    /// Network width and height.
    pub fn network_size(&self) -> (usize, usize) {
        self.net
    }

    /// Elements of one depth map.
    pub fn depth_len(&self) -> usize {
        self.depth.len()
    }

    fn ready_for_input(&self) -> Result<(), DpvoStatus> {
        if self.poses.is_some_and(|p| p.remaining() > 0) {
            return Err(DpvoStatus::PosesUnread);
        }
        if self.pipeline.is_none() {
            return Err(DpvoStatus::Finished);
        }
        Ok(())
    }

    /// Pushes one frame of `width × height` pixels, 3 bytes (RGB) or 1 (gray)
    /// each, at network size or at the camera size, resized as `dpvo run`
    /// resizes (gray becomes RGB first, as `dpvo run`'s decoder does).
    pub fn push(&mut self, pixels: &[u8], width: usize, height: usize, channels: usize) -> Result<(), DpvoStatus> {
        self.ready_for_input()?;
        let size = (width, height);
        let at_camera = Some(size) == self.camera && size != self.net;
        if size != self.net && !at_camera {
            return Err(DpvoStatus::BadFrameSize);
        }
        if width.checked_mul(height).and_then(|n| n.checked_mul(channels)) != Some(pixels.len()) {
            return Err(DpvoStatus::BadFrameLength);
        }
        let (nw, nh) = self.net;
        match (channels, at_camera) {
            (3, false) => {}
            (1, false) => gray_to_rgb(pixels, self.frame),
            (3, true) => dpvo_core::resize::resize_rgb8(pixels, width, height, self.frame, nw, nh, self.scratch)?,
            _ => {
                gray_to_rgb(pixels, self.camera_rgb);
                dpvo_core::resize::resize_rgb8(self.camera_rgb, width, height, self.frame, nw, nh, self.scratch)?;
            }
        }
        let rgb: &[u8] = if channels == 3 && !at_camera { pixels } else { self.frame };
        let r = self.pipeline.as_mut().ok_or(DpvoStatus::Finished)?.push_frame(Some(rgb), self.depth)?;
        self.record(r);
        Ok(())
    }

    /// Pushes a missing frame (dropped, corrupt, late): it gets the last good pose.
    pub fn push_missing(&mut self) -> Result<(), DpvoStatus> {
        self.ready_for_input()?;
        let r = self.pipeline.as_mut().ok_or(DpvoStatus::Finished)?.push_frame(None, self.depth)?;
        self.record(r);
        Ok(())
    }

    /// What a push left: whether `depth` holds its map, and its poses.
    fn record(&mut self, r: FrameResult) {
        self.depth_valid = r.depth_written;
        self.poses = Some(r.poses);
    }

    /// Ends the sequence: the poses still pending become readable; no frame
    /// is taken after.
    pub fn finish(&mut self) -> Result<(), DpvoStatus> {
        self.ready_for_input()?;
        let pipeline = self.pipeline.take().ok_or(DpvoStatus::Finished)?;
        self.poses = Some(pipeline.finish());
        self.depth_valid = false;
        Ok(())
    }

    /// The next pose not yet read, oldest first.
    pub fn next_pose(&mut self) -> Option<dpvo_core::pose::odometry::FramePose> {
        self.poses.as_mut()?.next()
    }

    /// The last frame's depth map (network units, row-major).
    pub fn depth(&self) -> Result<&[f32], DpvoStatus> {
        if self.depth_valid {
            Ok(self.depth)
        } else {
            Err(DpvoStatus::NoDepth)
        }
    }

    /// The last frame's depth map quantised as the depth PNGs store it.
    pub fn depth_u16(&mut self) -> Result<&[u16], DpvoStatus> {
        if !self.depth_valid {
            return Err(DpvoStatus::NoDepth);
        }
        dpvo_core::pipeline::quantise_depth(self.depth, self.depth_u16)?;
        Ok(self.depth_u16)
    }
}

/// Gray `src` into RGB `dst` (each value three times), as `image`'s
/// `to_rgb8` does for the host's frames.
fn gray_to_rgb(src: &[u8], dst: &mut [u8]) {
    for (px, &g) in dst.chunks_exact_mut(3).zip(src) {
        px.fill(g);
    }
}
