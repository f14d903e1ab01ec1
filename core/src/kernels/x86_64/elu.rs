//! ELU eight lanes at a time, bit-identical to [`Activation::Elu`]'s scalar
//! `alpha · libm::expm1f(x)`.
//!
//! The full-resolution decoder layers end in ELU; about half their outputs
//! are negative, and calling `libm::expm1f` one lane at a time cost as much
//! as the layer's multiply-adds. [`expm1_nonpositive`] repeats libm's f32
//! operations for `x ≤ 0` (FreeBSD's `s_expm1f.c`: the same argument
//! reduction, the same rational approximation, the same reconstruction, each
//! an IEEE mul, add, sub or div without contraction) in every lane, and
//! blends the branch each lane would have taken. NaN lanes go through the
//! scalar code.

#![allow(unsafe_code)]

use core::arch::x86_64::{
    __m256, _mm256_add_epi32, _mm256_add_ps, _mm256_and_si256, _mm256_blendv_ps, _mm256_castps_si256, _mm256_castsi256_ps, _mm256_cmp_ps,
    _mm256_cmpgt_epi32, _mm256_cvtepi32_ps, _mm256_cvttps_epi32, _mm256_div_ps, _mm256_loadu_ps, _mm256_movemask_ps, _mm256_mul_ps,
    _mm256_set1_epi32, _mm256_set1_ps, _mm256_slli_epi32, _mm256_storeu_ps, _mm256_sub_ps, _CMP_GT_OQ, _CMP_LT_OQ, _CMP_UNORD_Q,
};

use super::super::Activation;

// libm's constants, by their bits.
const LN2_HI: f32 = f32::from_bits(0x3f31_7180);
const LN2_LO: f32 = f32::from_bits(0x3717_f7d1);
const INV_LN2: f32 = f32::from_bits(0x3fb8_aa3b);
const Q1: f32 = f32::from_bits(0xbd08_8868); // -0x888868.0p-28
const Q2: f32 = f32::from_bits(0x3acf_3010); // 0xcf3010.0p-33

/// `|x|` bit patterns where libm's `expm1f` changes branch.
const HUGE: i32 = 0x4195_b844; // |x| ≥ 27·ln2: the result is −1
const HALF_LN2: i32 = 0x3eb1_7218; // |x| > ln2/2: argument reduction
const THREE_HALF_LN2: i32 = 0x3f85_1592; // |x| < 1.5·ln2: k = −1 directly
const TINY: i32 = 0x3300_0000; // |x| < 2^−25: the result is x

/// Applies `Activation::Elu(alpha)` to every value of `x` in place, with
/// `x > 0 ? x : alpha · expm1f(x)` in each lane, the scalar ELU's bits.
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
pub(crate) fn elu8(alpha: f32, x: __m256) -> __m256 {
    let zero = _mm256_set1_ps(0.0);
    let positive = _mm256_cmp_ps::<_CMP_GT_OQ>(x, zero);
    if _mm256_movemask_ps(positive) == 0xff {
        return x;
    }
    if _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_UNORD_Q>(x, x)) != 0 {
        let mut lanes = [0f32; 8];
        // SAFETY: `lanes` holds 8 f32.
        unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), x) };
        for l in &mut lanes {
            *l = Activation::Elu(alpha).apply(*l);
        }
        // SAFETY: as above.
        return unsafe { _mm256_loadu_ps(lanes.as_ptr()) };
    }
    // Positive lanes compute garbage here and are replaced by `x` below.
    let negative = _mm256_mul_ps(_mm256_set1_ps(alpha), expm1_nonpositive(x));
    _mm256_blendv_ps(negative, x, positive)
}

/// libm's `expm1f(x)` for lanes with `x ≤ 0` (either zero included), not NaN.
/// Other lanes get unspecified values.
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
fn expm1_nonpositive(x: __m256) -> __m256 {
    let f = _mm256_set1_ps;
    let hx = _mm256_and_si256(_mm256_castps_si256(x), _mm256_set1_epi32(0x7fff_ffff));
    let above = |bits: i32| _mm256_castsi256_ps(_mm256_cmpgt_epi32(hx, _mm256_set1_epi32(bits)));
    let huge = above(HUGE - 1);
    let reduce = above(HALF_LN2);
    let general = above(THREE_HALF_LN2 - 1);
    let tiny = _mm256_castsi256_ps(_mm256_cmpgt_epi32(_mm256_set1_epi32(TINY), hx));

    // Argument reduction: x = hi − lo with k = 0 (no reduction), −1, or
    // trunc(x/ln2 − 1/2) (`as i32` truncates; |k| ≤ 27 here). libm's k = −1
    // branch (`hi = x + ln2_hi`, `lo = −ln2_lo`) and the unreduced k = 0
    // (`hi = x`, `c = 0`) are the general formulas at k = −1 and k = +0 bit
    // for bit: `x − (−1)·a = x + a`, `x − (+0) = x` (either zero), `(x − x) − 0 = 0`.
    let k_general = _mm256_cvttps_epi32(_mm256_sub_ps(_mm256_mul_ps(f(INV_LN2), x), f(0.5)));
    let kf = _mm256_blendv_ps(_mm256_blendv_ps(f(0.0), f(-1.0), reduce), _mm256_cvtepi32_ps(k_general), general);
    let hi = _mm256_sub_ps(x, _mm256_mul_ps(kf, f(LN2_HI)));
    let lo = _mm256_mul_ps(kf, f(LN2_LO));
    let r = _mm256_sub_ps(hi, lo);
    let c = _mm256_sub_ps(_mm256_sub_ps(hi, r), lo);

    // The rational approximation on the reduced argument.
    let hfx = _mm256_mul_ps(f(0.5), r);
    let hxs = _mm256_mul_ps(r, hfx);
    let r1 = _mm256_add_ps(f(1.0), _mm256_mul_ps(hxs, _mm256_add_ps(f(Q1), _mm256_mul_ps(hxs, f(Q2)))));
    let t3 = _mm256_sub_ps(f(3.0), _mm256_mul_ps(r1, hfx));
    let e0 = _mm256_mul_ps(hxs, _mm256_div_ps(_mm256_sub_ps(r1, t3), _mm256_sub_ps(f(6.0), _mm256_mul_ps(r, t3))));

    // k = 0: x − (x·e − hxs).
    let y_k0 = _mm256_sub_ps(r, _mm256_sub_ps(_mm256_mul_ps(r, e0), hxs));
    let e = _mm256_sub_ps(_mm256_sub_ps(_mm256_mul_ps(r, _mm256_sub_ps(e0, c)), c), hxs);
    // k = −1: 0.5·(x − e) − 0.5.
    let y_m1 = _mm256_sub_ps(_mm256_mul_ps(f(0.5), _mm256_sub_ps(r, e)), f(0.5));
    // k ≤ −2: (x − e + 1)·2^k − 1, 2^k built from its exponent bits.
    let twopk = _mm256_castsi256_ps(_mm256_slli_epi32::<23>(_mm256_add_epi32(k_general, _mm256_set1_epi32(0x7f))));
    let y_k = _mm256_sub_ps(_mm256_mul_ps(_mm256_add_ps(_mm256_sub_ps(r, e), f(1.0)), twopk), f(1.0));

    let reduced = _mm256_blendv_ps(y_m1, y_k, _mm256_cmp_ps::<_CMP_LT_OQ>(kf, f(-1.0)));
    let y = _mm256_blendv_ps(y_k0, reduced, reduce);
    let y = _mm256_blendv_ps(y, x, tiny);
    _mm256_blendv_ps(y, f(-1.0), huge)
}
