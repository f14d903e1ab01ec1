//! Image resampling to the network resolution, consistent with
//! [`IndexIntrinsics::scaled_to`](super::camera::IndexIntrinsics::scaled_to).
//!
//! Both use continuous coordinates in which source pixel `u` covers `[u, u+1)`;
//! resizing `W → W'` maps continuous `ξ` to `ξ·W'/W`. Per axis:
//! - shrinking (`W' ≤ W`): *area* averaging — target pixel `u'` is the exact mean of
//!   the source over `[u'·W/W', (u'+1)·W/W')`, partial pixels weighted by overlap;
//! - enlarging (`W' > W`): *bilinear* interpolation at the source position of the
//!   target pixel centre, `x = (u' + 0.5)·W/W' − 0.5` (clamped to the image).
//!
//! The two axes are resampled separably, in `f32`, and rounded once to 8 bits.

/// Source taps and weights (summing to 1) for each target pixel along one axis.
fn axis_taps(src: usize, dst: usize) -> Vec<Vec<(usize, f32)>> {
    let scale = src as f64 / dst as f64;
    (0..dst)
        .map(|i| {
            if dst <= src {
                let (a, b) = (i as f64 * scale, (i + 1) as f64 * scale);
                let mut taps = Vec::new();
                let mut j = a.floor() as usize;
                while (j as f64) < b && j < src {
                    let overlap = (b.min(j as f64 + 1.0) - a.max(j as f64)).max(0.0);
                    if overlap > 0.0 {
                        taps.push((j, (overlap / scale) as f32));
                    }
                    j += 1;
                }
                taps
            } else {
                let x = ((i as f64 + 0.5) * scale - 0.5).clamp(0.0, (src - 1) as f64);
                let j = (x.floor() as usize).min(src - 1);
                let f = x - j as f64;
                if j + 1 < src && f > 0.0 {
                    vec![(j, (1.0 - f) as f32), (j + 1, f as f32)]
                } else {
                    vec![(j, 1.0)]
                }
            }
        })
        .collect()
}

/// Resamples an interleaved image of `channels` channels (HWC, `f32`) from `w × h`
/// to `dw × dh`.
pub fn resize_f32(src: &[f32], w: usize, h: usize, channels: usize, dw: usize, dh: usize) -> Vec<f32> {
    assert_eq!(src.len(), w * h * channels, "buffer does not match its size");
    let tx = axis_taps(w, dw);
    let ty = axis_taps(h, dh);
    // Horizontal pass: h rows of dw pixels.
    let mut mid = vec![0f32; h * dw * channels];
    for y in 0..h {
        let row = &src[y * w * channels..(y + 1) * w * channels];
        let out = &mut mid[y * dw * channels..(y + 1) * dw * channels];
        for (x, taps) in tx.iter().enumerate() {
            for c in 0..channels {
                out[x * channels + c] = taps.iter().map(|&(j, wt)| row[j * channels + c] * wt).sum();
            }
        }
    }
    // Vertical pass.
    let mut dst = vec![0f32; dh * dw * channels];
    for (y, taps) in ty.iter().enumerate() {
        let out = &mut dst[y * dw * channels..(y + 1) * dw * channels];
        for &(j, wt) in taps {
            let row = &mid[j * dw * channels..(j + 1) * dw * channels];
            for (o, &v) in out.iter_mut().zip(row) {
                *o += v * wt;
            }
        }
    }
    dst
}

/// Resamples 8-bit RGB (HWC) from `w × h` to `dw × dh` with the core's
/// [`dpvo_core::resize::resize_rgb8`], so that training, `dpvo run` and the device
/// see the same bytes; identity when sizes match.
///
/// # Panics
/// When `src` does not hold `3·w·h` bytes or a size is zero (a caller bug).
pub fn resize_rgb8(src: &[u8], w: usize, h: usize, dw: usize, dh: usize) -> Vec<u8> {
    let mut dst = vec![0u8; dpvo_core::resize::rgb_len(dw, dh)];
    let mut scratch = vec![0f32; dpvo_core::resize::scratch_len(h, dw)];
    dpvo_core::resize::resize_rgb8(src, w, h, &mut dst, dw, dh, &mut scratch)
        .unwrap_or_else(|e| panic!("resize_rgb8 {w}x{h} -> {dw}x{dh}: {e}"));
    dst
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn area_average_is_exact_on_integer_factors() {
        // 4x2 → 2x1: each output is the mean of a 2x2 block.
        let src: Vec<f32> = vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 14.0];
        let out = resize_f32(&src, 4, 2, 1, 2, 1);
        assert_eq!(out, vec![5.0, 9.0]);
    }

    #[test]
    fn weights_sum_to_one_and_constants_survive() {
        for (s, d) in [(1241, 192), (376, 64), (64, 192), (7, 3), (3, 7), (5, 5)] {
            for taps in axis_taps(s, d) {
                let sum: f32 = taps.iter().map(|t| t.1).sum();
                assert!((sum - 1.0).abs() < 1e-5, "{s}->{d}: {sum}");
            }
        }
        let src = vec![77u8; 13 * 9 * 3];
        assert!(resize_rgb8(&src, 13, 9, 5, 4).iter().all(|&v| v == 77));
        assert!(resize_rgb8(&src, 13, 9, 30, 20).iter().all(|&v| v == 77));
    }

    #[test]
    fn a_ramp_keeps_its_centre_convention() {
        // Source value = continuous x of the pixel centre; after area downsampling by 4
        // the target pixel centre u'+0.5 maps to continuous 4(u'+0.5) in the source.
        let src: Vec<f32> = (0..16).map(|x| x as f32 + 0.5).collect();
        let out = resize_f32(&src, 16, 1, 1, 4, 1);
        for (u, v) in out.iter().enumerate() {
            assert!((v - 4.0 * (u as f32 + 0.5)).abs() < 1e-5);
        }
        let up = resize_f32(&src, 16, 1, 1, 32, 1);
        assert!((up[10] - (10.5 * 0.5)).abs() < 1e-5);
    }
}
