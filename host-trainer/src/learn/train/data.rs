//! Training snippets: frames of KITTI-layout sequences held in memory, a
//! seeded order and augmentation that are pure functions of `(seed, step)`.
//!
//! Sample `k` of the whole run (step `k / B`, slot `k % B`) is snippet
//! `perm_e[k mod N]` of epoch `e = k / N`, where `perm_e` is a Fisher–Yates
//! shuffle from `RandomStream(hash(seed, e))`; its flip and brightness come from
//! `RandomStream(hash(seed, AUG, k))`. No generator state is carried from step to
//! step, so a resumed run (which restores the step counter) sees exactly the
//! batches, in exactly the order, of an uninterrupted one.
//!
//! Augmentation: with probability `flip_prob` all three frames are flipped
//! horizontally and the camera's principal point becomes `cx' = W − cx`
//! (continuous coordinates, [`crate::learn::warp::Camera::flipped`]); the motions the
//! networks predict are then those of the mirrored world, consistent with the
//! mirrored images, so nothing else changes. Brightness multiplies the three
//! network inputs by one factor `U(1 − b, 1 + b)` (clamped to [0, 1]); the
//! losses compare the un-brightened frames, so the photometric terms see the
//! real images. With `rotation_deg > 0` the previous and the next frame are
//! each re-rendered by a random camera rotation (both the loss images and the
//! network inputs; [`super::rotation_aug`]), drawn after the flip and the
//! brightness from the same generator; the batch keeps the unturned sources
//! and the turns ([`Turns`]) for the equivariance term.

use std::path::Path;

use burn::tensor::{Device, Tensor};

use super::rotation_aug::{random_rotation, rotate_view};
use crate::datasets::synth::rng::{hash, unit, RandomStream};
use crate::datasets::{DataError, Sequence};
use crate::learn::warp::{BatchCamera, Camera};

const AUG: u64 = 0xa06;
const ORDER: u64 = 0x0de7;

/// One sequence's frames (RGB8, HWC) and camera.
#[derive(Debug)]
pub struct LoadedSequence {
    /// The reader.
    pub seq: Sequence,
    /// Frames at network resolution, RGB8 HWC.
    pub frames: Vec<Vec<u8>>,
    /// Camera at network resolution (continuous coordinates).
    pub camera: Camera,
}

impl LoadedSequence {
    /// Opens `root/sequences/name` at `(w, h)` and reads every frame.
    pub fn load(root: &Path, name: &str, size: (u32, u32)) -> Result<LoadedSequence, DataError> {
        let seq = Sequence::open(root, name, size)?;
        let frames = (0..seq.len()).map(|i| seq.frame_rgb8(i)).collect::<Result<Vec<_>, _>>()?;
        let camera = Camera::from_index_intrinsics(&seq.intrinsics());
        Ok(LoadedSequence { seq, frames, camera })
    }
}

/// A batch, ready for the networks.
#[derive(Debug, Clone)]
pub struct Batch {
    /// Previous frames in `[0, 1]`, `[B, 3, H, W]` (what the losses compare).
    pub prev: Tensor<4>,
    /// Target frames.
    pub target: Tensor<4>,
    /// Next frames.
    pub next: Tensor<4>,
    /// Brightness-augmented previous frames (network input, before normalisation).
    pub prev_in: Tensor<4>,
    /// Brightness-augmented target frames.
    pub target_in: Tensor<4>,
    /// Brightness-augmented next frames.
    pub next_in: Tensor<4>,
    /// Per-sample cameras (flip applied).
    pub cameras: Vec<Camera>,
    /// The batch cameras as tensors.
    pub cam: BatchCamera,
    /// With rotation augmentation: the unturned sources and the turns.
    pub turns: Option<Turns>,
}

/// What rotation augmentation did to a batch (for
/// [`crate::learn::loss::rotation_equivariance`]): the sources before the turns and
/// the turns.
#[derive(Debug, Clone)]
pub struct Turns {
    /// The previous frames before the turn (loss images), `[B, 3, H, W]` in `[0, 1]`.
    pub prev: Tensor<4>,
    /// The next frames before the turn (loss images).
    pub next: Tensor<4>,
    /// The previous frames before the turn (network input, brightness applied).
    pub prev_in: Tensor<4>,
    /// The next frames before the turn (network input).
    pub next_in: Tensor<4>,
    /// so(3) vector of each previous frame's turn (radians), `[B, 3]`.
    pub prev_turn: Tensor<2>,
    /// so(3) vector of each next frame's turn.
    pub next_turn: Tensor<2>,
}

/// The training set: every snippet of every sequence.
#[derive(Debug)]
pub struct SnippetSet {
    /// Sequences.
    pub sequences: Vec<LoadedSequence>,
    /// `(sequence, [prev, target, next])`.
    pub snippets: Vec<(usize, [usize; 3])>,
    width: usize,
    height: usize,
    seed: u64,
    aug: Augmentation,
    cached_epoch: Option<(u64, Vec<usize>)>,
}

/// What augmentation a [`SnippetSet`] draws for each sample (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Augmentation {
    /// Probability of flipping a snippet horizontally.
    pub flip_prob: f64,
    /// Network-input brightness factor range `U(1 − b, 1 + b)`.
    pub brightness: f64,
    /// Largest yaw (degrees) of the source frames' turns; 0: no turns.
    pub rotation_deg: f64,
    /// Share of the samples whose sources are turned; the others get turns
    /// of 0. Its coin is drawn after the turns (and not at all for a share of
    /// 1), so a share of 1 gives the batches of a set without it.
    pub rotation_share: f64,
}

impl SnippetSet {
    /// The snippets of `sequences` with frame distance `stride`, augmented as `aug` says.
    pub fn new(sequences: Vec<LoadedSequence>, stride: usize, size: (usize, usize), seed: u64, aug: Augmentation) -> SnippetSet {
        let mut snippets = Vec::new();
        for (k, s) in sequences.iter().enumerate() {
            snippets.extend(s.seq.snippets(stride).into_iter().map(|t| (k, t)));
        }
        SnippetSet { sequences, snippets, width: size.0, height: size.1, seed, aug, cached_epoch: None }
    }

    /// Number of snippets.
    pub fn len(&self) -> usize {
        self.snippets.len()
    }

    /// Whether there is no snippet.
    pub fn is_empty(&self) -> bool {
        self.snippets.is_empty()
    }

    fn permutation(&mut self, epoch: u64) -> &[usize] {
        if self.cached_epoch.as_ref().is_none_or(|(e, _)| *e != epoch) {
            let n = self.snippets.len();
            let mut p: Vec<usize> = (0..n).collect();
            let mut rng = RandomStream::new(hash(&[self.seed, ORDER, epoch]));
            for i in (1..n).rev() {
                let j = (rng.next_u64() % (i as u64 + 1)) as usize;
                p.swap(i, j);
            }
            self.cached_epoch = Some((epoch, p));
        }
        &self.cached_epoch.as_ref().expect("just set").1
    }

    /// The snippet index and augmentation of global sample `k`.
    pub fn sample(&mut self, k: u64) -> Sample {
        let n = self.snippets.len() as u64;
        let idx = self.permutation(k / n)[(k % n) as usize];
        let mut rng = RandomStream::new(hash(&[self.seed, AUG, k]));
        let Augmentation { flip_prob, brightness, rotation_deg, rotation_share } = self.aug;
        let flip = unit(rng.next_u64()) < flip_prob;
        let bright = 1.0 + (2.0 * unit(rng.next_u64()) - 1.0) * brightness;
        let rotations = if rotation_deg > 0.0 {
            let turns = [random_rotation(&mut rng, rotation_deg), random_rotation(&mut rng, rotation_deg)];
            let keep = rotation_share >= 1.0 || unit(rng.next_u64()) < rotation_share;
            Some(if keep { turns } else { [[0.0; 3]; 2] })
        } else {
            None
        };
        Sample { snippet: idx, flip, brightness: bright as f32, rotations }
    }

    /// The batch of step `step` (`batch` samples).
    pub fn batch(&mut self, step: u64, batch: usize, device: &Device) -> Batch {
        let (w, h) = (self.width, self.height);
        let hw = w * h;
        let mut planes: [Vec<f32>; 3] = Default::default();
        let mut planes_in: [Vec<f32>; 3] = Default::default();
        // Unturned loss images and network inputs, and the turn vectors, of
        // the sources (prev, next).
        let mut unturned: [Vec<f32>; 2] = Default::default();
        let mut unturned_in: [Vec<f32>; 2] = Default::default();
        let mut turn_vectors: [Vec<f32>; 2] = Default::default();
        let mut cameras = Vec::with_capacity(batch);
        for slot in 0..batch {
            let Sample { snippet, flip, brightness: bright, rotations } = self.sample(step * batch as u64 + slot as u64);
            let (s, frames) = self.snippets[snippet];
            let seq = &self.sequences[s];
            let camera = if flip { seq.camera.flipped(w) } else { seq.camera };
            cameras.push(camera);
            for (f, &fi) in frames.iter().enumerate() {
                let px = &seq.frames[fi];
                let base = planes[f].len();
                planes[f].resize(base + 3 * hw, 0.0);
                for y in 0..h {
                    for x in 0..w {
                        let sx = if flip { w - 1 - x } else { x };
                        let p = &px[3 * (y * w + sx)..3 * (y * w + sx) + 3];
                        for c in 0..3 {
                            planes[f][base + c * hw + y * w + x] = p[c] as f32 / 255.0;
                        }
                    }
                }
                // Sources only (f = 0 prev, 2 next): the target defines the motions.
                if let Some(r) = rotations.filter(|_| f != 1) {
                    let frame = planes[f][base..].to_vec();
                    // A turn of 0 (`rotation_share`) needs no resampling.
                    if r[f / 2] != [0.0; 3] {
                        rotate_view(&frame, &mut planes[f][base..], w, h, &camera, r[f / 2]);
                    }
                    unturned_in[f / 2].extend(frame.iter().map(|v| (v * bright).clamp(0.0, 1.0)));
                    unturned[f / 2].extend(frame);
                    turn_vectors[f / 2].extend(r[f / 2].iter().map(|&x| x as f32));
                }
                planes_in[f].extend(planes[f][base..].iter().map(|v| (v * bright).clamp(0.0, 1.0)));
            }
        }
        let t = |v: Vec<f32>| Tensor::<1>::from_floats(v.as_slice(), device).reshape([batch, 3, h, w]);
        let [p, tg, n] = planes;
        let [pi, ti, ni] = planes_in;
        let turns = (self.aug.rotation_deg > 0.0).then(|| {
            let ([up, un], [upi, uni], [rp, rn]) = (unturned, unturned_in, turn_vectors);
            let v = |r: Vec<f32>| Tensor::<1>::from_floats(r.as_slice(), device).reshape([batch, 3]);
            Turns { prev: t(up), next: t(un), prev_in: t(upi), next_in: t(uni), prev_turn: v(rp), next_turn: v(rn) }
        });
        Batch {
            prev: t(p),
            target: t(tg),
            next: t(n),
            prev_in: t(pi),
            target_in: t(ti),
            next_in: t(ni),
            cam: BatchCamera::new(&cameras, device),
            cameras,
            turns,
        }
    }
}

/// One sample's snippet and augmentation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Index into [`SnippetSet::snippets`].
    pub snippet: usize,
    /// Flipped horizontally.
    pub flip: bool,
    /// Network-input brightness factor.
    pub brightness: f32,
    /// Rotation vectors (radians) of the previous and the next frame's
    /// cameras, when rotation augmentation is on.
    pub rotations: Option<[[f64; 3]; 2]>,
}

/// A frame (RGB8 HWC) as a `[1, 3, H, W]` tensor in `[0, 1]`.
pub fn frame_tensor(px: &[u8], w: usize, h: usize, device: &Device) -> Tensor<4> {
    let hw = w * h;
    let mut v = vec![0f32; 3 * hw];
    for (i, p) in px.chunks_exact(3).enumerate() {
        for c in 0..3 {
            v[c * hw + i] = p[c] as f32 / 255.0;
        }
    }
    Tensor::<1>::from_floats(v.as_slice(), device).reshape([1, 3, h, w])
}
