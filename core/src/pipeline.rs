//! The visual-odometry pipeline: frames in, depth maps and camera-to-world
//! poses out — the one implementation that both the host (`dpvo run`) and the
//! device (`dpvo-fw`) call, so that their outputs are bit-identical by
//! construction (docs/design.md §5).
//!
//! A [`VoPipeline`] owns a [`DepthNet`], a [`PoseNet`], an [`Odometry`]
//! window and a store for the last three good frames, all carved out of **one**
//! caller-provided arena ([`VoPipeline::arena_layout`] says how big). It never
//! allocates and, after [`VoPipeline::new`], fails only on caller buffers of
//! the wrong length.
//!
//! # Which snippet gives which pose
//!
//! Frames are numbered `0, 1, 2, …` in the order they are pushed; a frame is
//! either *good* (its RGB bytes are pushed) or *missing* (`None`: dropped,
//! corrupt, late). Let `g0 < g1 < g2 < …` be the good frames. PoseNet's
//! motions are `T_{target→source}` (see [`Motion`]); with camera-to-world
//! poses `P`, the relative motion of a frame against the one before it is
//! `M = P_before⁻¹ · P_frame` and `P_frame = P_before · M` (see
//! [`Odometry`]).
//!
//! - **World** is the camera of the first good frame `g0`: `P_g0 = I`
//!   (estimated). Missing frames before `g0` get `I` with `estimated = false`.
//! - **`g1`** is known when `g2` arrives: the first snippet `(g0, g1, g2)`
//!   (target `g1`) gives `P_g1 = P_g0 · T_{g1→g0}` from its `prev` motion
//!   ([`Source::Prev`]) and `P_g2 = P_g1 · T_{g1→g2}⁻¹` from its `next`
//!   motion ([`Source::Next`]).
//! - **Every later good frame `gn`** (n ≥ 3) uses the snippet of the last
//!   three good frames `(g(n−2), g(n−1), gn)`, target `g(n−1)`, and its `next`
//!   motion: `P_gn = P_g(n−1) · T_{g(n−1)→gn}⁻¹`. So after a gap the snippet
//!   simply spans it: the window "continues from the last good frames".
//! - **A missing frame** gets the pose of the last good frame before it, with
//!   `estimated = false`. So does a good frame whose motion came out
//!   non-finite ([`Odometry::advance_by_net`] holds the pose); its image still
//!   enters the snippet window.
//!
//! With the image's mirror-average flag ([`VoPipeline::mirror_average`])
//! each snippet's motions are the mean of PoseNet on it and on its mirror
//! image; with its refine flag ([`VoPipeline::photometric_refine`]) each
//! `next` motion is then refined by photometric alignment. The scheme above
//! is the same.
//!
//! # When poses come out
//!
//! Every pushed frame gets exactly one pose, in frame order, either from the
//! [`VoPipeline::push_frame`] call that pushed it or from a later one — or,
//! for the frames still pending at the end, from [`VoPipeline::finish`].
//! Only `g1` and the missing frames between `g1` and `g2` ever wait (their
//! pose needs `g2`); every other frame's pose comes out of its own push. Each
//! call hands back a [`PoseRuns`]: the newly final poses, oldest first. If the
//! sequence ends before `g2`, [`VoPipeline::finish`] gives `g1` and the frames
//! after it `P_g0` with `estimated = false`.
//!
//! A caller writing a KITTI pose file therefore writes every pose that
//! `push_frame` and then `finish` return, in order, one line each, as
//! [`KittiLine`] formats it; depth maps are quantised with [`depth_to_u16`].
//!
//! # Arena
//!
//! One byte arena, start aligned to 2 bytes (one byte is skipped otherwise),
//! split as `[DepthNet arena | PoseNet arena | frame store | alignment]`, each
//! part a multiple of 64 bytes: see [`ArenaLayout`]. The frame store holds
//! three RGB frames at network resolution; the pipeline copies each good frame
//! into it, so the caller's frame buffer is free again as soon as `push_frame`
//! returns (a camera's DMA buffer, say). The alignment part (the photometric
//! refinement's f32 pyramids) is empty unless the image's refine flag is set.

use nalgebra::Isometry3;

use crate::error::{Error, Result};
use crate::flash_image::FlashImage;
use crate::kernels::Backend;
use crate::nets::depth_net::DepthNet;
use crate::nets::frame::{mirror_rgb_rows, Frame};
use crate::nets::parallel::Parallelism;
use crate::nets::pose_net::{Motion, PoseNet, PoseOutput};
use crate::pose::odometry::{FramePose, Odometry, Source};
use crate::pose::photometric_align::{AlignConfig, AlignReport, PhotometricAlign};
use crate::pose::se3::isometry_from_motion;
use crate::spec::NetSpec;

pub use crate::output_format::{depth_to_u16, quantise_depth, CExp, KittiLine};

/// Poses the pipeline's [`Odometry`] keeps in its window.
pub const ODOMETRY_WINDOW: usize = 4;

/// Frames in the frame store (one PoseNet snippet).
pub const STORE_FRAMES: usize = 3;

/// Arena parts are placed at multiples of this many bytes.
pub const ARENA_PART_ALIGN: usize = 64;

fn round_up(n: usize) -> usize {
    n.div_ceil(ARENA_PART_ALIGN) * ARENA_PART_ALIGN
}

/// How [`VoPipeline`] splits its one arena, bytes. Parts are laid out in this
/// order, each starting at a multiple of [`ARENA_PART_ALIGN`] from the
/// arena's 2-byte-aligned start.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ArenaLayout {
    /// DepthNet's arena (from the image header, rounded up).
    pub depth: usize,
    /// PoseNet's arena (from the image header, rounded up).
    pub pose: usize,
    /// The frame store: [`STORE_FRAMES`] RGB frames at network resolution (rounded up).
    pub frames: usize,
    /// The photometric alignment's scratch ([`PhotometricAlign::scratch_bytes`],
    /// rounded up); 0 unless the image's refine flag is set.
    pub align: usize,
}

impl ArenaLayout {
    /// The layout for `image`.
    pub fn of(image: &FlashImage<'_>) -> ArenaLayout {
        let spec = image.spec();
        let frame = 3 * spec.width as usize * spec.height as usize;
        ArenaLayout {
            depth: round_up(DepthNet::arena_bytes(image)),
            pose: round_up(PoseNet::arena_bytes(image)),
            frames: round_up(STORE_FRAMES * frame),
            align: if image.pose_photometric_refine() {
                round_up(PhotometricAlign::scratch_bytes(spec.width as usize, spec.height as usize))
            } else {
                0
            },
        }
    }

    /// Total bytes the pipeline uses (an arena starting at an odd address
    /// needs one more).
    pub fn total(&self) -> usize {
        self.depth + self.pose + self.frames + self.align
    }
}

/// Stages of one [`VoPipeline::push_frame`], reported to its observer as each ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Frame copied into the store and DepthNet run (nothing for a missing frame).
    Depth,
    /// PoseNet on the current snippet (nothing when it did not run).
    Pose,
    /// The photometric refinement (with the image's refine flag), pose
    /// integration and the bookkeeping of which poses are final.
    Integration,
}

/// One run of consecutive frames sharing one pose and flag.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Run {
    first: u32,
    count: u32,
    pose: Isometry3<f64>,
    estimated: bool,
}

/// The poses that became final in one call, oldest first: an iterator of
/// [`FramePose`] (frame index, camera-to-world pose, `estimated`), held in a
/// few runs so that it needs no heap however many frames it covers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseRuns {
    runs: [Run; 3],
    n: u8,
    /// Index into `runs` of the run being iterated.
    at: u8,
    /// Frames of that run already yielded.
    done: u32,
}

impl PoseRuns {
    fn empty() -> PoseRuns {
        let r = Run { first: 0, count: 0, pose: Isometry3::identity(), estimated: false };
        PoseRuns { runs: [r; 3], n: 0, at: 0, done: 0 }
    }

    fn push(&mut self, first: u32, count: u32, pose: Isometry3<f64>, estimated: bool) {
        if count > 0 && (self.n as usize) < self.runs.len() {
            self.runs[self.n as usize] = Run { first, count, pose, estimated };
            self.n += 1;
        }
    }

    /// Poses still to be yielded.
    pub fn remaining(&self) -> usize {
        let all: u64 = self.runs[self.at as usize..self.n as usize].iter().map(|r| r.count as u64).sum();
        (all - self.done as u64) as usize
    }
}

impl Iterator for PoseRuns {
    type Item = FramePose;

    fn next(&mut self) -> Option<FramePose> {
        while (self.at as usize) < self.n as usize {
            let r = &self.runs[self.at as usize];
            if self.done < r.count {
                let p = FramePose { frame: r.first + self.done, pose: r.pose, estimated: r.estimated };
                self.done += 1;
                return Some(p);
            }
            self.at += 1;
            self.done = 0;
        }
        None
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        let n = self.remaining();
        (n, Some(n))
    }
}

impl ExactSizeIterator for PoseRuns {}

/// What one [`VoPipeline::push_frame`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameResult {
    /// Index of the pushed frame.
    pub frame: u32,
    /// Whether `depth_out` now holds this frame's depth (false for a missing frame).
    pub depth_written: bool,
    /// Whether PoseNet ran (from the third good frame on).
    pub pose_ran: bool,
    /// Poses that became final with this push, oldest first (zero, one, or —
    /// when `g2` arrives — `g1`'s, the held poses of the frames missing
    /// between `g1` and `g2`, and `g2`'s).
    pub poses: PoseRuns,
}

/// The snippet `[prev, target, next]` from the store's `slots` (oldest first).
fn snippet(store: &[u8], slots: [u8; STORE_FRAMES], frame_bytes: usize) -> [Frame<'_>; 3] {
    slots.map(|s| {
        let s = s as usize;
        Frame::Rgb(&store[s * frame_bytes..(s + 1) * frame_bytes])
    })
}

/// The VO pipeline: see the [module docs](self) for which snippet gives which
/// pose and when poses come out.
#[derive(Debug)]
pub struct VoPipeline<'a> {
    depth: DepthNet<'a>,
    pose: PoseNet<'a>,
    odometry: Odometry<ODOMETRY_WINDOW>,
    store: &'a mut [u8],
    frame_bytes: usize,
    spec: NetSpec,
    layout: ArenaLayout,
    /// Index of the next frame to be pushed.
    next: u32,
    /// Good frames seen so far.
    good: u32,
    /// Frames `[0, finalized)` have their final pose.
    finalized: u32,
    /// Index of `g0`.
    g0: u32,
    /// The store slots of the last good frames, oldest first (`slots[..min(good, 3)]`).
    slots: [u8; STORE_FRAMES],
    /// The image's mirror-average flag (see [`VoPipeline::mirror_average`]).
    mirror_average: bool,
    /// The alignment, when the image's refine flag is set.
    align: Option<PhotometricAlign<'a>>,
    /// What the alignment did on the last motion it saw.
    last_align: Option<AlignReport>,
}

impl<'a> VoPipeline<'a> {
    /// How the pipeline for `image` splits its arena; `.total()` is the arena size.
    pub fn arena_layout(image: &FlashImage<'a>) -> ArenaLayout {
        ArenaLayout::of(image)
    }

    /// Binds both nets of `image`, the odometry and the frame store to `arena`
    /// (at least [`ArenaLayout::total`] bytes after aligning its start to 2).
    /// Fails with [`Error::ArenaTooSmall`] (needed, got) otherwise, or with the
    /// nets' own errors.
    pub fn new(image: &FlashImage<'a>, arena: &'a mut [u8]) -> Result<VoPipeline<'a>> {
        let layout = ArenaLayout::of(image);
        let skip = arena.as_ptr().align_offset(2).min(arena.len());
        let arena = &mut arena[skip..];
        if arena.len() < layout.total() {
            return Err(Error::ArenaTooSmall { needed: layout.total(), got: arena.len() });
        }
        let (depth_arena, rest) = arena.split_at_mut(layout.depth);
        let (pose_arena, rest) = rest.split_at_mut(layout.pose);
        let (store, rest) = rest.split_at_mut(layout.frames);
        let spec = *image.spec();
        let (width, height) = (spec.width as usize, spec.height as usize);
        let frame_bytes = 3 * width * height;
        let align = if image.pose_photometric_refine() {
            Some(PhotometricAlign::new(image.intrinsics(), width, height, &mut rest[..layout.align])?)
        } else {
            None
        };
        Ok(VoPipeline {
            depth: DepthNet::new(image, depth_arena)?,
            pose: PoseNet::new(image, pose_arena)?,
            odometry: Odometry::new(),
            store,
            frame_bytes,
            spec,
            layout,
            next: 0,
            good: 0,
            finalized: 0,
            g0: 0,
            slots: [0, 1, 2],
            mirror_average: image.pose_mirror_average(),
            align,
            last_align: None,
        })
    }

    /// The network spec (frames are `width × height` RGB, depth `width × height`).
    pub fn spec(&self) -> &NetSpec {
        &self.spec
    }

    /// Bytes of one RGB frame at network resolution.
    pub fn frame_bytes(&self) -> usize {
        self.frame_bytes
    }

    /// Elements of one depth map.
    pub fn depth_len(&self) -> usize {
        self.spec.width as usize * self.spec.height as usize
    }

    /// The arena split in use.
    pub fn layout(&self) -> ArenaLayout {
        self.layout
    }

    /// Chooses both nets' kernels (default [`Backend::fastest`]; every
    /// backend gives the same bits).
    pub fn set_kernels(&mut self, kernels: &'static Backend) {
        self.depth.set_kernels(kernels);
        self.pose.set_kernels(kernels);
    }

    /// Splits both nets' convolutions across cores (default: serial;
    /// bit-identical for any [`Parallelism`]).
    pub fn set_parallelism(&mut self, parallelism: Parallelism) {
        self.depth.set_parallelism(parallelism);
        self.pose.set_parallelism(parallelism);
    }

    /// Whether PoseNet runs twice per snippet, on the frames and on their
    /// left-right mirror image, and the pipeline takes the mean of the first
    /// motion and the second one mirrored back ([`Motion::mirrored`]): the
    /// image's [`FlashImage::pose_mirror_average`] flag. Yaw, roll and sideways
    /// translation then change sign exactly with the scene, so a
    /// mirror-symmetric snippet gives exactly zero yaw, roll and sideways
    /// motion, whatever bias the weights carry. PoseNet's time doubles; the
    /// frame store is mirrored in place and back, so no memory is added.
    pub fn mirror_average(&self) -> bool {
        self.mirror_average
    }

    /// Whether each frame-to-frame motion is refined by direct photometric
    /// alignment ([`crate::pose::photometric_align`]): the image's
    /// [`FlashImage::pose_photometric_refine`] flag. The motion of every frame
    /// from `g2` on, `T_{g(n−1)→gn}`, is aligned on `gn`'s depth (just computed)
    /// and the two frames' RGB in the store, after mirror-averaging; `g1`'s
    /// motion (from the first snippet's `prev`) is not, because `g1`'s depth is
    /// no longer held when `g2` arrives.
    pub fn photometric_refine(&self) -> bool {
        self.align.is_some()
    }

    /// What the alignment did in the last [`VoPipeline::push_frame`] (`None`
    /// when it did not run in that call, or without the refine flag).
    pub fn last_alignment(&self) -> Option<&AlignReport> {
        self.last_align.as_ref()
    }

    /// Changes the alignment's settings (no effect without the refine flag).
    /// For experiments only: the flag means [`AlignConfig::DEFAULT`], and a
    /// device running the same image uses that.
    pub fn set_align_config(&mut self, config: AlignConfig) {
        if let Some(a) = self.align.as_mut() {
            a.set_config(config);
        }
    }

    /// Frames pushed so far.
    pub fn frames_pushed(&self) -> u32 {
        self.next
    }

    /// Frames whose pose is still pending (at most the frames from `g1` on, before `g2`).
    pub fn pending(&self) -> u32 {
        self.next - self.finalized
    }

    /// The integrator (its current pose is the last final one).
    pub fn odometry(&self) -> &Odometry<ODOMETRY_WINDOW> {
        &self.odometry
    }

    /// The DepthNet (program, plan).
    pub fn depth_net(&self) -> &DepthNet<'a> {
        &self.depth
    }

    /// The PoseNet (program, plan).
    pub fn pose_net(&self) -> &PoseNet<'a> {
        &self.pose
    }

    /// [`VoPipeline::push_frame_observed`] without an observer.
    pub fn push_frame(&mut self, frame: Option<&[u8]>, depth_out: &mut [f32]) -> Result<FrameResult> {
        self.push_frame_observed(frame, depth_out, |_| {})
    }

    /// Pushes the next frame: interleaved RGB at network resolution
    /// ([`VoPipeline::frame_bytes`]), or `None` for a missing one. For a good
    /// frame its depth is written into `depth_out` ([`VoPipeline::depth_len`],
    /// row-major, network units); for a missing one `depth_out` is left as it
    /// was. `mark(stage)` is called as each [`Stage`] ends (all three, in
    /// order, every call), for timing. Fails only with [`Error::BadLength`] on
    /// a frame or `depth_out` of the wrong length, before changing anything.
    pub fn push_frame_observed<F>(&mut self, frame: Option<&[u8]>, depth_out: &mut [f32], mut mark: F) -> Result<FrameResult>
    where
        F: FnMut(Stage),
    {
        if depth_out.len() != self.depth_len() {
            return Err(Error::BadLength("depth output"));
        }
        if frame.is_some_and(|f| f.len() != self.frame_bytes) {
            return Err(Error::BadLength("RGB frame"));
        }
        let k = self.next;
        self.last_align = None;
        let mut out = FrameResult { frame: k, depth_written: false, pose_ran: false, poses: PoseRuns::empty() };
        let Some(px) = frame else {
            mark(Stage::Depth);
            mark(Stage::Pose);
            self.next += 1;
            self.missing(k, &mut out.poses);
            mark(Stage::Integration);
            return Ok(out);
        };

        // Store: overwrite the oldest slot (the frame before the snippet).
        let n = (self.good as usize).min(STORE_FRAMES);
        let slot = if n < STORE_FRAMES { self.slots[n] } else { self.slots[0] } as usize;
        let fb = self.frame_bytes;
        self.store[slot * fb..(slot + 1) * fb].copy_from_slice(px);
        self.depth.run(Frame::Rgb(&self.store[slot * fb..(slot + 1) * fb]), depth_out)?;
        out.depth_written = true;
        if n == STORE_FRAMES {
            // The overwritten oldest slot now holds the newest frame.
            self.slots.rotate_left(1);
        }
        mark(Stage::Depth);

        let motion = if self.good >= 2 {
            out.pose_ran = true;
            Some(self.run_pose()?)
        } else {
            None
        };
        mark(Stage::Pose);

        self.next += 1;
        self.good += 1;
        match (self.good, motion) {
            (1, _) => {
                // g0: the world frame.
                self.g0 = k;
                if k > 0 {
                    self.odometry.advance(Some(Isometry3::identity()));
                }
                let p = self.odometry.current();
                out.poses.push(k, 1, p.pose, true);
                self.finalized = k + 1;
            }
            (2, _) => {
                // g1: pending until g2 (finalized stays at k).
            }
            (3, Some(m)) => {
                // g2: the first snippet (g0, g1, g2) gives g1 (prev) and g2 (next).
                let g1 = self.finalized;
                let p1 = *self.odometry.advance_by_net(Some(&m.prev), Source::Prev);
                out.poses.push(g1, 1, p1.pose, p1.estimated);
                let held = k - g1 - 1;
                for _ in 0..held {
                    self.odometry.advance(None);
                }
                out.poses.push(g1 + 1, held, p1.pose, false);
                self.advance_next(k, &m.next, depth_out, &mut out.poses)?;
            }
            (_, Some(m)) => self.advance_next(k, &m.next, depth_out, &mut out.poses)?,
            (_, None) => {
                // Unreachable: PoseNet runs from the third good frame on.
                self.odometry.advance(None);
                out.poses.push(k, 1, self.odometry.current().pose, false);
                self.finalized = k + 1;
            }
        }
        mark(Stage::Integration);
        Ok(out)
    }

    /// PoseNet on the snippet in the store, averaged with its mirror-image
    /// run when [`VoPipeline::mirror_average`] is on. The store is
    /// restored bit for bit before this returns, also on error.
    fn run_pose(&mut self) -> Result<PoseOutput> {
        let plain = self.pose.run(snippet(self.store, self.slots, self.frame_bytes), None)?;
        if !self.mirror_average {
            return Ok(plain);
        }
        let width = self.spec.width as usize;
        mirror_rgb_rows(&mut self.store[..STORE_FRAMES * self.frame_bytes], width);
        let mirrored = self.pose.run(snippet(self.store, self.slots, self.frame_bytes), None);
        mirror_rgb_rows(&mut self.store[..STORE_FRAMES * self.frame_bytes], width);
        let back = mirrored?.mirrored();
        Ok(PoseOutput { prev: plain.prev.mean(&back.prev), next: plain.next.mean(&back.next) })
    }

    /// Frame `k` (= `gn`, depth in `depth`) from the snippet's `next` motion,
    /// refined first when [`VoPipeline::photometric_refine`] is on.
    fn advance_next(&mut self, k: u32, next: &Motion, depth: &[f32], poses: &mut PoseRuns) -> Result<()> {
        let p = match self.align.as_mut().filter(|_| next.is_finite()) {
            Some(align) => {
                let fb = self.frame_bytes;
                let frame = |slot: u8| &self.store[slot as usize * fb..(slot as usize + 1) * fb];
                // M = T_{g(n−1)→gn}⁻¹ maps gn's camera into g(n−1)'s, the reference.
                let net = isometry_from_motion(next).inverse();
                let (m, report) = align.refine(frame(self.slots[1]), frame(self.slots[2]), depth, &net)?;
                self.last_align = Some(report);
                *self.odometry.advance(Some(m))
            }
            None => *self.odometry.advance_by_net(Some(next), Source::Next),
        };
        poses.push(k, 1, p.pose, p.estimated);
        self.finalized = k + 1;
        Ok(())
    }

    /// Frame `k` is missing.
    fn missing(&mut self, k: u32, poses: &mut PoseRuns) {
        if self.good == 2 {
            // Between g1 and g2: its held pose (g1's) is not known yet.
            return;
        }
        if k > 0 {
            self.odometry.advance(None);
        }
        // Before g0: the identity; otherwise the last good pose, held.
        poses.push(k, 1, self.odometry.current().pose, false);
        self.finalized = k + 1;
    }

    /// Ends the sequence and returns the poses still pending: when it ended
    /// before `g2`, `g1` and the frames after it get `P_g0` (the identity)
    /// with `estimated = false`. After this every pushed frame has had
    /// exactly one pose.
    pub fn finish(mut self) -> PoseRuns {
        let mut poses = PoseRuns::empty();
        let first = self.finalized;
        let count = self.next - first;
        for _ in 0..count {
            self.odometry.advance(None);
        }
        poses.push(first, count, self.odometry.current().pose, false);
        poses
    }

    /// Index of the first good frame (the world frame), if any was pushed.
    pub fn world_frame(&self) -> Option<u32> {
        (self.good > 0).then_some(self.g0)
    }
}
