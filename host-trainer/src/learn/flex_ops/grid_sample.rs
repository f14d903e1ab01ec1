//! Bilinear sampling of the inverse warp on f32 buffers, forward and
//! backward: `grid_sample_2d` with bilinear interpolation, border padding and
//! `align_corners = false`, computed as Burn's reference composition
//! computes it (`burn_backend::ops::modules::grid_sample`), in one pass.
//!
//! Shapes: image `[N, C, H_in, W_in]`, grid `[N, H_out, W_out, 2]` of
//! normalised `(x, y)` in `[−1, 1]`, output `[N, C, H_out, W_out]`; all
//! contiguous, row-major.
//!
//! For a grid value `g`: `ξ = (g + 1)·W_in/2 − 0.5` (pixel index, the
//! centre of pixel 0 at 0), clamped to `[0, W_in − 1]` (border padding);
//! corners `x0 = ⌊ξ⌋`, `x1 = min(x0 + 1, W_in − 1)`, `f = ξ − x0`; the output
//! is `s00·(1−fx)(1−fy) + s01·(1−fx)fy + s10·fx(1−fy) + s11·fx·fy`, summed in
//! that order. Gradients: the image's are the weights scattered back to the
//! four corners; the grid's are `∂out/∂f · W_in/2` where the clamp let `ξ`
//! through (`0 ≤ ξ ≤ W_in − 1`, the clamp's gradient), 0 elsewhere.

use rayon::prelude::*;

/// The shape of one sampling: `[N, C, H_in, W_in]` image, `H_out × W_out` grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SampleShape {
    /// Batch.
    pub n: usize,
    /// Channels.
    pub c: usize,
    /// Image height.
    pub h_in: usize,
    /// Image width.
    pub w_in: usize,
    /// Grid height.
    pub h_out: usize,
    /// Grid width.
    pub w_out: usize,
}

/// One output pixel's corners (offsets into a `[H_in, W_in]` plane) and weights.
#[derive(Debug, Clone, Copy)]
struct Tap {
    idx: [usize; 4],
    w: [f32; 4],
    fx: f32,
    fy: f32,
    /// `W_in/2` where the clamp let x through, else 0 (likewise y).
    dx: f32,
    dy: f32,
}

/// Pixel index of a normalised coordinate (`align_corners = false`), as
/// Burn's composition rounds it: `(g + 1)·(size/2) − 0.5`.
fn unnormalise(g: f32, size: usize) -> f32 {
    (g + 1.0) * (size as f32 / 2.0) - 0.5
}

fn tap(gx: f32, gy: f32, h: usize, w: usize) -> Tap {
    let (ix, iy) = (unnormalise(gx, w), unnormalise(gy, h));
    let (mx, my) = ((w - 1) as f32, (h - 1) as f32);
    let (cx, cy) = (ix.clamp(0.0, mx), iy.clamp(0.0, my));
    let (x0f, y0f) = (cx.floor(), cy.floor());
    let (fx, fy) = (cx - x0f, cy - y0f);
    let (x0, y0) = (x0f as usize, y0f as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (ox, oy) = (-fx + 1.0, -fy + 1.0);
    Tap {
        idx: [y0 * w + x0, y1 * w + x0, y0 * w + x1, y1 * w + x1],
        w: [ox * oy, ox * fy, fx * oy, fx * fy],
        fx,
        fy,
        dx: if (0.0..=mx).contains(&ix) { w as f32 / 2.0 } else { 0.0 },
        dy: if (0.0..=my).contains(&iy) { h as f32 / 2.0 } else { 0.0 },
    }
}

fn taps(grid: &[f32], s: SampleShape, n: usize) -> impl Iterator<Item = Tap> + '_ {
    let hw = s.h_out * s.w_out;
    grid[2 * n * hw..2 * (n + 1) * hw].chunks_exact(2).map(move |g| tap(g[0], g[1], s.h_in, s.w_in))
}

/// The sampled image `[N, C, H_out, W_out]`.
pub fn forward(image: &[f32], grid: &[f32], s: SampleShape) -> Vec<f32> {
    let (plane_in, plane_out) = (s.h_in * s.w_in, s.h_out * s.w_out);
    let mut out = vec![0.0f32; s.n * s.c * plane_out];
    if plane_in == 0 {
        return out;
    }
    out.par_chunks_mut((s.c * plane_out).max(1)).enumerate().for_each(|(n, o)| {
        let img = &image[n * s.c * plane_in..(n + 1) * s.c * plane_in];
        for (p, t) in taps(grid, s, n).enumerate() {
            for c in 0..s.c {
                let v = &img[c * plane_in..(c + 1) * plane_in];
                o[c * plane_out + p] = v[t.idx[0]] * t.w[0] + v[t.idx[1]] * t.w[1] + v[t.idx[2]] * t.w[2] + v[t.idx[3]] * t.w[3];
            }
        }
    });
    out
}

/// The gradients `(image [N, C, H_in, W_in], grid [N, H_out, W_out, 2])` of
/// the output gradient `grad` (`[N, C, H_out, W_out]`).
pub fn backward(image: &[f32], grid: &[f32], grad: &[f32], s: SampleShape) -> (Vec<f32>, Vec<f32>) {
    let (plane_in, plane_out) = (s.h_in * s.w_in, s.h_out * s.w_out);
    let mut g_image = vec![0.0f32; s.n * s.c * plane_in];
    let mut g_grid = vec![0.0f32; s.n * 2 * plane_out];
    if plane_in == 0 {
        return (g_image, g_grid);
    }
    g_image.par_chunks_mut((s.c * plane_in).max(1)).zip(g_grid.par_chunks_mut((2 * plane_out).max(1))).enumerate().for_each(
        |(n, (gi, gg))| {
            let img = &image[n * s.c * plane_in..(n + 1) * s.c * plane_in];
            let gr = &grad[n * s.c * plane_out..(n + 1) * s.c * plane_out];
            for (p, t) in taps(grid, s, n).enumerate() {
                let (mut dfx, mut dfy) = (0.0f32, 0.0f32);
                for c in 0..s.c {
                    let v = &img[c * plane_in..(c + 1) * plane_in];
                    let g = gr[c * plane_out + p];
                    let gic = &mut gi[c * plane_in..(c + 1) * plane_in];
                    for k in 0..4 {
                        gic[t.idx[k]] += g * t.w[k];
                    }
                    let [s00, s01, s10, s11] = t.idx.map(|i| v[i]);
                    dfx += g * ((s10 - s00) * (1.0 - t.fy) + (s11 - s01) * t.fy);
                    dfy += g * ((s01 - s00) * (1.0 - t.fx) + (s11 - s10) * t.fx);
                }
                gg[2 * p] = dfx * t.dx;
                gg[2 * p + 1] = dfy * t.dy;
            }
        },
    );
    (g_image, g_grid)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shape() -> SampleShape {
        SampleShape { n: 2, c: 3, h_in: 5, w_in: 7, h_out: 4, w_out: 6 }
    }

    fn values(n: usize, seed: usize) -> Vec<f32> {
        (0..n).map(|i| (((i + seed) * 2654435761usize % 1000) as f32) / 1000.0).collect()
    }

    /// Grid values spread over and past `[−1, 1]`, so that the border clamp is exercised.
    fn grid(s: SampleShape) -> Vec<f32> {
        values(s.n * s.h_out * s.w_out * 2, 7).iter().map(|v| v * 2.6 - 1.3).collect()
    }

    #[test]
    fn samples_pixel_centres_exactly() {
        let s = SampleShape { n: 1, c: 1, h_in: 3, w_in: 4, h_out: 3, w_out: 4 };
        let img = values(12, 1);
        let g: Vec<f32> =
            (0..12).flat_map(|i| [2.0 * ((i % 4) as f32 + 0.5) / 4.0 - 1.0, 2.0 * ((i / 4) as f32 + 0.5) / 3.0 - 1.0]).collect();
        let out = forward(&img, &g, s);
        for (a, b) in out.iter().zip(&img) {
            assert!((a - b).abs() < 1e-6, "{a} vs {b}");
        }
    }

    /// Central differences of `⟨out, r⟩` against both analytic gradients, on
    /// grid values off the kinks (pixel boundaries and the clamp's ends).
    #[test]
    fn gradients_match_finite_differences() {
        let s = shape();
        let img = values(s.n * s.c * s.h_in * s.w_in, 3);
        let g = grid(s);
        let r = values(s.n * s.c * s.h_out * s.w_out, 11);
        let f = |img: &[f32], g: &[f32]| -> f64 { forward(img, g, s).iter().zip(&r).map(|(a, b)| (*a as f64) * (*b as f64)).sum() };
        let (gi, gg) = backward(&img, &g, &r, s);
        let eps = 1e-3f32;
        for i in (0..img.len()).step_by(5) {
            let (mut p, mut m) = (img.clone(), img.clone());
            p[i] += eps;
            m[i] -= eps;
            let fd = (f(&p, &g) - f(&m, &g)) / (2.0 * eps as f64);
            assert!((fd - gi[i] as f64).abs() < 2e-3, "image {i}: {fd} vs {}", gi[i]);
        }
        for i in 0..g.len() {
            let size = if i % 2 == 0 { s.w_in } else { s.h_in } as f32;
            let pix = (g[i] + 1.0) * size / 2.0 - 0.5;
            // Pixel boundaries and the clamp's ends (0 and size − 1) are integers.
            if (pix - pix.round()).abs() < 0.02 {
                continue;
            }
            let (mut p, mut m) = (g.clone(), g.clone());
            p[i] += eps;
            m[i] -= eps;
            let fd = (f(&img, &p) - f(&img, &m)) / (2.0 * eps as f64);
            assert!((fd - gg[i] as f64).abs() < 5e-3 * (1.0 + fd.abs()), "grid {i}: {fd} vs {}", gg[i]);
        }
    }
}
