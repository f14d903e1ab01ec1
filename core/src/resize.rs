//! Resampling 8-bit RGB frames to the network resolution, on the device.
//!
//! A camera rarely delivers the network's resolution, so the conversion from
//! the sensor's frame to the bytes DepthNet and PoseNet see belongs to the
//! core: the host trainer, `dpvo run` and the device all call this one
//! function, and so train on and infer from the same bytes.
//!
//! # Convention
//!
//! Continuous image coordinates in which pixel `u` covers `[u, u+1)` (its
//! centre is `u + 0.5`); resizing `W → W'` maps continuous `ξ` to `ξ·W'/W`,
//! which is how the intrinsics scale (`fx' = fx·W'/W`,
//! `cx' = (cx + 0.5)·W'/W − 0.5`). Per axis:
//! - shrinking (`W' ≤ W`): **area** averaging — target pixel `u'` is the exact
//!   mean of the source over `[u'·W/W', (u'+1)·W/W')`, partial pixels weighted
//!   by their overlap (no aliasing of the fine texture the losses rely on);
//! - enlarging (`W' > W`): **bilinear** interpolation at the source position of
//!   the target pixel centre, `x = (u' + 0.5)·W/W' − 0.5`, clamped to the image.
//!
//! # Arithmetic (fixed, so every caller gets the same bits)
//!
//! Tap weights are computed in f64 and rounded to f32. The horizontal pass
//! writes, per source row, target pixel and channel, `Σ_taps src·w` in f32
//! (taps left to right, unfused multiply then add, starting from +0.0) into
//! the caller's scratch; the vertical pass then does the same over rows (taps
//! top to bottom). Each result is rounded half away from zero and clamped to
//! `[0, 255]`. Equal sizes copy the bytes unchanged.

use crate::error::{Error, Result};

/// Bytes of an interleaved RGB frame of `w × h`; `None` when that overflows
/// a `usize` (a camera size from outside, on a 32-bit target).
pub const fn checked_rgb_len(w: usize, h: usize) -> Option<usize> {
    match w.checked_mul(h) {
        Some(n) => n.checked_mul(3),
        None => None,
    }
}

/// [`checked_rgb_len`], saturated: an overflowing size gives `usize::MAX`,
/// which no buffer matches, so the length checks refuse it.
pub const fn rgb_len(w: usize, h: usize) -> usize {
    match checked_rgb_len(w, h) {
        Some(n) => n,
        None => usize::MAX,
    }
}

/// f32 scratch elements [`resize_rgb8`] needs: `3 · src_h · dst_w`; `None`
/// when that overflows a `usize`.
pub const fn checked_scratch_len(src_h: usize, dst_w: usize) -> Option<usize> {
    checked_rgb_len(src_h, dst_w)
}

/// [`checked_scratch_len`], saturated as [`rgb_len`] is.
pub const fn scratch_len(src_h: usize, dst_w: usize) -> usize {
    rgb_len(src_h, dst_w)
}

/// The `k`-th source tap of target pixel `i` along an axis `src → dst`:
/// `(source index, weight)`, or `None` past the last tap. At most
/// `ceil(src/dst) + 1` taps exist for shrinking and 2 for enlarging.
fn tap(src: usize, dst: usize, i: usize, k: usize) -> Option<(usize, f32)> {
    let scale = src as f64 / dst as f64;
    if dst <= src {
        let a = i as f64 * scale;
        let b = (i + 1) as f64 * scale;
        let j = libm::floor(a) as usize + k;
        if j >= src || j as f64 >= b {
            return None;
        }
        let lo = if a > j as f64 { a } else { j as f64 };
        let hi = if b < (j + 1) as f64 { b } else { (j + 1) as f64 };
        Some((j, ((hi - lo) / scale) as f32))
    } else {
        let mut x = (i as f64 + 0.5) * scale - 0.5;
        if x < 0.0 {
            x = 0.0;
        }
        let last = (src - 1) as f64;
        if x > last {
            x = last;
        }
        let j = libm::floor(x) as usize;
        let f = x - j as f64;
        match k {
            0 if j + 1 < src && f > 0.0 => Some((j, (1.0 - f) as f32)),
            0 => Some((j, 1.0)),
            1 if j + 1 < src && f > 0.0 => Some((j + 1, f as f32)),
            _ => None,
        }
    }
}

/// Resamples interleaved RGB `src` (`src_w × src_h`) into `dst`
/// (`dst_w × dst_h`), with `scratch` of [`scratch_len`]`(src_h, dst_w)` f32
/// (or more). See the module docs for the convention and the arithmetic.
///
/// Errors: [`Error::BadLength`] when a size is zero or a buffer's length does
/// not match its size.
pub fn resize_rgb8(src: &[u8], src_w: usize, src_h: usize, dst: &mut [u8], dst_w: usize, dst_h: usize, scratch: &mut [f32]) -> Result<()> {
    if src_w == 0 || src_h == 0 || dst_w == 0 || dst_h == 0 {
        return Err(Error::BadLength("resize: zero size"));
    }
    if src.len() != rgb_len(src_w, src_h) {
        return Err(Error::BadLength("resize: src"));
    }
    if dst.len() != rgb_len(dst_w, dst_h) {
        return Err(Error::BadLength("resize: dst"));
    }
    if (src_w, src_h) == (dst_w, dst_h) {
        dst.copy_from_slice(src);
        return Ok(());
    }
    let mid_len = scratch_len(src_h, dst_w);
    let Some(mid) = scratch.get_mut(..mid_len) else {
        return Err(Error::BadLength("resize: scratch"));
    };
    for y in 0..src_h {
        let row = &src[y * 3 * src_w..(y + 1) * 3 * src_w];
        let out = &mut mid[y * 3 * dst_w..(y + 1) * 3 * dst_w];
        for x in 0..dst_w {
            let mut acc = [0f32; 3];
            let mut k = 0;
            while let Some((j, w)) = tap(src_w, dst_w, x, k) {
                for (c, a) in acc.iter_mut().enumerate() {
                    *a += f32::from(row[3 * j + c]) * w;
                }
                k += 1;
            }
            out[3 * x..3 * x + 3].copy_from_slice(&acc);
        }
    }
    for y in 0..dst_h {
        let out = &mut dst[y * 3 * dst_w..(y + 1) * 3 * dst_w];
        for (i, o) in out.iter_mut().enumerate() {
            let mut acc = 0f32;
            let mut k = 0;
            while let Some((j, w)) = tap(src_h, dst_h, y, k) {
                acc += mid[j * 3 * dst_w + i] * w;
                k += 1;
            }
            *o = libm::roundf(acc).clamp(0.0, 255.0) as u8;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn weights(src: usize, dst: usize, i: usize) -> f64 {
        (0..).map_while(|k| tap(src, dst, i, k)).map(|(_, w)| f64::from(w)).sum()
    }

    #[test]
    fn tap_weights_sum_to_one() {
        for (s, d) in [(1241, 192), (376, 64), (64, 192), (7, 3), (3, 7), (5, 5), (1, 4), (4, 1)] {
            for i in 0..d {
                let sum = weights(s, d, i);
                assert!((sum - 1.0).abs() < 1e-5, "{s}->{d} pixel {i}: {sum}");
            }
        }
    }

    #[test]
    fn integer_factor_shrink_is_the_block_mean() {
        // 4x2 gray ramp (replicated to RGB) → 2x1: each output is a 2x2 mean.
        let vals = [0u8, 2, 4, 6, 8, 10, 12, 14];
        let src: [u8; 24] = core::array::from_fn(|i| vals[i / 3]);
        let mut dst = [0u8; 6];
        let mut scratch = [0f32; 12];
        resize_rgb8(&src, 4, 2, &mut dst, 2, 1, &mut scratch).unwrap();
        assert_eq!(dst, [5, 5, 5, 9, 9, 9]);
    }

    #[test]
    fn constants_survive_and_bad_lengths_are_errors() {
        let src = [77u8; 3 * 13 * 9];
        let mut scratch = [0f32; 3 * 9 * 30];
        let mut small = [0u8; 3 * 5 * 4];
        resize_rgb8(&src, 13, 9, &mut small, 5, 4, &mut scratch).unwrap();
        assert!(small.iter().all(|&v| v == 77));
        let mut big = [0u8; 3 * 30 * 20];
        resize_rgb8(&src, 13, 9, &mut big, 30, 20, &mut scratch).unwrap();
        assert!(big.iter().all(|&v| v == 77));
        assert_eq!(resize_rgb8(&src[1..], 13, 9, &mut small, 5, 4, &mut scratch), Err(Error::BadLength("resize: src")));
        assert_eq!(resize_rgb8(&src, 13, 9, &mut small, 5, 4, &mut scratch[..10]), Err(Error::BadLength("resize: scratch")));
        assert_eq!(resize_rgb8(&src, 13, 9, &mut small, 0, 4, &mut scratch), Err(Error::BadLength("resize: zero size")));
        // A size whose byte count overflows is refused, not wrapped or panicked on.
        assert_eq!(checked_rgb_len(usize::MAX / 2, 2), None);
        assert_eq!(checked_scratch_len(usize::MAX, 1), None);
        assert_eq!(rgb_len(usize::MAX / 2, 2), usize::MAX);
        assert_eq!(resize_rgb8(&src, usize::MAX / 2, 2, &mut small, 5, 4, &mut scratch), Err(Error::BadLength("resize: src")));
    }
}
