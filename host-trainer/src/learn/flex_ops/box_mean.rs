//! The `k×k` box mean of the photometric loss (SSIM's local statistics and
//! the blurred levels) on f32 planes, and its adjoint.
//!
//! `y = V·H·x` per `[H, W]` plane: `H` averages each row over the window
//! `[x − k/2, x + k/2]` clipped to the image (dividing by the pixels inside,
//! Burn's `avg_pool2d` with `count_include_pad = false`), `V` likewise down
//! each column. A clipped window is still a rectangle, so this is the 2-D mean
//! over the window's pixels inside the image.
//!
//! The adjoint `xᵀ = Hᵀ·Vᵀ·g` is the backward pass: `Hᵀ` divides each output
//! by its own count and then sums the clipped window (the window is
//! symmetric), likewise `Vᵀ`.

use rayon::prelude::*;

/// Whether a pass averages (`y_i = Σ_win x / n_i`) or applies the adjoint
/// (`y_j = Σ_win x_i / n_i`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Pass {
    Mean,
    Adjoint,
}

/// `1 / n_i` for every position of a line of `len` pixels under a window of radius `r`.
fn inverse_counts(len: usize, r: usize) -> Vec<f32> {
    (0..len)
        .map(|i| {
            let lo = i.saturating_sub(r);
            let hi = (i + r).min(len - 1);
            1.0 / (hi - lo + 1) as f32
        })
        .collect()
}

/// One row pass over a `[h, w]` plane, `src` → `dst`.
fn row_pass(src: &[f32], dst: &mut [f32], w: usize, r: usize, inv: &[f32], pass: Pass, scratch: &mut Vec<f32>) {
    for (s, d) in src.chunks_exact(w).zip(dst.chunks_exact_mut(w)) {
        let line: &[f32] = match pass {
            Pass::Mean => s,
            Pass::Adjoint => {
                scratch.clear();
                scratch.extend(s.iter().zip(inv).map(|(a, b)| a * b));
                scratch
            }
        };
        for (x, out) in d.iter_mut().enumerate() {
            let lo = x.saturating_sub(r);
            let hi = (x + r).min(w - 1);
            let sum: f32 = line[lo..=hi].iter().sum();
            *out = match pass {
                Pass::Mean => sum * inv[x],
                Pass::Adjoint => sum,
            };
        }
    }
}

/// One column pass over a `[h, w]` plane, `src` → `dst` (rows added whole,
/// so the inner loop runs along contiguous memory).
fn col_pass(src: &[f32], dst: &mut [f32], w: usize, h: usize, r: usize, inv: &[f32], pass: Pass) {
    for y in 0..h {
        let lo = y.saturating_sub(r);
        let hi = (y + r).min(h - 1);
        let d = &mut dst[y * w..(y + 1) * w];
        d.fill(0.0);
        for yy in lo..=hi {
            let s = &src[yy * w..(yy + 1) * w];
            match pass {
                Pass::Mean => d.iter_mut().zip(s).for_each(|(o, v)| *o += v),
                Pass::Adjoint => d.iter_mut().zip(s).for_each(|(o, v)| *o += v * inv[yy]),
            }
        }
        if pass == Pass::Mean {
            d.iter_mut().for_each(|o| *o *= inv[y]);
        }
    }
}

/// The box mean of `k` (odd) over every `[h, w]` plane of `x` (planes
/// contiguous, row-major), or its adjoint applied to `x` (`adjoint`).
fn box_planes(x: &[f32], h: usize, w: usize, k: usize, adjoint: bool) -> Vec<f32> {
    let r = k / 2;
    let (inv_w, inv_h) = (inverse_counts(w, r), inverse_counts(h, r));
    let mut out = vec![0.0f32; x.len()];
    if h == 0 || w == 0 {
        return out;
    }
    out.par_chunks_mut(h * w).zip(x.par_chunks(h * w)).for_each_init(
        || (vec![0.0f32; h * w], Vec::with_capacity(w)),
        |(tmp, scratch), (o, s)| {
            if adjoint {
                col_pass(s, tmp, w, h, r, &inv_h, Pass::Adjoint);
                row_pass(tmp, o, w, r, &inv_w, Pass::Adjoint, scratch);
            } else {
                row_pass(s, tmp, w, r, &inv_w, Pass::Mean, scratch);
                col_pass(tmp, o, w, h, r, &inv_h, Pass::Mean);
            }
        },
    );
    out
}

/// Box mean of `k` over each `[h, w]` plane of `x`.
pub fn box_mean(x: &[f32], h: usize, w: usize, k: usize) -> Vec<f32> {
    box_planes(x, h, w, k, false)
}

/// The box mean's adjoint applied to `grad` (the input gradient of [`box_mean`]).
pub fn box_mean_adjoint(grad: &[f32], h: usize, w: usize, k: usize) -> Vec<f32> {
    box_planes(grad, h, w, k, true)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(n: usize) -> Vec<f32> {
        (0..n).map(|i| ((i * 37 % 101) as f32 - 50.0) / 17.0).collect()
    }

    /// `⟨A x, g⟩ = ⟨x, Aᵀ g⟩`: the adjoint is the transpose of the mean.
    #[test]
    fn adjoint_is_the_transpose() {
        for (h, w, k) in [(5, 7, 3), (6, 4, 5), (2, 11, 5)] {
            let x = ramp(h * w);
            let g: Vec<f32> = ramp(h * w + 3)[3..].to_vec();
            let ax = box_mean(&x, h, w, k);
            let atg = box_mean_adjoint(&g, h, w, k);
            let lhs: f64 = ax.iter().zip(&g).map(|(a, b)| (*a as f64) * (*b as f64)).sum();
            let rhs: f64 = x.iter().zip(&atg).map(|(a, b)| (*a as f64) * (*b as f64)).sum();
            assert!((lhs - rhs).abs() <= 1e-4 * (1.0 + lhs.abs()), "{h}x{w} k{k}: {lhs} vs {rhs}");
        }
    }
}
