//! Nearest-neighbour upsampling by integer factors, bit-identical to
//! [`reference::upsample`] and portable.
//!
//! The reference computes source coordinates and converts for every output
//! pixel. Here each input value goes through the reference's f16 → f32 → f16
//! round trip once (`half`'s slice conversions: F16C eight at a time where
//! the build has it, the same instruction as the scalar conversion), is
//! repeated `fx` times across, and each finished output row is copied
//! `fy − 1` times down (`fy · fx` outputs per conversion). Bilinear modes run
//! the reference.

use half::f16;
use half::slice::HalfFloatSliceExt;

use super::super::{reference, ResizeMode, Upsample};
use crate::error::Result;

/// Input values converted at once (1 KiB of f32 on the stack).
const CHUNK: usize = 256;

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
    let mut wide = [0f32; CHUNK];
    let mut back = [f16::ZERO; CHUNK];
    for (src, dst) in x.chunks_exact(iw).zip(y.chunks_exact_mut(fy * ow)) {
        let (first, below) = dst.split_at_mut(ow);
        for (part, out) in src.chunks(CHUNK).zip(first.chunks_mut(CHUNK * fx)) {
            let n = part.len();
            part.convert_to_f32_slice(&mut wide[..n]);
            back[..n].convert_from_f32_slice(&wide[..n]);
            if fx == 2 {
                for (&v, pair) in back[..n].iter().zip(out.chunks_exact_mut(2)) {
                    pair[0] = v;
                    pair[1] = v;
                }
            } else {
                for (&v, run) in back[..n].iter().zip(out.chunks_exact_mut(fx)) {
                    run.fill(v);
                }
            }
        }
        for row in below.chunks_exact_mut(ow) {
            row.copy_from_slice(first);
        }
    }
    Ok(())
}
