//! The convolution's register blocks ([`super::x86_64`]), accumulated in
//! registers over the staged taps, one fused multiply-add per tap and
//! element. Two families:
//!
//! - **column blocks** ([`block_taps`], [`add_block`]): `CO` output channels
//!   × `V` vectors of consecutive columns; each tap loads the inputs and
//!   broadcasts one weight per channel. The shapes a build chooses from are
//!   [`Shape`]'s variants.
//! - **channel lanes** ([`lane_taps`], [`add_lanes`]): `P` pixels × 16 output
//!   channels in lanes; each tap loads the packed weights and broadcasts one
//!   input per pixel, so a row needs no padded columns.
//!
//! Both run on 8-lane `ymm` ([`Ymm`]) or, in builds with AVX-512F
//! (`RUSTFLAGS="-C target-feature=+avx512f"`), 16-lane `zmm` vectors
//! ([`Zmm`]). The lane width changes which outputs share a register, never
//! the order of any element's additions, so every build gives the
//! reference's bits. In `ymm`, 16 registers hold at most 12 accumulators
//! besides one tap's vectors and a broadcast; in `zmm`, 32 hold 24.

#![allow(unsafe_code)]

use core::arch::x86_64::{__m256, _mm256_fmadd_ps, _mm256_loadu_ps, _mm256_set1_ps, _mm256_storeu_ps};
#[cfg(target_feature = "avx512f")]
use core::arch::x86_64::{__m512, _mm512_fmadd_ps, _mm512_loadu_ps, _mm512_set1_ps, _mm512_storeu_ps};
use core::ops::Range;

/// Widest and tallest kernel (the per-tap column and per-row tables).
pub(super) const MAX_K: usize = 11;

/// Where a layer's staged rows, weights and partial sums lie.
#[derive(Clone, Copy)]
pub(super) struct Layout {
    /// Output columns rounded up to 8 (the partial sums' row length).
    pub cols: usize,
    /// Staged values of one input row (`s` phases of `cols + kw` values).
    pub row_len: usize,
    /// `cin · kh · kw`: one output channel's weights.
    pub taps: usize,
    /// Per tap column `kx`: where column 0 reads it in a staged row, phase
    /// `kx % s` then index `kx / s` (precomputed: no division per tap).
    pub offs: [usize; MAX_K],
}

/// The part of the reduction one pass of [`block_taps`] adds: staged
/// channels `ci0 .. ci0 + gn` (stage slots `0 .. gn`), kernel rows `ky`,
/// kernel row `ky` staged at `rows[ky]` (< `kh · row_len`) in its channel's slot.
pub(super) struct Reduction {
    pub ci0: usize,
    pub gn: usize,
    pub ky: Range<usize>,
    pub rows: [usize; MAX_K],
    pub kh: usize,
    pub kw: usize,
}

/// A vector register of f32 lanes.
pub(super) trait Lanes {
    /// The register type.
    type V: Copy;
    /// Lanes per register.
    const N: usize;
    /// All lanes zero.
    fn zero() -> Self::V;
    /// `w` in every lane.
    fn splat(w: f32) -> Self::V;
    /// `w · x + a` rounded once per lane.
    fn fma(w: Self::V, x: Self::V, a: Self::V) -> Self::V;
    /// # Safety
    /// `p .. p + N` must be readable.
    unsafe fn load(p: *const f32) -> Self::V;
    /// # Safety
    /// `p .. p + N` must be writable.
    unsafe fn store(p: *mut f32, v: Self::V);
}

/// `impl Lanes` for a register type from its intrinsics.
macro_rules! lanes_impl {
    ($name:ident, $v:ty, $n:literal, $set1:ident, $fma:ident, $load:ident, $store:ident) => {
        impl Lanes for $name {
            type V = $v;
            const N: usize = $n;
            #[inline(always)]
            fn zero() -> $v {
                Self::splat(0.0)
            }
            #[inline(always)]
            fn splat(w: f32) -> $v {
                // SAFETY: this module is compiled only where the register's
                // features are enabled for the whole build (`cfg(target_feature)`).
                unsafe { $set1(w) }
            }
            #[inline(always)]
            fn fma(w: $v, x: $v, a: $v) -> $v {
                // SAFETY: as for `splat`.
                unsafe { $fma(w, x, a) }
            }
            #[inline(always)]
            unsafe fn load(p: *const f32) -> $v {
                // SAFETY: the caller keeps `p .. p + N` readable.
                unsafe { $load(p) }
            }
            #[inline(always)]
            unsafe fn store(p: *mut f32, v: $v) {
                // SAFETY: the caller keeps `p .. p + N` writable.
                unsafe { $store(p, v) }
            }
        }
    };
}

/// 8 lanes in a `ymm` register (AVX + FMA).
pub(super) struct Ymm;
lanes_impl!(Ymm, __m256, 8, _mm256_set1_ps, _mm256_fmadd_ps, _mm256_loadu_ps, _mm256_storeu_ps);

/// 16 lanes in a `zmm` register (AVX-512F).
#[cfg(target_feature = "avx512f")]
pub(super) struct Zmm;
#[cfg(target_feature = "avx512f")]
lanes_impl!(Zmm, __m512, 16, _mm512_set1_ps, _mm512_fmadd_ps, _mm512_loadu_ps, _mm512_storeu_ps);

/// Register-block shapes of an AVX2 build: channels × columns.
#[cfg(not(target_feature = "avx512f"))]
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum Shape {
    /// 6 × 16: 12 accumulators, 8 loads per 12 FMAs.
    C6x16,
    /// 4 × 16: 8 accumulators.
    C4x16,
    /// 2 × 32: 8 accumulators, for two-channel remainders.
    C2x32,
    /// 1 × 64: 8 accumulators (one-channel heads, the DE modules' spatial attention).
    C1x64,
}

#[cfg(not(target_feature = "avx512f"))]
impl Shape {
    /// Candidates with their throughput relative to [`Shape::C6x16`]
    /// (4 × 16 measured equal within this machine's noise; the others estimated).
    pub const ALL: [(Shape, usize); 4] = [(Shape::C6x16, 100), (Shape::C4x16, 100), (Shape::C2x32, 85), (Shape::C1x64, 80)];

    /// Output channels per block.
    pub fn co(self) -> usize {
        match self {
            Shape::C6x16 => 6,
            Shape::C4x16 => 4,
            Shape::C2x32 => 2,
            Shape::C1x64 => 1,
        }
    }

    /// Output columns per block.
    pub fn px(self) -> usize {
        match self {
            Shape::C6x16 | Shape::C4x16 => 16,
            Shape::C2x32 => 32,
            Shape::C1x64 => 64,
        }
    }
}

/// Register-block shapes of an AVX-512 build: channels × columns.
#[cfg(target_feature = "avx512f")]
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum Shape {
    /// 6 × 64: 24 accumulators, 10 loads per 24 FMAs.
    C6x64,
    /// 8 × 32: 16 accumulators, for rows of 32–63 columns.
    C8x32,
    /// 4 × 64: 16 accumulators, for 4-, 8- and 16-channel layers.
    C4x64,
    /// 1 × 128: 8 accumulators (one-channel heads, the DE modules' spatial attention).
    C1x128,
}

#[cfg(target_feature = "avx512f")]
impl Shape {
    /// Candidates with their throughput relative to [`Shape::C6x64`] (estimated).
    pub const ALL: [(Shape, usize); 4] = [(Shape::C6x64, 100), (Shape::C8x32, 100), (Shape::C4x64, 95), (Shape::C1x128, 85)];

    /// Output channels per block.
    pub fn co(self) -> usize {
        match self {
            Shape::C6x64 => 6,
            Shape::C8x32 => 8,
            Shape::C4x64 => 4,
            Shape::C1x128 => 1,
        }
    }

    /// Output columns per block.
    pub fn px(self) -> usize {
        match self {
            Shape::C6x64 | Shape::C4x64 => 64,
            Shape::C8x32 => 32,
            Shape::C1x128 => 128,
        }
    }
}

impl Shape {
    /// The shape with the least padded work per throughput for `n` channels
    /// of `cols` (8-aligned) columns. Columns past the last whole block run
    /// in narrower blocks of the same channels, counted at 4/5 speed.
    pub fn best(n: usize, cols: usize) -> Shape {
        let cost = |(s, speed): (Shape, usize)| {
            let (whole, rest) = (cols / s.px() * s.px(), cols % s.px());
            n.div_ceil(s.co()) * s.co() * (whole * 4 + rest * 5) * 100 / speed
        };
        let mut best = Shape::ALL[0];
        for s in Shape::ALL {
            if cost(s) < cost(best) {
                best = s;
            }
        }
        best.0
    }
}

/// Adds a block of `shape`'s channels at columns `c0 .. c0 + shape.px()`
/// (fewer at the row's end: 8 columns at a time) to `accb`.
#[cfg(not(target_feature = "avx512f"))]
pub(super) fn add_block(shape: Shape, l: &Layout, k: &Reduction, stage: &[f32], wb: &[f32], accb: &mut [f32], c0: usize) {
    macro_rules! run {
        ($co:literal, $v:literal) => {
            if c0 + shape.px() <= l.cols {
                taps::<Ymm, $co, $v>(l, k, stage, wb, accb, c0);
            } else {
                for c in (c0..l.cols).step_by(8) {
                    taps::<Ymm, $co, 1>(l, k, stage, wb, accb, c);
                }
            }
        };
    }
    match shape {
        Shape::C6x16 => run!(6, 2),
        Shape::C4x16 => run!(4, 2),
        Shape::C2x32 => run!(2, 4),
        Shape::C1x64 => run!(1, 8),
    }
}

/// Adds a block of `shape`'s channels at columns `c0 .. c0 + shape.px()`
/// (fewer at the row's end: 16 columns at a time, then 8) to `accb`.
#[cfg(target_feature = "avx512f")]
pub(super) fn add_block(shape: Shape, l: &Layout, k: &Reduction, stage: &[f32], wb: &[f32], accb: &mut [f32], c0: usize) {
    macro_rules! run {
        ($co:literal, $v:literal) => {
            if c0 + shape.px() <= l.cols {
                taps::<Zmm, $co, $v>(l, k, stage, wb, accb, c0);
            } else {
                let mut c = c0;
                while c + 16 <= l.cols {
                    taps::<Zmm, $co, 1>(l, k, stage, wb, accb, c);
                    c += 16;
                }
                if c < l.cols {
                    taps::<Ymm, $co, 1>(l, k, stage, wb, accb, c);
                }
            }
        };
    }
    match shape {
        Shape::C6x64 => run!(6, 4),
        Shape::C8x32 => run!(8, 2),
        Shape::C4x64 => run!(4, 4),
        Shape::C1x128 => run!(1, 8),
    }
}

/// Output channels per channel-lane block: two `ymm` or one `zmm` vector.
pub(super) const LANE_BLOCK: usize = 16;

/// This build's widest vectors.
#[cfg(not(target_feature = "avx512f"))]
type Widest = Ymm;
/// This build's widest vectors.
#[cfg(target_feature = "avx512f")]
type Widest = Zmm;

/// Pixels per channel-lane block (12 accumulators).
#[cfg(not(target_feature = "avx512f"))]
const LANE_PIXELS: usize = 6;
/// Pixels per channel-lane block (12 accumulators).
#[cfg(target_feature = "avx512f")]
const LANE_PIXELS: usize = 12;

/// The channel-lane register blocks of one output row for one block of
/// [`LANE_BLOCK`] channels: the staged channels' taps added to `acct`
/// (`acct[c·16 + j]`: column `c`, channel `j`; `out_w` columns), the
/// weights `wp` packed tap-major (`wp[t·16 + j]`, `t` over `cin·kh·kw`).
/// Each vector holds 8 or 16 output channels of one pixel and every input
/// value is broadcast, so rows of any width are computed without padded
/// columns.
pub(super) fn add_lanes(l: &Layout, k: &Reduction, stage: &[f32], wp: &[f32], acct: &mut [f32], out_w: usize) {
    // Whole blocks of `LANE_PIXELS`; a remainder under half a block is merged
    // with the last whole block and the two split evenly, so that no block
    // has fewer than half the accumulators (13 columns: 6 + 4 + 3, not 6 + 6 + 1).
    let (whole, rem) = (out_w / LANE_PIXELS, out_w % LANE_PIXELS);
    let (whole, tail) = if rem > 0 && rem < LANE_PIXELS / 2 && whole > 0 {
        (whole - 1, [(LANE_PIXELS + rem).div_ceil(2), (LANE_PIXELS + rem) / 2])
    } else {
        (whole, [rem, 0])
    };
    let mut c0 = 0;
    for _ in 0..whole {
        lanes_of(LANE_PIXELS, l, k, stage, wp, acct, c0);
        c0 += LANE_PIXELS;
    }
    for p in tail.into_iter().filter(|&p| p > 0) {
        lanes_of(p, l, k, stage, wp, acct, c0);
        c0 += p;
    }
}

/// [`lanes`] for a run-time pixel count `p` (1 ..= [`LANE_PIXELS`]).
#[cfg(not(target_feature = "avx512f"))]
fn lanes_of(p: usize, l: &Layout, k: &Reduction, stage: &[f32], wp: &[f32], acct: &mut [f32], c0: usize) {
    match p {
        1 => lanes::<1>(l, k, stage, wp, acct, c0),
        2 => lanes::<2>(l, k, stage, wp, acct, c0),
        3 => lanes::<3>(l, k, stage, wp, acct, c0),
        4 => lanes::<4>(l, k, stage, wp, acct, c0),
        5 => lanes::<5>(l, k, stage, wp, acct, c0),
        _ => lanes::<6>(l, k, stage, wp, acct, c0),
    }
}

/// [`lanes`] for a run-time pixel count `p` (1 ..= [`LANE_PIXELS`]).
#[cfg(target_feature = "avx512f")]
fn lanes_of(p: usize, l: &Layout, k: &Reduction, stage: &[f32], wp: &[f32], acct: &mut [f32], c0: usize) {
    match p {
        1 => lanes::<1>(l, k, stage, wp, acct, c0),
        2 => lanes::<2>(l, k, stage, wp, acct, c0),
        3 => lanes::<3>(l, k, stage, wp, acct, c0),
        4 => lanes::<4>(l, k, stage, wp, acct, c0),
        5 => lanes::<5>(l, k, stage, wp, acct, c0),
        6 => lanes::<6>(l, k, stage, wp, acct, c0),
        7 => lanes::<7>(l, k, stage, wp, acct, c0),
        8 => lanes::<8>(l, k, stage, wp, acct, c0),
        9 => lanes::<9>(l, k, stage, wp, acct, c0),
        10 => lanes::<10>(l, k, stage, wp, acct, c0),
        11 => lanes::<11>(l, k, stage, wp, acct, c0),
        _ => lanes::<12>(l, k, stage, wp, acct, c0),
    }
}

/// [`lane_taps`] in this build's widest vectors, the kernel width as a
/// constant where it is 3.
#[inline(always)]
fn lanes<const P: usize>(l: &Layout, k: &Reduction, stage: &[f32], wp: &[f32], acct: &mut [f32], c0: usize) {
    const U: usize = LANE_BLOCK / <Widest as Lanes>::N;
    if k.kw == 3 {
        lane_taps::<Widest, P, U, 3>(l, k, stage, wp, acct, c0)
    } else {
        lane_taps::<Widest, P, U, 0>(l, k, stage, wp, acct, c0)
    }
}

/// One channel-lane block: `P` pixels from `c0` × `U·L::N` (= 16) channels.
#[inline]
fn lane_taps<L: Lanes, const P: usize, const U: usize, const KW: usize>(
    l: &Layout,
    k: &Reduction,
    stage: &[f32],
    wp: &[f32],
    acct: &mut [f32],
    c0: usize,
) {
    let (kw, channel, ktaps) = reduction_bounds::<KW>(l, k, stage);
    assert!(U * L::N == LANE_BLOCK);
    assert!((k.ci0 + k.gn) * ktaps * LANE_BLOCK <= wp.len() && (c0 + P) * LANE_BLOCK <= acct.len() && c0 + P <= l.cols);
    let mut a = [[L::zero(); U]; P];
    for (p, ap) in a.iter_mut().enumerate() {
        for (u, av) in ap.iter_mut().enumerate() {
            // SAFETY: `(c0 + p)·16 + N·u + N ≤ (c0 + P)·16 ≤ acct.len()` (asserted).
            *av = unsafe { L::load(acct.as_ptr().add((c0 + p) * LANE_BLOCK + L::N * u)) };
        }
    }
    for c in 0..k.gn {
        // SAFETY: `c < gn`, so `c·channel + c0 < gn·channel ≤ stage.len()` (asserted).
        let xs = unsafe { stage.as_ptr().add(c * channel + c0) };
        // SAFETY: `(ci0 + c)·ktaps·16 < (ci0 + gn)·ktaps·16 ≤ wp.len()` (asserted).
        let wc = unsafe { wp.as_ptr().add((k.ci0 + c) * ktaps * LANE_BLOCK) };
        for ky in k.ky.clone() {
            // SAFETY: `rows[ky] + row_len ≤ channel` (asserted): the row lies inside slot `c`.
            let row = unsafe { xs.add(k.rows[ky]) };
            for kx in 0..kw {
                let t = ky * kw + kx;
                let mut w = [L::zero(); U];
                for (u, wv) in w.iter_mut().enumerate() {
                    // SAFETY: `t < ktaps`: inside this channel's `ktaps·16` weights.
                    *wv = unsafe { L::load(wc.add(t * LANE_BLOCK + L::N * u)) };
                }
                for (p, ap) in a.iter_mut().enumerate() {
                    // SAFETY: staged value `c0 + offs[kx] + p` lies inside row `ky`:
                    // offs[kx] + c0 + P ≤ (s − 1)·half + (kw − 1)/s + cols ≤ row_len.
                    let x = L::splat(unsafe { *row.add(l.offs[kx] + p) });
                    for (av, wv) in ap.iter_mut().zip(&w) {
                        *av = L::fma(*wv, x, *av);
                    }
                }
            }
        }
    }
    for (p, ap) in a.iter().enumerate() {
        for (u, av) in ap.iter().enumerate() {
            // SAFETY: as for the loads.
            unsafe { L::store(acct.as_mut_ptr().add((c0 + p) * LANE_BLOCK + L::N * u), *av) };
        }
    }
}

/// The kernel width (`KW` where it is a constant), the staged values of one
/// channel and the taps of one channel's kernel, after checking what both
/// block kernels rely on: every staged row of the reduction inside its
/// channel's slot, every slot inside the stage.
#[inline(always)]
fn reduction_bounds<const KW: usize>(l: &Layout, k: &Reduction, stage: &[f32]) -> (usize, usize, usize) {
    let kw = if KW > 0 { KW } else { k.kw };
    let channel = k.kh * l.row_len;
    assert!(kw == k.kw && kw <= MAX_K && k.ky.end <= k.kh.min(MAX_K) && k.gn * channel <= stage.len());
    assert!(k.ky.clone().all(|ky| k.rows[ky] + l.row_len <= channel));
    (kw, channel, k.kh * kw)
}

/// [`block_taps`] with the kernel width as a constant where it is 3.
#[inline(always)]
fn taps<L: Lanes, const CO: usize, const V: usize>(l: &Layout, k: &Reduction, stage: &[f32], wb: &[f32], accb: &mut [f32], c0: usize) {
    if k.kw == 3 {
        block_taps::<L, CO, V, 3>(l, k, stage, wb, accb, c0)
    } else {
        block_taps::<L, CO, V, 0>(l, k, stage, wb, accb, c0)
    }
}

/// One register block: `CO` channels × `V·L::N` columns from `c0`, the
/// staged channels' taps added to the partial sums in `accb` (`CO × cols`).
/// `KW` > 0: the kernel width known at compile time (the kx loop unrolls).
#[inline]
fn block_taps<L: Lanes, const CO: usize, const V: usize, const KW: usize>(
    l: &Layout,
    k: &Reduction,
    stage: &[f32],
    wb: &[f32],
    accb: &mut [f32],
    c0: usize,
) {
    let (kw, channel, ktaps) = reduction_bounds::<KW>(l, k, stage);
    assert!((CO - 1) * l.taps + (k.ci0 + k.gn) * ktaps <= wb.len());
    assert!(c0 + L::N * V <= l.cols && accb.len() >= CO * l.cols);
    let mut a = [[L::zero(); V]; CO];
    for (j, aj) in a.iter_mut().enumerate() {
        for (v, av) in aj.iter_mut().enumerate() {
            // SAFETY: `j·cols + c0 + N·v + N ≤ CO·cols ≤ accb.len()` (asserted).
            *av = unsafe { L::load(accb.as_ptr().add(j * l.cols + c0 + L::N * v)) };
        }
    }
    for c in 0..k.gn {
        // SAFETY: `c < gn`, so `c·channel + c0 < gn·channel ≤ stage.len()` (asserted).
        let xs = unsafe { stage.as_ptr().add(c * channel + c0) };
        // SAFETY: `(ci0 + c)·ktaps < (ci0 + gn)·ktaps ≤ wb.len()` (asserted).
        let wc = unsafe { wb.as_ptr().add((k.ci0 + c) * ktaps) };
        for ky in k.ky.clone() {
            // SAFETY: `rows[ky] + row_len ≤ channel` (asserted): the row lies inside slot `c`.
            let row = unsafe { xs.add(k.rows[ky]) };
            for kx in 0..kw {
                let mut x = [L::zero(); V];
                for (v, xv) in x.iter_mut().enumerate() {
                    // SAFETY: staged values `c0 + offs[kx] + N·v .. + N` lie inside row `ky`:
                    // offs[kx] + c0 + N·V ≤ (s − 1)·half + (kw − 1)/s + cols ≤ s·half = row_len.
                    *xv = unsafe { L::load(row.add(l.offs[kx] + L::N * v)) };
                }
                let t = ky * kw + kx;
                for (j, aj) in a.iter_mut().enumerate() {
                    // SAFETY: `j·taps + (ci0 + c)·ktaps + t < (CO − 1)·taps + (ci0 + gn)·ktaps ≤ wb.len()`.
                    let wv = L::splat(unsafe { *wc.add(j * l.taps + t) });
                    for (av, xv) in aj.iter_mut().zip(&x) {
                        *av = L::fma(wv, *xv, *av);
                    }
                }
            }
        }
    }
    for (j, aj) in a.iter().enumerate() {
        for (v, av) in aj.iter().enumerate() {
            // SAFETY: as for the loads.
            unsafe { L::store(accb.as_mut_ptr().add(j * l.cols + c0 + L::N * v), *av) };
        }
    }
}
