//! The sensor: frames of a KITTI-layout sequence, decoded and resized to the
//! network's resolution **before** the per-frame loop (so that the loop sees
//! only raw u8 buffers, as a camera's DMA would hand them over, and makes no
//! heap allocation), and timed separately.
//!
//! Layout (docs/design.md §6): `DIR/sequences/NN/image_2/%06d.png` (colour), or
//! `image_0/%06d.png` (grayscale) when there is no `image_2`. Frames are
//! numbered from `000000` without gaps.
//!
//! # The same bytes as the host
//!
//! [`decode_frame`] is the whole conversion from a PNG file to the bytes the
//! core sees: `image` decodes and converts to 8-bit RGB (grayscale replicated),
//! then the core's [`dpvo_core::resize::resize_rgb8`] resamples to the network
//! resolution — the function the trainer's reader and `dpvo run` call too, so
//! the device sees exactly the bytes the networks were trained on.

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::cli_error::CliError;

/// A sequence's frame files, in order.
#[derive(Debug, Clone)]
pub struct FrameFiles {
    /// The image directory (`…/image_2` or `…/image_0`).
    pub image_dir: PathBuf,
    /// `image_dir/000000.png`, `image_dir/000001.png`, …
    pub files: Vec<PathBuf>,
}

/// Finds the frames of sequence `seq` under `data` (at most `limit` of them).
pub fn discover(data: &Path, seq: &str, limit: Option<usize>) -> Result<FrameFiles, CliError> {
    if !data.is_dir() {
        return Err(CliError::input(data, "data directory does not exist or is not a directory"));
    }
    let seq_dir = data.join("sequences").join(seq);
    if !seq_dir.is_dir() {
        return Err(CliError::input(&seq_dir, "sequence directory does not exist"));
    }
    let image_dir = ["image_2", "image_0"]
        .iter()
        .map(|d| seq_dir.join(d))
        .find(|d| d.is_dir())
        .ok_or_else(|| CliError::input(&seq_dir, "has neither image_2/ nor image_0/"))?;
    let entries = std::fs::read_dir(&image_dir).map_err(|e| CliError::input(&image_dir, format!("cannot list: {e}")))?;
    let mut numbers = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|e| CliError::input(&image_dir, format!("cannot list: {e}")))?;
        let name = entry.file_name();
        let Some(name) = name.to_str() else { continue };
        if let Some(stem) = name.strip_suffix(".png") {
            if stem.len() == 6 && stem.bytes().all(|b| b.is_ascii_digit()) {
                numbers.push(stem.parse::<usize>().unwrap_or(usize::MAX));
            }
        }
    }
    numbers.sort_unstable();
    if numbers.is_empty() {
        return Err(CliError::input(&image_dir, "holds no %06d.png frames"));
    }
    for (i, &n) in numbers.iter().enumerate() {
        if n != i {
            return Err(CliError::input(&frame_path(&image_dir, i), "frame missing (frames must be numbered from 000000 without gaps)"));
        }
    }
    let count = limit.map_or(numbers.len(), |l| l.min(numbers.len()));
    let files = (0..count).map(|i| frame_path(&image_dir, i)).collect();
    Ok(FrameFiles { image_dir, files })
}

fn frame_path(dir: &Path, i: usize) -> PathBuf {
    dir.join(format!("{i:06}.png"))
}

/// One PNG file → interleaved RGB at `width × height` (see the module docs:
/// this is the conversion the host must reuse).
pub fn decode_frame(path: &Path, width: u32, height: u32) -> Result<Vec<u8>, CliError> {
    let bytes = std::fs::read(path).map_err(|e| CliError::input(path, format!("cannot open: {e}")))?;
    decode_frame_bytes(&bytes, path, width, height)
}

/// [`decode_frame`] of a file's bytes (`path` names it in errors).
pub fn decode_frame_bytes(bytes: &[u8], path: &Path, width: u32, height: u32) -> Result<Vec<u8>, CliError> {
    let img = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| CliError::input(path, format!("cannot read: {e}")))?
        .decode()
        .map_err(|e| CliError::input(path, format!("not a decodable image: {e}")))?;
    let rgb = img.to_rgb8();
    let (w, h) = (rgb.width() as usize, rgb.height() as usize);
    let (dw, dh) = (width as usize, height as usize);
    let mut out = vec![0u8; dpvo_core::resize::rgb_len(dw, dh)];
    let mut scratch = vec![0f32; dpvo_core::resize::scratch_len(h, dw)];
    dpvo_core::resize::resize_rgb8(rgb.as_raw(), w, h, &mut out, dw, dh, &mut scratch)
        .map_err(|e| CliError::input(path, format!("cannot resize {w}x{h} to {dw}x{dh}: {e}")))?;
    Ok(out)
}

/// Every frame of a sequence, decoded, at network resolution, back to back.
#[derive(Debug)]
pub struct Frames {
    /// `count · frame_bytes` bytes: frame k at `k · frame_bytes` (zeros for
    /// an unreadable frame).
    pub data: Vec<u8>,
    /// Indices of the frames that could not be decoded: the loop pushes them
    /// as missing frames, as `dpvo run` does.
    pub unreadable: Vec<usize>,
    /// Bytes of one frame (`3 · width · height`).
    pub frame_bytes: usize,
    /// Frames.
    pub count: usize,
    /// Source size of the first decodable frame (width, height).
    pub source_size: (u32, u32),
    /// Wall time of decoding and resizing all frames, milliseconds.
    pub decode_ms: f64,
}

impl Frames {
    /// Frame `k`, or `None` when it could not be decoded.
    pub fn frame(&self, k: usize) -> Option<&[u8]> {
        if self.unreadable.binary_search(&k).is_ok() {
            return None;
        }
        Some(&self.data[k * self.frame_bytes..(k + 1) * self.frame_bytes])
    }
}

/// Decodes every frame of `seq` to `width × height` RGB. A frame that does
/// not decode is reported on stderr and becomes a missing frame (the policy
/// `dpvo run` follows too); a sequence where none decodes is refused, naming
/// its image directory.
pub fn load(seq: &FrameFiles, width: u32, height: u32) -> Result<Frames, CliError> {
    let t = Instant::now();
    let frame_bytes = 3 * width as usize * height as usize;
    let mut data = Vec::with_capacity(seq.files.len() * frame_bytes);
    let mut unreadable = Vec::new();
    let mut source_size = None;
    for (k, path) in seq.files.iter().enumerate() {
        match decode_frame(path, width, height) {
            Ok(frame) => {
                source_size = source_size.or_else(|| image::image_dimensions(path).ok());
                data.extend_from_slice(&frame);
            }
            Err(e) => {
                eprintln!("dpvo-fw: frame {k} skipped: {e}");
                unreadable.push(k);
                data.resize(data.len() + frame_bytes, 0);
            }
        }
    }
    if unreadable.len() == seq.files.len() {
        return Err(CliError::input(&seq.image_dir, format!("none of the {} frames could be decoded", seq.files.len())));
    }
    Ok(Frames {
        data,
        unreadable,
        frame_bytes,
        count: seq.files.len(),
        source_size: source_size.unwrap_or((0, 0)),
        decode_ms: t.elapsed().as_secs_f64() * 1e3,
    })
}
