//! Camera frames as the nets take them, and their normalisation into the
//! input buffer.

use half::f16;

use crate::error::{Error, Result};
use crate::spec::NetSpec;

/// An 8-bit frame at the spec's resolution, rows top to bottom.
#[derive(Debug, Clone, Copy)]
pub enum Frame<'a> {
    /// Interleaved RGB, `width · height · 3` bytes.
    Rgb(&'a [u8]),
    /// One channel, `width · height` bytes, replicated to R, G and B.
    Gray(&'a [u8]),
}

/// Writes `frame` as 3 CHW channels of `(v / 255 − mean) / std` (f32, then
/// rounded to f16) into `dst` (`3 · width · height`).
pub(crate) fn normalise_into(spec: &NetSpec, frame: Frame<'_>, dst: &mut [f16]) -> Result<()> {
    let hw = spec.width as usize * spec.height as usize;
    if dst.len() != 3 * hw {
        return Err(Error::BadLength("input channels"));
    }
    let (mean, std) = (spec.input_mean, spec.input_std);
    let norm = |v: u8| f16::from_f32((v as f32 / 255.0 - mean) / std);
    match frame {
        Frame::Rgb(px) => {
            if px.len() != 3 * hw {
                return Err(Error::BadLength("RGB frame"));
            }
            for (i, p) in px.chunks_exact(3).enumerate() {
                for c in 0..3 {
                    dst[c * hw + i] = norm(p[c]);
                }
            }
        }
        Frame::Gray(px) => {
            if px.len() != hw {
                return Err(Error::BadLength("gray frame"));
            }
            for (i, &p) in px.iter().enumerate() {
                let v = norm(p);
                for c in 0..3 {
                    dst[c * hw + i] = v;
                }
            }
        }
    }
    Ok(())
}
