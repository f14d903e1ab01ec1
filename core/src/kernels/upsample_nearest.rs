//! Nearest-neighbour upsampling by integer factors, bit-identical to
//! [`reference::upsample`] and portable.
//!
//! The reference computes source coordinates and converts for every output
//! pixel. Here each input value goes through the reference's f16 → f32 → f16
//! round trip once, is repeated `fx` times across, and each finished output
//! row is copied `fy − 1` times down (`fy · fx` outputs per conversion).
//! Bilinear modes run the reference.

use half::f16;

use super::{reference, ResizeMode, Upsample};
use crate::error::Result;

/// [`reference::upsample`], same contract and bits; faster for
/// [`ResizeMode::Nearest`].
pub fn upsample(p: &Upsample, x: &[f16], y: &mut [f16]) -> Result<()> {
    let (ih, iw) = (p.in_h as usize, p.in_w as usize);
    let (oh, ow) = (p.out_h() as usize, p.out_w() as usize);
    let (fy, fx) = (p.fy as usize, p.fx as usize);
    let valid = x.len() == p.c as usize * ih * iw && y.len() == p.c as usize * oh * ow && fy > 0 && fx > 0 && ih > 0 && iw > 0;
    if p.mode != ResizeMode::Nearest || !valid {
        // Bilinear, or the reference's typed error for a bad shape.
        return reference::upsample(p, x, y);
    }
    for (src, dst) in x.chunks_exact(iw).zip(y.chunks_exact_mut(fy * ow)) {
        let (first, below) = dst.split_at_mut(ow);
        for (v, out) in src.iter().zip(first.chunks_exact_mut(fx)) {
            out.fill(f16::from_f32(v.to_f32()));
        }
        for row in below.chunks_exact_mut(ow) {
            row.copy_from_slice(first);
        }
    }
    Ok(())
}
