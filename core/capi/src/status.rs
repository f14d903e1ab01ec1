//! Every entry point's result: a status code, and for each code one static
//! message. The core's [`Error`] maps onto the codes; a C caller tells a
//! corrupted image from a short buffer by the code alone.

use core::ffi::{c_char, CStr};

use dpvo_core::Error;

/// What an entry point did: `DPVO_STATUS_OK`, or why it did nothing.
/// [`dpvo_status_message`] gives each code's message. An entry point that
/// returns anything but `DPVO_STATUS_OK` has written nothing through its
/// output pointers and left the pipeline as it was.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DpvoStatus {
    /// Done.
    Ok = 0,
    /// A pointer argument that must not be null was null.
    NullPointer = 1,
    /// The pipeline pointer is not an open pipeline (never opened, closed, or not from `dpvo_open`).
    BadHandle = 2,
    /// The arena does not start at a multiple of `DPVO_ARENA_ALIGN` bytes.
    ArenaMisaligned = 3,
    /// The arena is smaller than `dpvo_arena_size` says.
    ArenaTooSmall = 4,
    /// The flash image does not start at a 2-byte aligned address.
    ImageMisaligned = 5,
    /// The flash image is shorter than its header or tables say.
    ImageTruncated = 6,
    /// The bytes are not a dpvo flash image (bad magic).
    ImageBadMagic = 7,
    /// The flash image has a format version this library does not read.
    ImageUnsupportedVersion = 8,
    /// A header field of the flash image cannot be right (calibration, sizes, reserved bytes).
    ImageBadHeader = 9,
    /// The flash image's CRC-32 does not match its bytes: the image is corrupted.
    ImageCrcMismatch = 10,
    /// A tensor of the flash image is out of bounds, misaligned, of the wrong type or shape,
    /// overlapping another, missing, or holds a NaN or an infinity.
    ImageBadTensor = 11,
    /// The network spec in the flash image is invalid or too large for the core's tables.
    ImageBadSpec = 12,
    /// The frame's width and height are neither the network's nor the camera's given to `dpvo_open`.
    BadFrameSize = 13,
    /// The frame's byte count is not width × height × channels of its pixel format.
    BadFrameLength = 14,
    /// The pixel format is not one of `DPVO_PIXEL_*`.
    BadPixelFormat = 15,
    /// An output buffer is smaller than the data (see the function's documentation for the size).
    BufferTooSmall = 16,
    /// The last pushed frame was missing (or nothing was pushed): there is no depth map to read.
    NoDepth = 17,
    /// The poses of the last push (or of `dpvo_finish`) have not all been read with `dpvo_next_pose`.
    PosesUnread = 18,
    /// `dpvo_finish` was called: the pipeline takes no more frames.
    Finished = 19,
    /// A camera size of 0 × N, or so large that the buffers' sizes overflow.
    BadCameraSize = 20,
    /// A defect of this library (the core refused a buffer it was handed, or panicked).
    Internal = 21,
    /// An output buffer is not aligned for its element type.
    BufferMisaligned = 22,
}

impl DpvoStatus {
    /// The message of this code: one static sentence.
    pub const fn message(self) -> &'static CStr {
        match self {
            DpvoStatus::Ok => c"ok",
            DpvoStatus::NullPointer => c"a required pointer argument is null",
            DpvoStatus::BadHandle => c"not an open pipeline",
            DpvoStatus::ArenaMisaligned => c"arena not aligned to DPVO_ARENA_ALIGN bytes",
            DpvoStatus::ArenaTooSmall => c"arena smaller than dpvo_arena_size says",
            DpvoStatus::ImageMisaligned => c"flash image not at a 2-byte aligned address",
            DpvoStatus::ImageTruncated => c"flash image truncated",
            DpvoStatus::ImageBadMagic => c"not a dpvo flash image (bad magic)",
            DpvoStatus::ImageUnsupportedVersion => c"unsupported flash image version",
            DpvoStatus::ImageBadHeader => c"flash image header holds an impossible value",
            DpvoStatus::ImageCrcMismatch => c"flash image CRC mismatch (corrupted image)",
            DpvoStatus::ImageBadTensor => c"flash image tensor table or weights invalid",
            DpvoStatus::ImageBadSpec => c"flash image network spec invalid or too large",
            DpvoStatus::BadFrameSize => c"frame size is neither the network's nor the camera's",
            DpvoStatus::BadFrameLength => c"frame byte count is not width x height x channels",
            DpvoStatus::BadPixelFormat => c"unknown pixel format",
            DpvoStatus::BufferTooSmall => c"output buffer too small",
            DpvoStatus::NoDepth => c"no depth map: the last frame was missing or none was pushed",
            DpvoStatus::PosesUnread => c"poses of the last call not yet read with dpvo_next_pose",
            DpvoStatus::Finished => c"pipeline finished: it takes no more frames",
            DpvoStatus::BadCameraSize => c"camera size zero or too large",
            DpvoStatus::Internal => c"internal error in libdpvo",
            DpvoStatus::BufferMisaligned => c"output buffer not aligned for its element type",
        }
    }

    /// Every code, in order (the tests walk them).
    pub const fn all() -> &'static [DpvoStatus] {
        &ALL
    }
}

/// Every code, in order.
const ALL: [DpvoStatus; 23] = [
    DpvoStatus::Ok,
    DpvoStatus::NullPointer,
    DpvoStatus::BadHandle,
    DpvoStatus::ArenaMisaligned,
    DpvoStatus::ArenaTooSmall,
    DpvoStatus::ImageMisaligned,
    DpvoStatus::ImageTruncated,
    DpvoStatus::ImageBadMagic,
    DpvoStatus::ImageUnsupportedVersion,
    DpvoStatus::ImageBadHeader,
    DpvoStatus::ImageCrcMismatch,
    DpvoStatus::ImageBadTensor,
    DpvoStatus::ImageBadSpec,
    DpvoStatus::BadFrameSize,
    DpvoStatus::BadFrameLength,
    DpvoStatus::BadPixelFormat,
    DpvoStatus::BufferTooSmall,
    DpvoStatus::NoDepth,
    DpvoStatus::PosesUnread,
    DpvoStatus::Finished,
    DpvoStatus::BadCameraSize,
    DpvoStatus::Internal,
    DpvoStatus::BufferMisaligned,
];

impl From<Error> for DpvoStatus {
    /// The code of a core error met while opening an image or running a frame.
    fn from(e: Error) -> DpvoStatus {
        match e {
            Error::Truncated { .. } => DpvoStatus::ImageTruncated,
            Error::BadMagic => DpvoStatus::ImageBadMagic,
            Error::UnsupportedVersion(_) => DpvoStatus::ImageUnsupportedVersion,
            Error::BadHeader(_) => DpvoStatus::ImageBadHeader,
            Error::CrcMismatch { .. } => DpvoStatus::ImageCrcMismatch,
            Error::TensorOutOfBounds(_)
            | Error::TensorMisaligned(_)
            | Error::BadDtype(_)
            | Error::ShapeMismatch(_)
            | Error::NonFiniteWeight(_)
            | Error::TensorOverlap(_)
            | Error::TensorCount { .. } => DpvoStatus::ImageBadTensor,
            Error::BadSpec(_) | Error::CapacityExceeded(_) => DpvoStatus::ImageBadSpec,
            Error::ImageMisaligned => DpvoStatus::ImageMisaligned,
            Error::ArenaTooSmall { .. } => DpvoStatus::ArenaTooSmall,
            Error::BadLength(_) | Error::OutputTooSmall { .. } => DpvoStatus::Internal,
        }
    }
}

/// The static, NUL-terminated message of `status` (a `dpvo_status` value);
/// "unknown status" for a value that is none. Never null; the string lives
/// as long as the library is loaded.
#[no_mangle]
pub extern "C" fn dpvo_status_message(status: i32) -> *const c_char {
    match ALL.iter().find(|s| **s as i32 == status) {
        Some(s) => s.message().as_ptr(),
        None => c"unknown status".as_ptr(),
    }
}
