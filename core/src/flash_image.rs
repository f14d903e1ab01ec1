//! The flash image (docs/design.md §4): a checked, zero-copy view over `&[u8]`.
//!
//! Layout, little-endian:
//!
//! | bytes | field |
//! |---|---|
//! | 0..4 | magic `b"DPVO"` |
//! | 4..6 | format version (u16, [`VERSION`]) |
//! | 6..8 | flags (u16, bits of [`KNOWN_FLAGS`]; others must be 0) |
//! | 8..12 | header length (u32, [`HEADER_LEN`]) |
//! | 12..16 | total image length (u32) |
//! | 16..20 | CRC-32 (IEEE) over every byte except these four |
//! | 20..24 | tensor count (u32) |
//! | 24..28 | DepthNet arena bytes (u32) |
//! | 28..32 | PoseNet arena bytes (u32) |
//! | 32..48 | intrinsics at network resolution: fx, fy, cx, cy (f32, pixels) |
//! | 48..128 | network spec ([`NetSpec::encode`]) |
//! | 128..160 | reserved, zero |
//! | 160.. | tensor table, [`ENTRY_LEN`] bytes an entry |
//! | … | payload, each tensor at a 64-byte aligned offset |
//!
//! Table entry: id (u16, = its index), dtype (u8, 1 = f16), rank (u8, ≤ 4),
//! dims (4 × u32, unused = 1), payload offset (u32), payload bytes (u32), 4
//! reserved bytes. Tensors are DepthNet's then PoseNet's, in
//! [`crate::graph::Program`] order.

use half::f16;

use crate::arena::Plan;
use crate::error::{Error, Result};
use crate::graph::{Net, Program, TensorDesc};
use crate::spec::{NetSpec, SPEC_BYTES};

/// `b"DPVO"`.
pub const MAGIC: [u8; 4] = *b"DPVO";
/// The format version this core reads and writes.
pub const VERSION: u16 = 1;
/// Header bytes.
pub const HEADER_LEN: usize = 160;
/// Tensor-table entry bytes.
pub const ENTRY_LEN: usize = 32;
/// Payload alignment, bytes.
pub const PAYLOAD_ALIGN: usize = 64;
/// dtype code of f16.
pub const DTYPE_F16: u8 = 1;
/// Header flag: the pipeline averages PoseNet's motion with its run on the
/// left-right mirrored snippet ([`crate::pipeline::VoPipeline::mirror_average`]).
/// It lives in the image because it changes the trajectory, so the device and
/// the host follow what was exported.
pub const FLAG_POSE_MIRROR_AVERAGE: u16 = 1;
/// Header flag: the pipeline refines each frame-to-frame motion by direct
/// photometric alignment on DepthNet's depth ([`crate::pose::photometric_align`],
/// [`crate::pipeline::VoPipeline::photometric_refine`]). In the image for the
/// same reason as [`FLAG_POSE_MIRROR_AVERAGE`]; it also sizes the arena.
pub const FLAG_POSE_PHOTOMETRIC_REFINE: u16 = 2;
/// Every flag bit this core knows; an image with any other bit set is refused.
pub const KNOWN_FLAGS: u16 = FLAG_POSE_MIRROR_AVERAGE | FLAG_POSE_PHOTOMETRIC_REFINE;
/// Byte range of the flags field.
pub const FLAGS_RANGE: core::ops::Range<usize> = 6..8;
/// Byte range of the CRC field.
pub const CRC_RANGE: core::ops::Range<usize> = 16..20;

/// Pinhole intrinsics at network resolution, pixels; pixel (u, v) covers
/// [u, u+1) × [v, v+1), so the centre of the top-left pixel is (0.5, 0.5).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Focal length in x, pixels.
    pub fx: f32,
    /// Focal length in y, pixels.
    pub fy: f32,
    /// Principal point x, pixels.
    pub cx: f32,
    /// Principal point y, pixels.
    pub cy: f32,
}

impl Intrinsics {
    /// Whether a camera of `width × height` pixels can have these: finite,
    /// focal lengths in [0.01, 100] · max(width, height) (fields of view from
    /// about 0.6° to 176°), the principal point inside the image.
    pub fn check(&self, width: u16, height: u16) -> Result<()> {
        let (w, h) = (f32::from(width), f32::from(height));
        let focal = 0.01 * w.max(h)..=100.0 * w.max(h);
        let ok = focal.contains(&self.fx) && focal.contains(&self.fy) && (0.0..=w).contains(&self.cx) && (0.0..=h).contains(&self.cy);
        if ok {
            Ok(())
        } else {
            Err(Error::BadHeader("intrinsics"))
        }
    }
}

pub(crate) fn u16_at(b: &[u8], i: usize) -> u16 {
    u16::from_le_bytes([b[i], b[i + 1]])
}

pub(crate) fn u32_at(b: &[u8], i: usize) -> u32 {
    u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]])
}

fn f32_at(b: &[u8], i: usize) -> f32 {
    f32::from_bits(u32_at(b, i))
}

/// CRC-32 (IEEE) engine: slice-by-16 tables (16 KiB) on application
/// processors, the 1 KiB table on microcontrollers.
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
pub(crate) const CRC: crc::Crc<u32, crc::Table<16>> = crc::Crc::<u32, crc::Table<16>>::new(&crc::CRC_32_ISO_HDLC);
#[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
pub(crate) const CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// CRC-32 (IEEE) of an image, skipping the CRC field.
pub fn image_crc(bytes: &[u8]) -> u32 {
    let mut d = CRC.digest();
    d.update(&bytes[..CRC_RANGE.start]);
    d.update(&bytes[CRC_RANGE.end..]);
    d.finalize()
}

/// The offset of tensor table entry `i`.
fn entry_at(i: usize) -> usize {
    HEADER_LEN + i * ENTRY_LEN
}

/// A validated flash image. Construction checks everything; accessors cannot fail.
#[derive(Debug, Clone, Copy)]
pub struct FlashImage<'a> {
    bytes: &'a [u8],
    spec: NetSpec,
    intrinsics: Intrinsics,
    depth_tensors: usize,
    tensors: usize,
    arena: [u32; 2],
    flags: u16,
}

impl<'a> FlashImage<'a> {
    /// Checks magic, version, lengths, CRC, spec, intrinsics, reserved bytes,
    /// every tensor's bounds, alignment, dtype, shape against the spec, that
    /// payloads follow one another without overlap and hold only finite
    /// values, and the arena sizes: what `dpvo export` writes, nothing else.
    pub fn new_checked(bytes: &'a [u8]) -> Result<FlashImage<'a>> {
        if bytes.len() < HEADER_LEN {
            return Err(Error::Truncated { needed: HEADER_LEN, got: bytes.len() });
        }
        if bytes[0..4] != MAGIC {
            return Err(Error::BadMagic);
        }
        let version = u16_at(bytes, 4);
        if version != VERSION {
            return Err(Error::UnsupportedVersion(version));
        }
        let flags = u16_at(bytes, FLAGS_RANGE.start);
        if flags & !KNOWN_FLAGS != 0 {
            return Err(Error::BadHeader("flags"));
        }
        if u32_at(bytes, 8) as usize != HEADER_LEN {
            return Err(Error::BadHeader("header_len"));
        }
        let total = u32_at(bytes, 12) as usize;
        if total > bytes.len() {
            return Err(Error::Truncated { needed: total, got: bytes.len() });
        }
        if total < bytes.len() || total < HEADER_LEN {
            return Err(Error::BadHeader("total_len"));
        }
        let stored = u32_at(bytes, CRC_RANGE.start);
        let computed = image_crc(bytes);
        if stored != computed {
            return Err(Error::CrcMismatch { stored, computed });
        }
        let mut spec_bytes = [0u8; SPEC_BYTES];
        spec_bytes.copy_from_slice(&bytes[48..48 + SPEC_BYTES]);
        let spec = NetSpec::decode(&spec_bytes)?;
        let intrinsics = Intrinsics { fx: f32_at(bytes, 32), fy: f32_at(bytes, 36), cx: f32_at(bytes, 40), cy: f32_at(bytes, 44) };
        intrinsics.check(spec.width, spec.height)?;
        if bytes[128..HEADER_LEN].iter().any(|&b| b != 0) {
            return Err(Error::BadHeader("reserved"));
        }
        if bytes.as_ptr() as usize % 2 != 0 {
            return Err(Error::ImageMisaligned);
        }
        let depth = Program::build(&spec, Net::Depth)?;
        let pose = Program::build(&spec, Net::Pose)?;
        let expected = depth.tensors.len() + pose.tensors.len();
        let count = u32_at(bytes, 20) as usize;
        if count != expected {
            return Err(Error::TensorCount { expected: expected as u16, found: count.min(u16::MAX as usize) as u16 });
        }
        let table_end = entry_at(count);
        if table_end > total {
            return Err(Error::Truncated { needed: table_end, got: total });
        }
        let descs = depth.tensors.iter().chain(pose.tensors.iter());
        let mut end = table_end;
        for (i, want) in descs.enumerate() {
            end = check_entry(bytes, i, want, end)?;
        }
        let arena = [u32_at(bytes, 24), u32_at(bytes, 28)];
        if arena[0] as usize != Plan::new(&depth).arena_bytes() {
            return Err(Error::BadHeader("depth_arena_bytes"));
        }
        if arena[1] as usize != Plan::new(&pose).arena_bytes() {
            return Err(Error::BadHeader("pose_arena_bytes"));
        }
        Ok(FlashImage { bytes, spec, intrinsics, depth_tensors: depth.tensors.len(), tensors: count, arena, flags })
    }

    /// The network spec.
    pub fn spec(&self) -> &NetSpec {
        &self.spec
    }

    /// The header flags (a subset of [`KNOWN_FLAGS`]).
    pub fn flags(&self) -> u16 {
        self.flags
    }

    /// Whether [`FLAG_POSE_MIRROR_AVERAGE`] is set.
    pub fn pose_mirror_average(&self) -> bool {
        self.flags & FLAG_POSE_MIRROR_AVERAGE != 0
    }

    /// Whether [`FLAG_POSE_PHOTOMETRIC_REFINE`] is set.
    pub fn pose_photometric_refine(&self) -> bool {
        self.flags & FLAG_POSE_PHOTOMETRIC_REFINE != 0
    }

    /// Camera intrinsics at network resolution.
    pub fn intrinsics(&self) -> Intrinsics {
        self.intrinsics
    }

    /// Arena bytes `net` needs (as planned; the header is checked against the plan).
    pub fn arena_bytes(&self, net: Net) -> usize {
        match net {
            Net::Depth => self.arena[0] as usize,
            Net::Pose => self.arena[1] as usize,
        }
    }

    /// Image bytes.
    pub fn len(&self) -> usize {
        self.bytes.len()
    }

    /// Whether the image is empty (never, once checked).
    pub fn is_empty(&self) -> bool {
        self.bytes.is_empty()
    }

    /// Number of tensors (both nets).
    pub fn tensor_count(&self) -> usize {
        self.tensors
    }

    /// The `i`-th tensor of `net`, in program order (validated at construction).
    pub fn tensor(&self, net: Net, i: usize) -> Option<&'a [f16]> {
        let global = match net {
            Net::Depth if i < self.depth_tensors => i,
            Net::Pose if self.depth_tensors + i < self.tensors => self.depth_tensors + i,
            _ => return None,
        };
        let e = entry_at(global);
        let (off, len) = (u32_at(self.bytes, e + 20) as usize, u32_at(self.bytes, e + 24) as usize);
        bytemuck::try_cast_slice(self.bytes.get(off..off + len)?).ok()
    }
}

/// Checks table entry `i` against `want`; its payload must start at or after
/// `start` (the end of the table or of the tensor before). Returns the end of
/// its payload.
fn check_entry(bytes: &[u8], i: usize, want: &TensorDesc, start: usize) -> Result<usize> {
    let e = entry_at(i);
    let id = i as u16;
    if u16_at(bytes, e) as usize != i {
        return Err(Error::BadHeader("tensor id"));
    }
    if bytes[e + 28..e + 32].iter().any(|&b| b != 0) {
        return Err(Error::BadHeader("tensor entry reserved"));
    }
    if bytes[e + 2] != DTYPE_F16 {
        return Err(Error::BadDtype(id));
    }
    let rank = bytes[e + 3];
    let mut dims = [0u32; 4];
    for (k, d) in dims.iter_mut().enumerate() {
        *d = u32_at(bytes, e + 4 + 4 * k);
    }
    if rank != want.rank || dims != want.dims {
        return Err(Error::ShapeMismatch(id));
    }
    let (off, len) = (u32_at(bytes, e + 20) as usize, u32_at(bytes, e + 24) as usize);
    if len != 2 * want.elems() {
        return Err(Error::ShapeMismatch(id));
    }
    if off % PAYLOAD_ALIGN != 0 {
        return Err(Error::TensorMisaligned(id));
    }
    let Some(end) = off.checked_add(len).filter(|&end| end <= bytes.len() && off >= HEADER_LEN) else {
        return Err(Error::TensorOutOfBounds(id));
    };
    if off < start {
        return Err(if i == 0 { Error::TensorOutOfBounds(id) } else { Error::TensorOverlap(id) });
    }
    // f16 NaN and infinities: all exponent bits set.
    if bytes[off..end].chunks_exact(2).any(|h| u16::from_le_bytes([h[0], h[1]]) & 0x7c00 == 0x7c00) {
        return Err(Error::NonFiniteWeight(id));
    }
    Ok(end)
}
