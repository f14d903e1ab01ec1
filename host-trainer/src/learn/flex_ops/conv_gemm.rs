//! A training convolution as matrix products over each image's patch matrix
//! `col_b` `[(ci, ky, kx), p]` (`x[ci, s·oy + ky − pad, s·ox + kx − pad]` at
//! output pixel `p = (oy, ox)`, zero outside the image), with the weight
//! `W` `[C_out, (ci, ky, kx)]`:
//!
//! - forward: `y_b = W · col_b`;
//! - input gradient: `∂x_b = col2im(Wᵀ · g_b)`, the patch gradient added back
//!   onto the pixels it was read from;
//! - weight gradient: `∂W = Σ_b g_b · col_bᵀ`.
//!
//! Flex's own forward converts to NHWC and runs one product per 512-pixel
//! tile, and its input gradient is a transposed convolution; Burn's default
//! weight gradient convolves the input by an output-sized kernel, which Flex
//! runs through its small-channel path. Here each image is one product, and
//! images run in parallel for the forward and the input gradient (each
//! image's sums stay in one fixed order, so results do not depend on the
//! thread count); the weight gradient sums the images in order.
//!
//! Shapes: x `[N, C_in, H, W]`, weight `[C_out, C_in, kh, kw]`, output and
//! its gradient g `[N, C_out, H_out, W_out]`; all contiguous, row-major, f32.

use std::cell::RefCell;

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

/// Row `row` = `(ci, ky, kx)` of one image's patch matrix, `[(oy, ox)]`, into `dst`.
fn patch_row(x: &[f32], row: usize, dst: &mut [f32], s: ConvShape) {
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
}

/// The patch matrix of one image, `[(ci, ky, kx), (oy, ox)]`, into `col`, on this thread.
fn patches(x: &[f32], col: &mut [f32], s: ConvShape) {
    for (row, dst) in col.chunks_exact_mut(s.plane_out()).enumerate() {
        patch_row(x, row, dst, s);
    }
}

/// [`patches`], its rows shared among the pool's threads.
fn patches_parallel(x: &[f32], col: &mut [f32], s: ConvShape) {
    col.par_chunks_exact_mut(s.plane_out()).enumerate().for_each(|(row, dst)| patch_row(x, row, dst, s));
}

thread_local! {
    /// Each thread's patch-matrix buffer, kept between calls: a fresh
    /// multi-megabyte allocation per image is a fresh mapping whose page
    /// faults cost more than the product and serialise the threads.
    static SCRATCH: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// `f` of this thread's scratch buffer of `len` values (contents
/// unspecified); of a fresh buffer when this thread's is in use (a rayon call
/// inside `f` may run another task here).
fn with_scratch<R>(len: usize, f: impl FnOnce(&mut [f32]) -> R) -> R {
    SCRATCH.with(|cell| match cell.try_borrow_mut() {
        Ok(mut buf) => {
            if buf.len() < len {
                buf.resize(len, 0.0);
            }
            f(&mut buf[..len])
        }
        Err(_) => f(&mut vec![0.0; len]),
    })
}

impl ConvShape {
    fn taps(&self) -> usize {
        self.c_in * self.kh * self.kw
    }

    fn plane_out(&self) -> usize {
        self.h_out * self.w_out
    }

    /// A 1×1, stride-1, unpadded convolution: the image is its own patch matrix.
    fn is_pointwise(&self) -> bool {
        self.kh == 1 && self.kw == 1 && self.stride == 1 && self.pad == 0
    }
}

/// `dst` `[m, n]` = `lhs` `[m, k]` · `rhs` `[k, n]` (plus `dst` when
/// `accumulate`), each factor given by its pointer and (column, row)
/// strides, `dst` row-major.
///
/// # Safety
/// Every index `i·rs + j·cs` the three views form must lie inside their
/// allocations, and `dst` must not overlap `lhs` or `rhs`.
#[allow(clippy::too_many_arguments)]
unsafe fn product(
    m: usize,
    n: usize,
    k: usize,
    dst: *mut f32,
    accumulate: bool,
    lhs: (*const f32, isize, isize),
    rhs: (*const f32, isize, isize),
    parallelism: Parallelism,
) {
    // SAFETY: the caller's contract.
    unsafe {
        gemm(m, n, k, dst, 1, n as isize, accumulate, lhs.0, lhs.1, lhs.2, rhs.0, rhs.1, rhs.2, 1.0, 1.0, false, false, false, parallelism);
    }
}

/// The convolution of `x` by `weight` (no bias), `[N, C_out, H_out, W_out]`.
pub fn forward(x: &[f32], weight: &[f32], s: ConvShape) -> Vec<f32> {
    let (taps, plane_out, plane_in) = (s.taps(), s.plane_out(), s.c_in * s.h * s.w);
    let mut y = vec![0.0f32; s.n * s.c_out * plane_out];
    if y.is_empty() || taps == 0 {
        return y;
    }
    let col_len = if s.is_pointwise() { 0 } else { taps * plane_out };
    y.par_chunks_mut(s.c_out * plane_out).enumerate().for_each(|(b, yb)| {
        let xb = &x[b * plane_in..(b + 1) * plane_in];
        with_scratch(col_len, |col| {
            let rhs: &[f32] = if s.is_pointwise() {
                xb
            } else {
                patches(xb, col, s);
                col
            };
            // SAFETY: `yb` is `c_out × plane_out`, `weight` `c_out × taps`
            // (row stride `taps`), `rhs` `taps × plane_out` (row stride
            // `plane_out`): every index lies inside its slice, and `yb` is
            // a chunk of `y`, apart from both.
            unsafe {
                product(
                    s.c_out,
                    plane_out,
                    taps,
                    yb.as_mut_ptr(),
                    false,
                    (weight.as_ptr(), 1, taps as isize),
                    (rhs.as_ptr(), 1, plane_out as isize),
                    Parallelism::None,
                );
            }
        });
    });
    y
}

/// `∂L/∂x` `[N, C_in, H, W]` of output gradient `g` through `weight`.
pub fn input_grad(g: &[f32], weight: &[f32], s: ConvShape) -> Vec<f32> {
    let (taps, plane_out, plane_in) = (s.taps(), s.plane_out(), s.c_in * s.h * s.w);
    let mut dx = vec![0.0f32; s.n * plane_in];
    if dx.is_empty() || plane_out == 0 || s.c_out == 0 {
        return dx;
    }
    let col_len = if s.is_pointwise() { 0 } else { taps * plane_out };
    dx.par_chunks_mut(plane_in).enumerate().for_each(|(b, dxb)| {
        let gb = &g[b * s.c_out * plane_out..(b + 1) * s.c_out * plane_out];
        with_scratch(col_len, |dcol| {
            let dst: &mut [f32] = if s.is_pointwise() { &mut *dxb } else { &mut *dcol };
            // SAFETY: `dst` is `taps × plane_out`; the left factor is `Wᵀ`,
            // `taps × c_out`, read from `weight` (`c_out × taps`: column
            // stride `taps`, row stride 1); `gb` is `c_out × plane_out`
            // (row stride `plane_out`). Every index lies inside its slice,
            // and `dst` (a chunk of `dx`, or this thread's buffer) overlaps neither.
            unsafe {
                product(
                    taps,
                    plane_out,
                    s.c_out,
                    dst.as_mut_ptr(),
                    false,
                    (weight.as_ptr(), taps as isize, 1),
                    (gb.as_ptr(), 1, plane_out as isize),
                    Parallelism::None,
                );
            }
            if !s.is_pointwise() {
                col2im(dcol, dxb, s);
            }
        });
    });
    dx
}

/// Adds the patch gradient `dcol` `[(ci, ky, kx), (oy, ox)]` onto the pixels
/// of one image's gradient `dx` `[C_in, H, W]` that the patches read.
fn col2im(dcol: &[f32], dx: &mut [f32], s: ConvShape) {
    let (plane_out, taps_per_channel) = (s.plane_out(), s.kh * s.kw);
    for (ci, plane) in dx.chunks_exact_mut(s.h * s.w).enumerate() {
        for tap in 0..taps_per_channel {
            let (ky, kx) = (tap / s.kw, tap % s.kw);
            let row = &dcol[(ci * taps_per_channel + tap) * plane_out..][..plane_out];
            for (oy, src) in row.chunks_exact(s.w_out).enumerate() {
                let iy = (oy * s.stride + ky) as isize - s.pad as isize;
                if !(0..s.h as isize).contains(&iy) {
                    continue;
                }
                let dst = &mut plane[iy as usize * s.w..(iy as usize + 1) * s.w];
                for (ox, v) in src.iter().enumerate() {
                    let ix = (ox * s.stride + kx) as isize - s.pad as isize;
                    if (0..s.w as isize).contains(&ix) {
                        dst[ix as usize] += v;
                    }
                }
            }
        }
    }
}

/// `∂L/∂W` `[C_out, C_in, kh, kw]` of input `x` and output gradient `g`.
pub fn weight_grad(x: &[f32], g: &[f32], s: ConvShape) -> Vec<f32> {
    let (taps, plane_out, plane_in) = (s.taps(), s.plane_out(), s.c_in * s.h * s.w);
    let mut dw = vec![0.0f32; s.c_out * taps];
    if plane_out == 0 || taps == 0 || s.c_out == 0 {
        return dw;
    }
    let threads = rayon::current_num_threads();
    let parallelism = if threads > 1 { Parallelism::Rayon(threads) } else { Parallelism::None };
    let col_len = if s.is_pointwise() { 0 } else { taps * plane_out };
    with_scratch(col_len, |col| {
        for b in 0..s.n {
            let xb = &x[b * plane_in..(b + 1) * plane_in];
            let rhs: &[f32] = if s.is_pointwise() {
                xb
            } else {
                patches_parallel(xb, col, s);
                col
            };
            let gb = &g[b * s.c_out * plane_out..(b + 1) * s.c_out * plane_out];
            // SAFETY: `dw` is `c_out × taps`; `gb` is `c_out × plane_out`
            // (row stride `plane_out`); the right factor is `rhsᵀ`,
            // `plane_out × taps`, read from `rhs` (`taps × plane_out`:
            // column stride `plane_out`, row stride 1). Every index lies
            // inside its slice, and `dw` overlaps neither.
            unsafe {
                product(
                    s.c_out,
                    taps,
                    plane_out,
                    dw.as_mut_ptr(),
                    b > 0,
                    (gb.as_ptr(), 1, plane_out as isize),
                    (rhs.as_ptr(), plane_out as isize, 1),
                    parallelism,
                );
            }
        }
    });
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
