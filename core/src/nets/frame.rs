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
    // Every byte's value once (two divisions each), then one lookup per sample.
    let mut table = [f16::ZERO; 256];
    for (v, t) in table.iter_mut().enumerate() {
        *t = f16::from_f32((v as f32 / 255.0 - mean) / std);
    }
    let norm = |v: u8| table[v as usize];
    match frame {
        Frame::Rgb(px) => {
            if px.len() != 3 * hw {
                return Err(Error::BadLength("RGB frame"));
            }
            let (r, gb) = dst.split_at_mut(hw);
            let (g, b) = gb.split_at_mut(hw);
            for (((p, r), g), b) in px.chunks_exact(3).zip(r).zip(g).zip(b) {
                (*r, *g, *b) = (norm(p[0]), norm(p[1]), norm(p[2]));
            }
        }
        Frame::Gray(px) => {
            if px.len() != hw {
                return Err(Error::BadLength("gray frame"));
            }
            let (r, gb) = dst.split_at_mut(hw);
            let (g, b) = gb.split_at_mut(hw);
            for (((&p, r), g), b) in px.iter().zip(r).zip(g).zip(b) {
                let v = norm(p);
                (*r, *g, *b) = (v, v, v);
            }
        }
    }
    Ok(())
}

/// Mirrors interleaved RGB rows of `width` pixels left to right, in place
/// (`rgb.len()` a multiple of `3 · width`; a trailing partial row is left as
/// it is). Its own inverse, bit for bit.
pub fn mirror_rgb_rows(rgb: &mut [u8], width: usize) {
    if width == 0 {
        return;
    }
    for row in rgb.chunks_exact_mut(3 * width) {
        row.reverse();
        for px in row.chunks_exact_mut(3) {
            px.reverse();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::Preset;

    /// Every byte value at every channel lands in its CHW plane as
    /// `f16((v / 255 − mean) / std)`; a gray frame fills all three planes.
    #[test]
    fn frames_normalise_to_chw_planes_with_the_formula() {
        let spec = NetSpec::preset(Preset::Tiny).with_size(32, 8);
        let hw = 32 * 8;
        let rgb: [u8; 768] = core::array::from_fn(|i| (i * 7 % 256) as u8);
        let want = |v: u8| f16::from_f32((v as f32 / 255.0 - spec.input_mean) / spec.input_std);
        let mut dst = [f16::ZERO; 768];
        normalise_into(&spec, Frame::Rgb(&rgb), &mut dst).unwrap();
        for i in 0..hw {
            for c in 0..3 {
                assert_eq!(dst[c * hw + i].to_bits(), want(rgb[3 * i + c]).to_bits(), "pixel {i} channel {c}");
            }
        }
        let gray: [u8; 256] = core::array::from_fn(|i| i as u8);
        normalise_into(&spec, Frame::Gray(&gray), &mut dst).unwrap();
        for (i, &g) in gray.iter().enumerate() {
            assert!((0..3).all(|c| dst[c * hw + i].to_bits() == want(g).to_bits()), "gray pixel {i}");
        }
        assert_eq!(normalise_into(&spec, Frame::Gray(&gray[..255]), &mut dst), Err(Error::BadLength("gray frame")));
    }

    /// Pixel `(x, y)` moves to `(w − 1 − x, y)` with its channels in order;
    /// twice is the identity; a trailing partial row is not touched.
    #[test]
    fn mirroring_reverses_pixels_within_rows() {
        let (w, h) = (5usize, 3usize);
        let rgb: [u8; 45] = core::array::from_fn(|i| i as u8);
        let mut buf = [0u8; 47];
        buf[..45].copy_from_slice(&rgb);
        buf[45..].copy_from_slice(&[200, 201]);
        mirror_rgb_rows(&mut buf, w);
        for y in 0..h {
            for x in 0..w {
                for c in 0..3 {
                    assert_eq!(buf[3 * (y * w + x) + c], rgb[3 * (y * w + (w - 1 - x)) + c], "({x}, {y}) channel {c}");
                }
            }
        }
        assert_eq!(buf[45..], [200, 201]);
        mirror_rgb_rows(&mut buf, w);
        assert_eq!(buf[..45], rgb);
        mirror_rgb_rows(&mut buf, 0);
        assert_eq!(buf[..45], rgb);
    }
}
