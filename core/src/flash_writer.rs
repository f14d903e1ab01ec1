//! Writing flash images (the format of [`crate::flash_image`]) into a
//! caller-provided buffer, so that std crates (host export, tests, the
//! simulator) and no-heap code share one writer.
//!
//! Two steps: [`image_len`] says how many bytes to provide, [`write_image`]
//! fills them, asking a callback for each tensor's values. Images come out
//! with no header flags; [`set_flags`] sets them on a written image, and
//! [`set_intrinsics`] points one at another camera.

use half::f16;

use crate::arena::Plan;
use crate::error::{Error, Result};
use crate::flash_image::{
    image_crc, FlashImage, Intrinsics, CRC_RANGE, DTYPE_F16, ENTRY_LEN, FLAGS_RANGE, HEADER_LEN, KNOWN_FLAGS, MAGIC, PAYLOAD_ALIGN, VERSION,
};
use crate::graph::{Net, Program, TensorDesc};
use crate::spec::{NetSpec, SPEC_BYTES};

fn align(n: usize) -> usize {
    n.div_ceil(PAYLOAD_ALIGN) * PAYLOAD_ALIGN
}

/// Bytes of the image for `spec`.
pub fn image_len(spec: &NetSpec) -> Result<usize> {
    let (depth, pose) = (Program::build(spec, Net::Depth)?, Program::build(spec, Net::Pose)?);
    let count = depth.tensors.len() + pose.tensors.len();
    let mut at = align(HEADER_LEN + count * ENTRY_LEN);
    for t in depth.tensors.iter().chain(pose.tensors.iter()) {
        at = align(at + 2 * t.elems());
    }
    Ok(at)
}

/// Writes the image for `spec` and `intrinsics` into `out[..image_len(spec)]`
/// and returns that length. `fill(net, index, desc, values)` provides each
/// tensor's f16 values (DepthNet's tensors, then PoseNet's, in program order).
/// `out` must start at a 2-byte aligned address. Padding bytes are zero, so
/// the same weights always give the same bytes.
pub fn write_image<F>(spec: &NetSpec, intrinsics: Intrinsics, mut fill: F, out: &mut [u8]) -> Result<usize>
where
    F: FnMut(Net, usize, &TensorDesc, &mut [f16]),
{
    let (depth, pose) = (Program::build(spec, Net::Depth)?, Program::build(spec, Net::Pose)?);
    intrinsics.check(spec.width, spec.height)?;
    let total = image_len(spec)?;
    if out.len() < total {
        return Err(Error::OutputTooSmall { needed: total, got: out.len() });
    }
    let out = &mut out[..total];
    out.fill(0);
    let count = depth.tensors.len() + pose.tensors.len();
    out[0..4].copy_from_slice(&MAGIC);
    out[4..6].copy_from_slice(&VERSION.to_le_bytes());
    put_u32(out, 8, HEADER_LEN as u32);
    put_u32(out, 12, total as u32);
    put_u32(out, 20, count as u32);
    put_u32(out, 24, Plan::new(&depth).arena_bytes() as u32);
    put_u32(out, 28, Plan::new(&pose).arena_bytes() as u32);
    for (i, v) in [intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy].iter().enumerate() {
        put_u32(out, 32 + 4 * i, v.to_bits());
    }
    let mut spec_bytes = [0u8; SPEC_BYTES];
    spec.encode(&mut spec_bytes);
    out[48..48 + SPEC_BYTES].copy_from_slice(&spec_bytes);
    let mut at = align(HEADER_LEN + count * ENTRY_LEN);
    let all = depth.tensors.iter().map(|t| (Net::Depth, t)).chain(pose.tensors.iter().map(|t| (Net::Pose, t)));
    let mut index_in_net = [0usize; 2];
    for (i, (net, t)) in all.enumerate() {
        let e = HEADER_LEN + i * ENTRY_LEN;
        out[e..e + 2].copy_from_slice(&(i as u16).to_le_bytes());
        out[e + 2] = DTYPE_F16;
        out[e + 3] = t.rank;
        for (k, d) in t.dims.iter().enumerate() {
            put_u32(out, e + 4 + 4 * k, *d);
        }
        let len = 2 * t.elems();
        put_u32(out, e + 20, at as u32);
        put_u32(out, e + 24, len as u32);
        let values: &mut [f16] = bytemuck::try_cast_slice_mut(&mut out[at..at + len]).map_err(|_| Error::ImageMisaligned)?;
        let k = &mut index_in_net[(net == Net::Pose) as usize];
        fill(net, *k, t, values);
        *k += 1;
        at = align(at + len);
    }
    let crc = image_crc(out);
    out[CRC_RANGE].copy_from_slice(&crc.to_le_bytes());
    Ok(total)
}

/// Replaces the header flags of the image in `image` (checked first, with
/// [`FlashImage::new_checked`]) by `flags` and updates its CRC. Fails, leaving
/// `image` as it was, on an invalid image or on bits outside [`KNOWN_FLAGS`]
/// ([`Error::BadHeader`]`("flags")`).
pub fn set_flags(image: &mut [u8], flags: u16) -> Result<()> {
    FlashImage::new_checked(image)?;
    if flags & !KNOWN_FLAGS != 0 {
        return Err(Error::BadHeader("flags"));
    }
    image[FLAGS_RANGE].copy_from_slice(&flags.to_le_bytes());
    let crc = image_crc(image);
    image[CRC_RANGE].copy_from_slice(&crc.to_le_bytes());
    Ok(())
}

/// Replaces the intrinsics of the image in `image` (checked first) and
/// updates its CRC: the same weights for another camera at the same network
/// resolution. Fails, leaving `image` as it was, on an invalid image or on
/// intrinsics the reader would refuse ([`Error::BadHeader`]`("intrinsics")`,
/// [`Intrinsics::check`]).
pub fn set_intrinsics(image: &mut [u8], intrinsics: Intrinsics) -> Result<()> {
    let spec = *FlashImage::new_checked(image)?.spec();
    intrinsics.check(spec.width, spec.height)?;
    let k = [intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy];
    for (i, v) in k.iter().enumerate() {
        put_u32(image, 32 + 4 * i, v.to_bits());
    }
    let crc = image_crc(image);
    image[CRC_RANGE].copy_from_slice(&crc.to_le_bytes());
    Ok(())
}

fn put_u32(out: &mut [u8], at: usize, v: u32) {
    out[at..at + 4].copy_from_slice(&v.to_le_bytes());
}

/// A fill callback for [`write_image`] with seeded pseudo-random weights:
/// He-uniform weights (`±sqrt(6 / fan_in)`, a ReLU network's variance-keeping
/// scale) and small biases. The ego-motion head is scaled by 0.01 so random
/// motions stay small. The same seed gives the same image.
pub fn random_weights(seed: u64) -> impl FnMut(Net, usize, &TensorDesc, &mut [f16]) {
    move |net, index, desc, values| {
        let mut rng = SplitMix64(seed ^ ((net as u64) << 32) ^ (index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let fan_in: usize = desc.dims[1..desc.rank.max(1) as usize].iter().map(|&d| d as usize).product();
        let mut scale = match desc.param {
            crate::graph::Param::Weight => libm::sqrtf(6.0 / fan_in.max(1) as f32),
            crate::graph::Param::Bias => 0.05,
        };
        if desc.layer.base == "pose.head" {
            scale *= 0.01;
        }
        for v in values.iter_mut() {
            *v = f16::from_f32(scale * rng.uniform_pm1());
        }
    }
}

/// SplitMix64: a tiny, well-mixed seeded generator (Steele, Lea & Flood
/// 2014): 64-bit state, period 2^64. The host's random streams are this one.
#[derive(Debug, Clone)]
pub struct SplitMix64(pub u64);

/// The SplitMix64 finaliser: a fast, well-mixed 64-bit bijection.
#[inline]
pub const fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl SplitMix64 {
    /// Next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        mix64(self.0)
    }

    /// Uniform in [−1, 1).
    pub fn uniform_pm1(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 23) as f32 - 1.0
    }
}
