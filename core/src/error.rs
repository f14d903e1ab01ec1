//! The core's one error type: small, `Copy`, with `Display`, returned by every
//! fallible public function. Nothing in the core panics on bad input.

use core::fmt;

/// Everything that can go wrong in the core.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Error {
    /// The image is shorter than a structure it must hold (`needed` > `got` bytes).
    Truncated {
        /// Bytes the structure needs.
        needed: usize,
        /// Bytes available.
        got: usize,
    },
    /// The first four bytes are not `b"DPVO"`.
    BadMagic,
    /// A format version this core does not read.
    UnsupportedVersion(u16),
    /// A header field holds a value that cannot be right (which field).
    BadHeader(&'static str),
    /// The CRC-32 stored in the header does not match the image bytes.
    CrcMismatch {
        /// CRC stored in the header.
        stored: u32,
        /// CRC computed over the image.
        computed: u32,
    },
    /// A tensor's byte range lies outside the image.
    TensorOutOfBounds(u16),
    /// A tensor's payload is not aligned to 64 bytes.
    TensorMisaligned(u16),
    /// A tensor's dtype is not f16.
    BadDtype(u16),
    /// A tensor's rank or dims differ from what the network spec requires.
    ShapeMismatch(u16),
    /// A tensor holds a NaN or an infinity (`dpvo export` never writes one).
    NonFiniteWeight(u16),
    /// A tensor's payload overlaps the one before it (each tensor has its own bytes).
    TensorOverlap(u16),
    /// The image holds a different number of tensors than the spec requires.
    TensorCount {
        /// Tensors the spec requires.
        expected: u16,
        /// Tensors in the image.
        found: u16,
    },
    /// The network spec in the image (or handed in) is invalid (which field).
    BadSpec(&'static str),
    /// The spec needs more layers, tensors or buffers than the core's fixed tables hold.
    CapacityExceeded(&'static str),
    /// The image's bytes do not start at a 2-byte aligned address (needed for zero-copy f16).
    ImageMisaligned,
    /// The caller's arena is smaller than the plan needs.
    ArenaTooSmall {
        /// Bytes the plan needs.
        needed: usize,
        /// Bytes handed in (after aligning the start to 2 bytes).
        got: usize,
    },
    /// A buffer handed to `run` or to a kernel has the wrong length (which one).
    BadLength(&'static str),
    /// An output buffer is too small for the image being written.
    OutputTooSmall {
        /// Bytes needed.
        needed: usize,
        /// Bytes available.
        got: usize,
    },
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Error::Truncated { needed, got } => {
                write!(f, "image truncated: needs {needed} bytes, has {got}")
            }
            Error::BadMagic => f.write_str("not a dpvo flash image (bad magic)"),
            Error::UnsupportedVersion(v) => write!(f, "unsupported flash-image version {v}"),
            Error::BadHeader(field) => write!(f, "bad header field `{field}`"),
            Error::CrcMismatch { stored, computed } => {
                write!(f, "CRC mismatch: header says {stored:#010x}, image gives {computed:#010x} (corrupted image)")
            }
            Error::TensorOutOfBounds(id) => write!(f, "tensor {id} lies outside the image"),
            Error::TensorMisaligned(id) => write!(f, "tensor {id} is not 64-byte aligned"),
            Error::BadDtype(id) => write!(f, "tensor {id} is not f16"),
            Error::ShapeMismatch(id) => write!(f, "tensor {id} has a shape the spec does not expect"),
            Error::NonFiniteWeight(id) => write!(f, "tensor {id} holds a NaN or an infinity"),
            Error::TensorOverlap(id) => write!(f, "tensor {id} overlaps the tensor before it"),
            Error::TensorCount { expected, found } => {
                write!(f, "image holds {found} tensors, the spec needs {expected}")
            }
            Error::BadSpec(field) => write!(f, "invalid network spec: {field}"),
            Error::CapacityExceeded(what) => write!(f, "network too large for the core's tables: {what}"),
            Error::ImageMisaligned => f.write_str("image bytes must start at a 2-byte aligned address"),
            Error::ArenaTooSmall { needed, got } => {
                write!(f, "arena too small: the plan needs {needed} bytes, got {got}")
            }
            Error::BadLength(what) => write!(f, "buffer `{what}` has the wrong length"),
            Error::OutputTooSmall { needed, got } => {
                write!(f, "output buffer too small: needs {needed} bytes, has {got}")
            }
        }
    }
}

impl core::error::Error for Error {}

/// Result with the core's [`Error`].
pub type Result<T> = core::result::Result<T, Error>;
