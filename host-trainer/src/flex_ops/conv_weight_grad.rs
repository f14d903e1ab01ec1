//! The weight gradient of a training convolution as one matrix product per
//! image: `∂W[co, (ci, ky, kx)] += Σ_p g[co, p] · x[ci, y_p + ky − pad, x_p + kx − pad]`
//! over the output pixels `p` (stride `s`: `y_p = s·oy`), i.e. `G_b · colᵀ_b`
//! with `col_b` the image's `[(ci, ky, kx), p]` patch matrix (zero outside
//! the image).
//!
//! Burn's default computes it as a convolution of the input by the output
//! gradient, batch and channels swapped: a kernel the size of the output,
//! which Flex runs through its small-channel path at a fraction of this.
//!
//! Shapes: x `[N, C_in, H, W]`, g `[N, C_out, H_out, W_out]`, result
//! `[C_out, C_in, kh, kw]`; all contiguous, row-major, f32.

use gemm::{gemm, Parallelism};
use rayon::prelude::*;

/// A square-padded convolution's geometry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvShape {
    /// Batch.
    pub n: usize,
    /// Input channels.
    pub c_in: usize,
    /// Input height.
    pub h: usize,
    /// Input width.
    pub w: usize,
    /// Output channels.
    pub c_out: usize,
    /// Kernel height.
    pub kh: usize,
    /// Kernel width.
    pub kw: usize,
    /// Stride (both axes).
    pub stride: usize,
    /// Zero padding (every side).
    pub pad: usize,
    /// Output height.
    pub h_out: usize,
    /// Output width.
    pub w_out: usize,
}

/// The patch matrix of one image, `[(ci, ky, kx), (oy, ox)]`, into `col`.
fn patches(x: &[f32], col: &mut [f32], s: ConvShape) {
    let plane_out = s.h_out * s.w_out;
    col.par_chunks_mut(plane_out).enumerate().for_each(|(row, dst)| {
        let (ci, tap) = (row / (s.kh * s.kw), row % (s.kh * s.kw));
        let (ky, kx) = (tap / s.kw, tap % s.kw);
        let plane = &x[ci * s.h * s.w..(ci + 1) * s.h * s.w];
        for (oy, d) in dst.chunks_exact_mut(s.w_out).enumerate() {
            let iy = (oy * s.stride + ky) as isize - s.pad as isize;
            if !(0..s.h as isize).contains(&iy) {
                d.fill(0.0);
                continue;
            }
            let src = &plane[iy as usize * s.w..(iy as usize + 1) * s.w];
            for (ox, v) in d.iter_mut().enumerate() {
                let ix = (ox * s.stride + kx) as isize - s.pad as isize;
                *v = if (0..s.w as isize).contains(&ix) { src[ix as usize] } else { 0.0 };
            }
        }
    });
}

/// `∂L/∂W` `[C_out, C_in, kh, kw]` of input `x` and output gradient `g`.
pub fn weight_grad(x: &[f32], g: &[f32], s: ConvShape) -> Vec<f32> {
    let taps = s.c_in * s.kh * s.kw;
    let plane_out = s.h_out * s.w_out;
    let mut dw = vec![0.0f32; s.c_out * taps];
    if plane_out == 0 || taps == 0 || s.c_out == 0 {
        return dw;
    }
    let mut col = vec![0.0f32; taps * plane_out];
    let threads = rayon::current_num_threads();
    let parallelism = if threads > 1 { Parallelism::Rayon(threads) } else { Parallelism::None };
    for b in 0..s.n {
        patches(&x[b * s.c_in * s.h * s.w..(b + 1) * s.c_in * s.h * s.w], &mut col, s);
        let gb = &g[b * s.c_out * plane_out..(b + 1) * s.c_out * plane_out];
        // SAFETY: dst is `c_out × taps` (row stride `taps`), lhs `gb` is
        // `c_out × plane_out` (row stride `plane_out`), rhs is `colᵀ`,
        // `plane_out × taps` read from `col` (`taps × plane_out`, row
        // stride `plane_out`); every index gemm forms lies inside its slice,
        // and the three do not overlap.
        unsafe {
            gemm(
                s.c_out,
                taps,
                plane_out,
                dw.as_mut_ptr(),
                1,
                taps as isize,
                b > 0,
                gb.as_ptr(),
                1,
                plane_out as isize,
                col.as_ptr(),
                plane_out as isize,
                1,
                1.0,
                1.0,
                false,
                false,
                false,
                parallelism,
            );
        }
    }
    dw
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values(n: usize, seed: usize) -> Vec<f32> {
        (0..n).map(|i| (((i + seed) * 2654435761usize % 1000) as f32) / 500.0 - 1.0).collect()
    }

    /// The sum over output pixels, written out, for strides 1 and 2, kernels
    /// 1, 3, 5 and 7, and odd sizes.
    #[test]
    fn is_the_sum_over_output_pixels() {
        for (n, c_in, h, w, c_out, k, stride) in
            [(2usize, 3usize, 7usize, 9usize, 4usize, 3usize, 1usize), (1, 2, 8, 5, 3, 7, 2), (3, 4, 5, 6, 2, 1, 2), (2, 1, 6, 7, 5, 5, 2)]
        {
            let pad = k / 2;
            let (h_out, w_out) = (h.div_ceil(stride), w.div_ceil(stride));
            let s = ConvShape { n, c_in, h, w, c_out, kh: k, kw: k, stride, pad, h_out, w_out };
            let x = values(n * c_in * h * w, 1);
            let g = values(n * c_out * h_out * w_out, 5);
            let got = weight_grad(&x, &g, s);
            for co in 0..c_out {
                for ci in 0..c_in {
                    for ky in 0..k {
                        for kx in 0..k {
                            let mut want = 0.0f64;
                            for b in 0..n {
                                for oy in 0..h_out {
                                    for ox in 0..w_out {
                                        let (iy, ix) =
                                            ((oy * stride + ky) as isize - pad as isize, (ox * stride + kx) as isize - pad as isize);
                                        if (0..h as isize).contains(&iy) && (0..w as isize).contains(&ix) {
                                            let xv = x[((b * c_in + ci) * h + iy as usize) * w + ix as usize] as f64;
                                            want += xv * g[((b * c_out + co) * h_out + oy) * w_out + ox] as f64;
                                        }
                                    }
                                }
                            }
                            let v = got[((co * c_in + ci) * k + ky) * k + kx] as f64;
                            assert!((v - want).abs() < 1e-4 * (1.0 + want.abs()), "{s:?} [{co},{ci},{ky},{kx}]: {v} vs {want}");
                        }
                    }
                }
            }
        }
    }
}
