//! The convolution's register blocks ([`super::x86_64`]), accumulated in
//! registers over the staged taps, one fused multiply-add per tap and
//! element. Two families:
//!
//! - **column blocks** ([`block_taps`], [`add_block`]): `CO` output channels
//!   × `V` vectors of consecutive columns; each tap loads the inputs and
//!   broadcasts one weight per channel. The shapes a build chooses from are
//!   [`Shape`]'s variants.
//! - **channel lanes** ([`lane_taps`], [`add_lanes_ymm`]): `P` pixels × 16 output
//!   channels in lanes; each tap loads the packed weights and broadcasts one
//!   input per pixel, so a row needs no padded columns.
//!
//! Both come in two families of [`RegisterBlocks`]: [`Avx2Blocks`] on
//! 8-lane `ymm` vectors ([`Ymm`]) and [`Avx512Blocks`] on 16-lane `zmm`
//! vectors ([`Zmm`]). The lane width changes which outputs share a
//! register, never the order of any element's additions, so both give the
//! reference's bits. In `ymm`, 16 registers hold at most 12 accumulators
//! besides one tap's vectors and a broadcast; in `zmm`, 32 hold 24.
//!
//! The generic block code below has no `target_feature` of its own: it is
//! `#[inline(always)]` into the four entry points ([`add_block_ymm`],
//! [`add_lanes_ymm`], [`add_block_zmm`], [`add_lanes_zmm`]), each compiled
//! for its family's instruction set, so that the intrinsics inline there.
//! Everything in this module runs only on a CPU with AVX2, FMA and F16C
//! (and AVX-512F for the `zmm` family): the module is reached only through
//! the backends that [`super::avx2`] and [`super::avx512`] return after CPUID.

#![allow(unsafe_code)]

use core::arch::x86_64::{
    __m256, __m512, _mm256_fmadd_ps, _mm256_loadu_ps, _mm256_set1_ps, _mm256_storeu_ps, _mm512_fmadd_ps, _mm512_loadu_ps, _mm512_set1_ps,
    _mm512_storeu_ps,
};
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
                // SAFETY: this module runs only on CPUs with the register's
                // features (module documentation), and this function is
                // inlined into an entry point compiled for them.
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
pub(super) struct Zmm;
lanes_impl!(Zmm, __m512, 16, _mm512_set1_ps, _mm512_fmadd_ps, _mm512_loadu_ps, _mm512_storeu_ps);

/// Register-block shapes of the `ymm` family: channels × columns.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum YmmShape {
    /// 6 × 16: 12 accumulators, 8 loads per 12 FMAs.
    C6x16,
    /// 4 × 16: 8 accumulators.
    C4x16,
    /// 2 × 32: 8 accumulators, for two-channel remainders.
    C2x32,
    /// 1 × 64: 8 accumulators (one-channel heads, the DE modules' spatial attention).
    C1x64,
}

impl BlockShape for YmmShape {
    /// 4 × 16 measured equal to 6 × 16 within this machine's noise; the others estimated.
    const ALL: [(YmmShape, usize); 4] = [(YmmShape::C6x16, 100), (YmmShape::C4x16, 100), (YmmShape::C2x32, 85), (YmmShape::C1x64, 80)];

    fn co(self) -> usize {
        match self {
            YmmShape::C6x16 => 6,
            YmmShape::C4x16 => 4,
            YmmShape::C2x32 => 2,
            YmmShape::C1x64 => 1,
        }
    }

    fn px(self) -> usize {
        match self {
            YmmShape::C6x16 | YmmShape::C4x16 => 16,
            YmmShape::C2x32 => 32,
            YmmShape::C1x64 => 64,
        }
    }
}

/// Register-block shapes of the `zmm` family: channels × columns.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum ZmmShape {
    /// 6 × 64: 24 accumulators, 10 loads per 24 FMAs.
    C6x64,
    /// 8 × 32: 16 accumulators, for rows of 32–63 columns.
    C8x32,
    /// 4 × 64: 16 accumulators, for 4-, 8- and 16-channel layers.
    C4x64,
    /// 1 × 128: 8 accumulators (one-channel heads, the DE modules' spatial attention).
    C1x128,
}

impl BlockShape for ZmmShape {
    /// Estimated.
    const ALL: [(ZmmShape, usize); 4] = [(ZmmShape::C6x64, 100), (ZmmShape::C8x32, 100), (ZmmShape::C4x64, 95), (ZmmShape::C1x128, 85)];

    fn co(self) -> usize {
        match self {
            ZmmShape::C6x64 => 6,
            ZmmShape::C8x32 => 8,
            ZmmShape::C4x64 => 4,
            ZmmShape::C1x128 => 1,
        }
    }

    fn px(self) -> usize {
        match self {
            ZmmShape::C6x64 | ZmmShape::C4x64 => 64,
            ZmmShape::C8x32 => 32,
            ZmmShape::C1x128 => 128,
        }
    }
}

/// A family's register-block shapes: channels × columns.
pub(super) trait BlockShape: Copy + Sized + 'static {
    /// Candidates with their throughput relative to the first.
    const ALL: [(Self, usize); 4];

    /// Output channels per block.
    fn co(self) -> usize;

    /// Output columns per block.
    fn px(self) -> usize;

    /// The shape with the least padded work per throughput for `n` channels
    /// of `cols` (8-aligned) columns. Columns past the last whole block run
    /// in narrower blocks of the same channels, counted at 4/5 speed.
    fn best(n: usize, cols: usize) -> Self {
        let cost = |(s, speed): (Self, usize)| {
            let (whole, rest) = (cols / s.px() * s.px(), cols % s.px());
            n.div_ceil(s.co()) * s.co() * (whole * 4 + rest * 5) * 100 / speed
        };
        let mut best = Self::ALL[0];
        for s in Self::ALL {
            if cost(s) < cost(best) {
                best = s;
            }
        }
        best.0
    }
}

/// One family of register blocks: its shapes and its two kinds of block.
pub(super) trait RegisterBlocks {
    /// The column-block shapes.
    type Shape: BlockShape;

    /// Adds a block of `shape`'s channels at columns `c0 .. c0 + shape.px()`
    /// to `accb` ([`add_block_ymm`]).
    ///
    /// # Safety
    /// The CPU has the family's features.
    unsafe fn add_block(shape: Self::Shape, l: &Layout, k: &Reduction, stage: &[f32], wb: &[f32], accb: &mut [f32], c0: usize);

    /// The channel-lane blocks of one output row ([`add_lanes_ymm`]).
    ///
    /// # Safety
    /// The CPU has the family's features.
    unsafe fn add_lanes(l: &Layout, k: &Reduction, stage: &[f32], wp: &[f32], acct: &mut [f32], out_w: usize);
}

/// The `ymm` family: AVX2 + FMA.
pub(super) struct Avx2Blocks;

impl RegisterBlocks for Avx2Blocks {
    type Shape = YmmShape;

    unsafe fn add_block(shape: YmmShape, l: &Layout, k: &Reduction, stage: &[f32], wb: &[f32], accb: &mut [f32], c0: usize) {
        // SAFETY: the caller's CPU has avx2 and fma.
        unsafe { add_block_ymm(shape, l, k, stage, wb, accb, c0) }
    }

    unsafe fn add_lanes(l: &Layout, k: &Reduction, stage: &[f32], wp: &[f32], acct: &mut [f32], out_w: usize) {
        // SAFETY: the caller's CPU has avx2 and fma.
        unsafe { add_lanes_ymm(l, k, stage, wp, acct, out_w) }
    }
}

/// The `zmm` family: AVX-512F (with AVX2 + FMA for the 8-column tails).
pub(super) struct Avx512Blocks;

impl RegisterBlocks for Avx512Blocks {
    type Shape = ZmmShape;

    unsafe fn add_block(shape: ZmmShape, l: &Layout, k: &Reduction, stage: &[f32], wb: &[f32], accb: &mut [f32], c0: usize) {
        // SAFETY: the caller's CPU has avx512f, avx2 and fma.
        unsafe { add_block_zmm(shape, l, k, stage, wb, accb, c0) }
    }

    unsafe fn add_lanes(l: &Layout, k: &Reduction, stage: &[f32], wp: &[f32], acct: &mut [f32], out_w: usize) {
        // SAFETY: the caller's CPU has avx512f, avx2 and fma.
        unsafe { add_lanes_zmm(l, k, stage, wp, acct, out_w) }
    }
}

/// Adds a block of `shape`'s channels at columns `c0 .. c0 + shape.px()`
/// (fewer at the row's end: 8 columns at a time) to `accb`.
#[target_feature(enable = "avx2,fma")]
fn add_block_ymm(shape: YmmShape, l: &Layout, k: &Reduction, stage: &[f32], wb: &[f32], accb: &mut [f32], c0: usize) {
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
        YmmShape::C6x16 => run!(6, 2),
        YmmShape::C4x16 => run!(4, 2),
        YmmShape::C2x32 => run!(2, 4),
        YmmShape::C1x64 => run!(1, 8),
    }
}

/// Adds a block of `shape`'s channels at columns `c0 .. c0 + shape.px()`
/// (fewer at the row's end: 16 columns at a time, then 8) to `accb`.
#[target_feature(enable = "avx512f,avx2,fma")]
fn add_block_zmm(shape: ZmmShape, l: &Layout, k: &Reduction, stage: &[f32], wb: &[f32], accb: &mut [f32], c0: usize) {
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
        ZmmShape::C6x64 => run!(6, 4),
        ZmmShape::C8x32 => run!(8, 2),
        ZmmShape::C4x64 => run!(4, 4),
        ZmmShape::C1x128 => run!(1, 8),
    }
}

/// Output channels per channel-lane block: two `ymm` or one `zmm` vector.
pub(super) const LANE_BLOCK: usize = 16;

/// `lanes::<$l, p, $u>$args` for the run-time pixel count `p`: one of
/// `$n…`, else `$last`.
macro_rules! lanes_of {
    ($l:ty, $u:literal, $p:expr, ($($n:literal)*), $last:literal, $args:tt) => {
        match $p {
            $($n => lanes::<$l, $n, $u> $args,)*
            _ => lanes::<$l, $last, $u> $args,
        }
    };
}

/// The channel-lane register blocks of one output row for one block of
/// [`LANE_BLOCK`] channels: the staged channels' taps added to `acct`
/// (`acct[c·16 + j]`: column `c`, channel `j`; `out_w` columns), the
/// weights `wp` packed tap-major (`wp[t·16 + j]`, `t` over `cin·kh·kw`).
/// Each vector holds 8 output channels of one pixel and every input value
/// is broadcast, so rows of any width are computed without padded columns.
/// Blocks of 6 pixels (12 accumulators; [`lane_blocks`]).
#[target_feature(enable = "avx2,fma")]
fn add_lanes_ymm(l: &Layout, k: &Reduction, stage: &[f32], wp: &[f32], acct: &mut [f32], out_w: usize) {
    let mut c0 = 0;
    for p in lane_blocks(6, out_w) {
        lanes_of!(Ymm, 2, p, (1 2 3 4 5), 6, (l, k, stage, wp, acct, c0));
        c0 += p;
    }
}

/// [`add_lanes_ymm`] with each vector holding all 16 channels of a pixel:
/// blocks of 12 pixels (12 accumulators).
#[target_feature(enable = "avx512f,avx2,fma")]
fn add_lanes_zmm(l: &Layout, k: &Reduction, stage: &[f32], wp: &[f32], acct: &mut [f32], out_w: usize) {
    let mut c0 = 0;
    for p in lane_blocks(12, out_w) {
        lanes_of!(Zmm, 1, p, (1 2 3 4 5 6 7 8 9 10 11), 12, (l, k, stage, wp, acct, c0));
        c0 += p;
    }
}

/// The pixel counts of the channel-lane blocks of a row of `out_w` pixels,
/// left to right: whole blocks of `pixels`; a remainder under half a block
/// is merged with the last whole block and the two split evenly, so that no
/// block has fewer than half the accumulators (13 columns in blocks of 6:
/// 6 + 4 + 3, not 6 + 6 + 1).
fn lane_blocks(pixels: usize, out_w: usize) -> impl Iterator<Item = usize> {
    let (whole, rem) = (out_w / pixels, out_w % pixels);
    let (whole, tail) = if rem > 0 && rem < pixels / 2 && whole > 0 {
        (whole - 1, [(pixels + rem).div_ceil(2), (pixels + rem) / 2])
    } else {
        (whole, [rem, 0])
    };
    core::iter::repeat_n(pixels, whole).chain(tail.into_iter().filter(|&p| p > 0))
}

/// [`lane_taps`] with `U` vectors of `L` per pixel (16 channels), the
/// kernel width as a constant where it is 3.
#[inline(always)]
fn lanes<L: Lanes, const P: usize, const U: usize>(l: &Layout, k: &Reduction, stage: &[f32], wp: &[f32], acct: &mut [f32], c0: usize) {
    if k.kw == 3 {
        lane_taps::<L, P, U, 3>(l, k, stage, wp, acct, c0)
    } else {
        lane_taps::<L, P, U, 0>(l, k, stage, wp, acct, c0)
    }
}

/// One channel-lane block: `P` pixels from `c0` × `U·L::N` (= 16) channels.
#[inline(always)]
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
#[inline(always)]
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
