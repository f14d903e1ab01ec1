//! Sigmoid and softplus eight lanes at a time, bit-identical to
//! [`super::sigmoid`] and [`super::softplus`] (`libm::expf`, `libm::log1pf`).
//!
//! The DE modules' spatial attention, PoseNet's mask and the depth head end
//! in these; one `libm` call per value is 5–7× slower (Criterion
//! `activation`). [`expf8`] and [`log1pf8`] repeat libm's f32 operations (FreeBSD's
//! `e_expf.c` and `s_log1pf.c`: the same argument reduction, polynomial and
//! reconstruction, each an IEEE mul, add, sub or div without contraction) in
//! every lane and blend the branch each lane would have taken.
//! [`activate_in_place`] applies these or ELU ([`super::elu`]) to a
//! slice. Everything here is compiled for AVX2 + FMA + F16C and called only
//! through the backends of [`super`], which CPUID chose.

#![allow(unsafe_code)]

use core::arch::x86_64::{
    __m256, __m256i, _mm256_add_epi32, _mm256_add_ps, _mm256_and_si256, _mm256_andnot_si256, _mm256_blendv_ps, _mm256_castps_si256,
    _mm256_castsi256_ps, _mm256_cmp_ps, _mm256_cmpgt_epi32, _mm256_cvtepi32_ps, _mm256_cvttps_epi32, _mm256_div_ps, _mm256_loadu_ps,
    _mm256_mul_ps, _mm256_or_si256, _mm256_set1_epi32, _mm256_set1_ps, _mm256_slli_epi32, _mm256_srli_epi32, _mm256_storeu_ps,
    _mm256_sub_epi32, _mm256_sub_ps, _mm256_xor_ps, _CMP_GT_OQ, _CMP_UNORD_Q,
};

use half::f16;

use super::super::Activation;
use super::elu::elu8;

// libm's expf constants, by their bits (libm's decimal literal beside).
const EXP_LN2_HI: f32 = f32::from_bits(0x3f31_7200);
const EXP_LN2_LO: f32 = f32::from_bits(0x35bf_be8e);
const INV_LN2: f32 = f32::from_bits(0x3fb8_aa3b);
const P1: f32 = f32::from_bits(0x3e2a_aa8f); // 1.666662544e-1
const P2: f32 = f32::from_bits(0xbb35_5215); // -2.7667332906e-3

// libm's log1pf constants, the same way.
const LOG_LN2_HI: f32 = f32::from_bits(0x3f31_7180);
const LOG_LN2_LO: f32 = f32::from_bits(0x3717_f7d1);
const LG1: f32 = f32::from_bits(0x3f2a_aaaa); // 0.66666662693
const LG2: f32 = f32::from_bits(0x3ecc_ce13); // 0.40000972152
const LG3: f32 = f32::from_bits(0x3e91_e9ee); // 0.28498786688
const LG4: f32 = f32::from_bits(0x3e78_9e26); // 0.24279078841

/// `1 / (1 + e^−x)` of every value in place, with [`super::super::sigmoid`]'s bits.
#[target_feature(enable = "avx2,fma,f16c")]
pub(super) fn sigmoid_in_place(x: &mut [f32]) {
    activate_in_place(Activation::Sigmoid, x);
}

/// `dst[i] = sigmoid(src[i])` for f16 inputs (PoseNet's mask plane), with
/// [`super::super::sigmoid`]'s bits; `dst` and `src` of equal length.
#[target_feature(enable = "avx2,fma,f16c")]
pub(super) fn sigmoid_f16_into(src: &[f16], dst: &mut [f32]) {
    for (d, s) in dst.iter_mut().zip(src) {
        *d = s.to_f32();
    }
    sigmoid_in_place(dst);
}

/// Applies an activation to every value in place, with [`Activation::apply`]'s
/// bits: ELU ([`elu8`]), sigmoid and softplus in vector code, the others lane
/// by lane.
#[target_feature(enable = "avx2,fma,f16c")]
pub(super) fn activate_in_place(act: Activation, x: &mut [f32]) {
    let mut chunks = x.chunks_exact_mut(8);
    for c in &mut chunks {
        // SAFETY: `c` holds 8 f32 for the unaligned load and store.
        unsafe { _mm256_storeu_ps(c.as_mut_ptr(), activate8(act, _mm256_loadu_ps(c.as_ptr()))) };
    }
    for v in chunks.into_remainder() {
        *v = act.apply(*v);
    }
}

/// `act(x)` in each lane: ELU, sigmoid and softplus in vector code, any other
/// activation lane by lane.
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
pub(crate) fn activate8(act: Activation, x: __m256) -> __m256 {
    match act {
        Activation::Elu(alpha) => elu8(alpha, x),
        Activation::Sigmoid => sigmoid8(x),
        Activation::Softplus { scale, offset } => _mm256_add_ps(_mm256_mul_ps(softplus8(x), _mm256_set1_ps(scale)), _mm256_set1_ps(offset)),
        _ => {
            let mut lanes = [0f32; 8];
            // SAFETY: `lanes` holds 8 f32.
            unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), x) };
            for l in &mut lanes {
                *l = act.apply(*l);
            }
            // SAFETY: as above.
            unsafe { _mm256_loadu_ps(lanes.as_ptr()) }
        }
    }
}

/// `1 / (1 + expf(−x))` in each lane.
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
fn sigmoid8(x: __m256) -> __m256 {
    // The sign bit flipped: the scalar `-x`, NaN included.
    let neg = _mm256_xor_ps(x, _mm256_set1_ps(-0.0));
    let one = _mm256_set1_ps(1.0);
    _mm256_div_ps(one, _mm256_add_ps(one, expf8(neg)))
}

/// `x > 20 ? x : log1pf(expf(x))` in each lane (NaN: `x`, as libm returns it).
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
fn softplus8(x: __m256) -> __m256 {
    let big = _mm256_cmp_ps::<_CMP_GT_OQ>(x, _mm256_set1_ps(20.0));
    _mm256_blendv_ps(log1pf8(expf8(x)), x, big)
}

/// Lanes where the `i32` bit pattern `hx` (non-negative) exceeds `bits`.
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
fn above(hx: __m256i, bits: i32) -> __m256 {
    _mm256_castsi256_ps(_mm256_cmpgt_epi32(hx, _mm256_set1_epi32(bits)))
}

/// libm's `expf(x)` in each lane, every input included.
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
pub(crate) fn expf8(x: __m256) -> __m256 {
    let f = _mm256_set1_ps;
    let bits = _mm256_castps_si256(x);
    let hx = _mm256_and_si256(bits, _mm256_set1_epi32(0x7fff_ffff));
    let negative = _mm256_castsi256_ps(_mm256_cmpgt_epi32(_mm256_set1_epi32(0), bits));
    let nan = _mm256_cmp_ps::<_CMP_UNORD_Q>(x, x);
    // x ≥ 88.722839 overflows (x · 2^127); x ≤ −103.972084 is 0.
    let overflow = _mm256_castsi256_ps(_mm256_andnot_si256(_mm256_castps_si256(negative), _mm256_castps_si256(above(hx, 0x42b1_7217))));
    let zero = _mm256_castsi256_ps(_mm256_and_si256(_mm256_castps_si256(negative), _mm256_castps_si256(above(hx, 0x42cf_f1b4))));
    let reduce = above(hx, 0x3eb1_7218); // |x| > ln2/2
    let general = above(hx, 0x3f85_1592); // |x| > 1.5·ln2
    let tiny = _mm256_castsi256_ps(_mm256_cmpgt_epi32(_mm256_set1_epi32(0x3900_0001), hx)); // |x| ≤ 2^−14

    // k = trunc(x/ln2 ± 1/2), ±1 below 1.5·ln2, 0 below ln2/2; with k = 0
    // the general formulas give libm's `hi = x`, `lo = 0` bit for bit.
    let half = _mm256_blendv_ps(f(0.5), f(-0.5), negative);
    let k_general = _mm256_cvttps_epi32(_mm256_add_ps(_mm256_mul_ps(f(INV_LN2), x), half));
    let k_pm1 = _mm256_castps_si256(_mm256_blendv_ps(
        _mm256_castsi256_ps(_mm256_set1_epi32(1)),
        _mm256_castsi256_ps(_mm256_set1_epi32(-1)),
        negative,
    ));
    let k = _mm256_castps_si256(_mm256_blendv_ps(
        _mm256_blendv_ps(_mm256_castsi256_ps(_mm256_set1_epi32(0)), _mm256_castsi256_ps(k_pm1), reduce),
        _mm256_castsi256_ps(k_general),
        general,
    ));
    let kf = _mm256_cvtepi32_ps(k);
    let hi = _mm256_sub_ps(x, _mm256_mul_ps(kf, f(EXP_LN2_HI)));
    let lo = _mm256_mul_ps(kf, f(EXP_LN2_LO));
    let r = _mm256_sub_ps(hi, lo);

    let xx = _mm256_mul_ps(r, r);
    let c = _mm256_sub_ps(r, _mm256_mul_ps(xx, _mm256_add_ps(f(P1), _mm256_mul_ps(xx, f(P2)))));
    let q = _mm256_div_ps(_mm256_mul_ps(r, c), _mm256_sub_ps(f(2.0), c));
    let y = _mm256_add_ps(f(1.0), _mm256_add_ps(_mm256_sub_ps(q, lo), hi));
    let y = scalbnf8(y, k);

    let y = _mm256_blendv_ps(y, _mm256_add_ps(f(1.0), x), tiny);
    let y = _mm256_blendv_ps(y, _mm256_mul_ps(x, f(f32::from_bits(0x7f00_0000))), overflow);
    let y = _mm256_blendv_ps(y, f(0.0), zero);
    _mm256_blendv_ps(y, x, nan)
}

/// libm's `scalbnf(y, k)` for `−150 ≤ k ≤ 128` (what [`expf8`] produces):
/// one pre-scaling by 2^127 or 2^−102 where 2^k is not a normal f32, then
/// one multiplication by a power of two, as libm does.
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
fn scalbnf8(y: __m256, k: __m256i) -> __m256 {
    let big = _mm256_castsi256_ps(_mm256_cmpgt_epi32(k, _mm256_set1_epi32(127)));
    let small = _mm256_castsi256_ps(_mm256_cmpgt_epi32(_mm256_set1_epi32(-126), k));
    let pre = _mm256_blendv_ps(
        _mm256_blendv_ps(_mm256_set1_ps(1.0), _mm256_set1_ps(f32::from_bits(0x0c80_0000)), small),
        _mm256_set1_ps(f32::from_bits(0x7f00_0000)),
        big,
    );
    let shift = _mm256_castps_si256(_mm256_blendv_ps(
        _mm256_blendv_ps(_mm256_castsi256_ps(_mm256_set1_epi32(0)), _mm256_castsi256_ps(_mm256_set1_epi32(102)), small),
        _mm256_castsi256_ps(_mm256_set1_epi32(-127)),
        big,
    ));
    let n = _mm256_add_epi32(k, shift);
    let scale = _mm256_castsi256_ps(_mm256_slli_epi32::<23>(_mm256_add_epi32(n, _mm256_set1_epi32(0x7f))));
    _mm256_mul_ps(_mm256_mul_ps(y, pre), scale)
}

/// libm's `log1pf(x)` in each lane with `x ≥ +0`, `+∞` or NaN (what
/// `expf` returns); other lanes get unspecified values.
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
fn log1pf8(x: __m256) -> __m256 {
    let f = _mm256_set1_ps;
    let i = _mm256_set1_epi32;
    let ix = _mm256_castps_si256(x);
    // Below 2^−24 the result is x; +∞ and NaN return x too.
    let keep = _mm256_castsi256_ps(_mm256_or_si256(_mm256_cmpgt_epi32(i(0x3380_0000), ix), _mm256_cmpgt_epi32(ix, i(0x7f7f_ffff))));
    // Below √2 − 1 no reduction: k = 0, c = 0, f = x.
    let reduce = above(ix, 0x3ed4_13cf);

    let u = _mm256_add_ps(f(1.0), x);
    let iu = _mm256_add_epi32(_mm256_castps_si256(u), i(0x3f80_0000 - 0x3f35_04f3));
    let k = _mm256_sub_epi32(_mm256_srli_epi32::<23>(iu), i(0x7f));
    let c_big = _mm256_sub_ps(f(1.0), _mm256_sub_ps(u, x)); // k ≥ 2
    let c_small = _mm256_sub_ps(x, _mm256_sub_ps(u, f(1.0))); // k < 2
    let c = _mm256_div_ps(_mm256_blendv_ps(c_small, c_big, _mm256_castsi256_ps(_mm256_cmpgt_epi32(k, i(1)))), u);
    let c = _mm256_blendv_ps(c, f(0.0), _mm256_castsi256_ps(_mm256_cmpgt_epi32(k, i(24))));
    let f_red = _mm256_sub_ps(_mm256_castsi256_ps(_mm256_add_epi32(_mm256_and_si256(iu, i(0x007f_ffff)), i(0x3f35_04f3))), f(1.0));

    let fr = _mm256_blendv_ps(x, f_red, reduce);
    let c = _mm256_blendv_ps(f(0.0), c, reduce);
    let dk = _mm256_blendv_ps(f(0.0), _mm256_cvtepi32_ps(k), reduce);

    let s = _mm256_div_ps(fr, _mm256_add_ps(f(2.0), fr));
    let z = _mm256_mul_ps(s, s);
    let w = _mm256_mul_ps(z, z);
    let t1 = _mm256_mul_ps(w, _mm256_add_ps(f(LG2), _mm256_mul_ps(w, f(LG4))));
    let t2 = _mm256_mul_ps(z, _mm256_add_ps(f(LG1), _mm256_mul_ps(w, f(LG3))));
    let r = _mm256_add_ps(t2, t1);
    let hfsq = _mm256_mul_ps(_mm256_mul_ps(f(0.5), fr), fr);
    let v = _mm256_add_ps(_mm256_mul_ps(s, _mm256_add_ps(hfsq, r)), _mm256_add_ps(_mm256_mul_ps(dk, f(LOG_LN2_LO)), c));
    let v = _mm256_add_ps(_mm256_add_ps(_mm256_sub_ps(v, hfsq), fr), _mm256_mul_ps(dk, f(LOG_LN2_HI)));
    _mm256_blendv_ps(v, x, keep)
}
