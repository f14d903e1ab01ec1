//! ELU, sigmoid and softplus four lanes at a time in NEON, bit-identical to
//! [`Activation::apply`] (`libm::expm1f`, `libm::expf`, `libm::log1pf`).
//!
//! The same lane-wise transcription of FreeBSD's `s_expm1f.c`, `e_expf.c`
//! and `s_log1pf.c` as the x86-64 backend's (`x86_64/elu.rs`,
//! `x86_64/exp.rs`, whose comments explain each step): the same argument
//! reduction, polynomial and reconstruction, each an IEEE mul, add, sub or
//! div without contraction, and a select of the branch each lane would have
//! taken. `FCVTZS` truncates like `cvttps`; where the two differ (out of
//! range) the lane's value is replaced by a select. NaN lanes of ELU go
//! through the scalar code.
//!
//! Every function here is compiled with NEON, which the module's `cfg`
//! requires of the whole build.

#![allow(unsafe_code)]

use core::arch::aarch64::{
    float32x4_t, int32x4_t, uint32x4_t, vaddq_f32, vaddq_s32, vandq_s32, vbslq_f32, vceqq_f32, vcgtq_f32, vcgtq_s32, vcltq_f32,
    vcvtq_f32_s32, vcvtq_s32_f32, vdivq_f32, vdupq_n_f32, vdupq_n_s32, veorq_u32, vld1q_f32, vmaxvq_u32, vminvq_u32, vmulq_f32, vmvnq_u32,
    vorrq_u32, vreinterpretq_f32_s32, vreinterpretq_f32_u32, vreinterpretq_s32_f32, vreinterpretq_s32_u32, vreinterpretq_u32_f32,
    vreinterpretq_u32_s32, vshlq_n_s32, vshrq_n_u32, vst1q_f32, vsubq_f32, vsubq_s32,
};

use half::f16;

use super::super::Activation;

// libm's expm1f constants, by their bits.
const M1_LN2_HI: f32 = f32::from_bits(0x3f31_7180);
const M1_LN2_LO: f32 = f32::from_bits(0x3717_f7d1);
const INV_LN2: f32 = f32::from_bits(0x3fb8_aa3b);
const Q1: f32 = f32::from_bits(0xbd08_8868);
const Q2: f32 = f32::from_bits(0x3acf_3010);
const M1_HUGE: i32 = 0x4195_b844;
const M1_HALF_LN2: i32 = 0x3eb1_7218;
const M1_THREE_HALF_LN2: i32 = 0x3f85_1592;
const M1_TINY: i32 = 0x3300_0000;

// libm's expf constants.
const EXP_LN2_HI: f32 = f32::from_bits(0x3f31_7200);
const EXP_LN2_LO: f32 = f32::from_bits(0x35bf_be8e);
const P1: f32 = f32::from_bits(0x3e2a_aa8f);
const P2: f32 = f32::from_bits(0xbb35_5215);

// libm's log1pf constants.
const LOG_LN2_HI: f32 = f32::from_bits(0x3f31_7180);
const LOG_LN2_LO: f32 = f32::from_bits(0x3717_f7d1);
const LG1: f32 = f32::from_bits(0x3f2a_aaaa);
const LG2: f32 = f32::from_bits(0x3ecc_ce13);
const LG3: f32 = f32::from_bits(0x3e91_e9ee);
const LG4: f32 = f32::from_bits(0x3e78_9e26);

/// `dst[i] = sigmoid(src[i])` for f16 inputs (PoseNet's mask plane), with
/// [`super::super::sigmoid`]'s bits; `dst` and `src` of equal length.
pub(super) fn sigmoid_f16_into(src: &[f16], dst: &mut [f32]) {
    for (d, s) in dst.iter_mut().zip(src) {
        *d = s.to_f32();
    }
    activate_in_place(Activation::Sigmoid, dst);
}

/// Applies `act` to every value in place, with [`Activation::apply`]'s bits:
/// ELU, sigmoid and softplus four lanes at a time, the others lane by lane.
pub(super) fn activate_in_place(act: Activation, x: &mut [f32]) {
    let mut chunks = x.chunks_exact_mut(4);
    for c in &mut chunks {
        // SAFETY: NEON is enabled for the whole build (the module's `cfg`);
        // `c` holds 4 f32 for the load and the store.
        unsafe { vst1q_f32(c.as_mut_ptr(), activate4(act, vld1q_f32(c.as_ptr()))) };
    }
    for v in chunks.into_remainder() {
        *v = act.apply(*v);
    }
}

/// `act(x)` in each lane.
#[target_feature(enable = "neon")]
fn activate4(act: Activation, x: float32x4_t) -> float32x4_t {
    match act {
        Activation::Elu(alpha) => elu4(alpha, x),
        Activation::Sigmoid => sigmoid4(x),
        Activation::Softplus { scale, offset } => vaddq_f32(vmulq_f32(softplus4(x), vdupq_n_f32(scale)), vdupq_n_f32(offset)),
        _ => lanewise(act, x),
    }
}

/// `act(x)` lane by lane, in the scalar code.
#[target_feature(enable = "neon")]
fn lanewise(act: Activation, x: float32x4_t) -> float32x4_t {
    let mut lanes = [0f32; 4];
    // SAFETY: `lanes` holds 4 f32.
    unsafe { vst1q_f32(lanes.as_mut_ptr(), x) };
    for l in &mut lanes {
        *l = act.apply(*l);
    }
    // SAFETY: as above.
    unsafe { vld1q_f32(lanes.as_ptr()) }
}

/// Lanes of `a` where `mask` is set, else of `b`.
#[inline]
#[target_feature(enable = "neon")]
fn select(mask: uint32x4_t, a: float32x4_t, b: float32x4_t) -> float32x4_t {
    vbslq_f32(mask, a, b)
}

/// The `i32` select.
#[inline]
#[target_feature(enable = "neon")]
fn select_i(mask: uint32x4_t, a: int32x4_t, b: int32x4_t) -> int32x4_t {
    vreinterpretq_s32_f32(vbslq_f32(mask, vreinterpretq_f32_s32(a), vreinterpretq_f32_s32(b)))
}

/// `|x|`'s bit pattern as `i32` (non-negative).
#[inline]
#[target_feature(enable = "neon")]
fn abs_bits(x: float32x4_t) -> int32x4_t {
    vandq_s32(vreinterpretq_s32_f32(x), vdupq_n_s32(0x7fff_ffff))
}

/// Lanes where the non-negative bit pattern `hx` exceeds `bits`.
#[inline]
#[target_feature(enable = "neon")]
fn above(hx: int32x4_t, bits: i32) -> uint32x4_t {
    vcgtq_s32(hx, vdupq_n_s32(bits))
}

/// NaN lanes.
#[inline]
#[target_feature(enable = "neon")]
fn is_nan(x: float32x4_t) -> uint32x4_t {
    vmvnq_u32(vceqq_f32(x, x))
}

/// `x > 0 ? x : alpha · expm1f(x)` in each lane, the scalar ELU's bits.
#[target_feature(enable = "neon")]
fn elu4(alpha: f32, x: float32x4_t) -> float32x4_t {
    let positive = vcgtq_f32(x, vdupq_n_f32(0.0));
    if vminvq_u32(positive) == u32::MAX {
        return x;
    }
    if vmaxvq_u32(is_nan(x)) != 0 {
        return lanewise(Activation::Elu(alpha), x);
    }
    // Positive lanes compute garbage here and are replaced by `x`.
    select(positive, x, vmulq_f32(vdupq_n_f32(alpha), expm1_nonpositive(x)))
}

/// libm's `expm1f(x)` for lanes with `x ≤ 0` (either zero included), not
/// NaN; other lanes get unspecified values.
#[target_feature(enable = "neon")]
fn expm1_nonpositive(x: float32x4_t) -> float32x4_t {
    let f = vdupq_n_f32;
    let hx = abs_bits(x);
    let huge = above(hx, M1_HUGE - 1);
    let reduce = above(hx, M1_HALF_LN2);
    let general = above(hx, M1_THREE_HALF_LN2 - 1);
    let tiny = vcgtq_s32(vdupq_n_s32(M1_TINY), hx);

    let k_general = vcvtq_s32_f32(vsubq_f32(vmulq_f32(f(INV_LN2), x), f(0.5)));
    let kf = select(general, vcvtq_f32_s32(k_general), select(reduce, f(-1.0), f(0.0)));
    let hi = vsubq_f32(x, vmulq_f32(kf, f(M1_LN2_HI)));
    let lo = vmulq_f32(kf, f(M1_LN2_LO));
    let r = vsubq_f32(hi, lo);
    let c = vsubq_f32(vsubq_f32(hi, r), lo);

    let hfx = vmulq_f32(f(0.5), r);
    let hxs = vmulq_f32(r, hfx);
    let r1 = vaddq_f32(f(1.0), vmulq_f32(hxs, vaddq_f32(f(Q1), vmulq_f32(hxs, f(Q2)))));
    let t3 = vsubq_f32(f(3.0), vmulq_f32(r1, hfx));
    let e0 = vmulq_f32(hxs, vdivq_f32(vsubq_f32(r1, t3), vsubq_f32(f(6.0), vmulq_f32(r, t3))));

    let y_k0 = vsubq_f32(r, vsubq_f32(vmulq_f32(r, e0), hxs));
    let e = vsubq_f32(vsubq_f32(vmulq_f32(r, vsubq_f32(e0, c)), c), hxs);
    let y_m1 = vsubq_f32(vmulq_f32(f(0.5), vsubq_f32(r, e)), f(0.5));
    let twopk = vreinterpretq_f32_s32(vshlq_n_s32::<23>(vaddq_s32(k_general, vdupq_n_s32(0x7f))));
    let y_k = vsubq_f32(vmulq_f32(vaddq_f32(vsubq_f32(r, e), f(1.0)), twopk), f(1.0));

    let reduced = select(vcltq_f32(kf, f(-1.0)), y_k, y_m1);
    let y = select(reduce, reduced, y_k0);
    let y = select(tiny, x, y);
    select(huge, f(-1.0), y)
}

/// `1 / (1 + expf(−x))` in each lane.
#[target_feature(enable = "neon")]
fn sigmoid4(x: float32x4_t) -> float32x4_t {
    // The sign bit flipped: the scalar `-x`, NaN included.
    let sign = vreinterpretq_u32_f32(vdupq_n_f32(-0.0));
    let neg = vreinterpretq_f32_u32(veorq_u32(vreinterpretq_u32_f32(x), sign));
    let one = vdupq_n_f32(1.0);
    vdivq_f32(one, vaddq_f32(one, expf4(neg)))
}

/// `x > 20 ? x : log1pf(expf(x))` in each lane (NaN: `x`, as libm returns it).
#[target_feature(enable = "neon")]
fn softplus4(x: float32x4_t) -> float32x4_t {
    select(vcgtq_f32(x, vdupq_n_f32(20.0)), x, log1pf4(expf4(x)))
}

/// libm's `expf(x)` in each lane, every input included.
#[target_feature(enable = "neon")]
fn expf4(x: float32x4_t) -> float32x4_t {
    let f = vdupq_n_f32;
    let i = vdupq_n_s32;
    let bits = vreinterpretq_s32_f32(x);
    let hx = abs_bits(x);
    let negative = vcgtq_s32(i(0), bits);
    let nan = is_nan(x);
    // x ≥ 88.722839 overflows (x · 2^127); x ≤ −103.972084 is 0.
    let overflow = vandq_u32_not(negative, above(hx, 0x42b1_7217));
    let zero = vandq_u32(negative, above(hx, 0x42cf_f1b4));
    let reduce = above(hx, 0x3eb1_7218);
    let general = above(hx, 0x3f85_1592);
    let tiny = vcgtq_s32(i(0x3900_0001), hx);

    let half = select(negative, f(-0.5), f(0.5));
    let k_general = vcvtq_s32_f32(vaddq_f32(vmulq_f32(f(INV_LN2), x), half));
    let k_pm1 = select_i(negative, i(-1), i(1));
    let k = select_i(general, k_general, select_i(reduce, k_pm1, i(0)));
    let kf = vcvtq_f32_s32(k);
    let hi = vsubq_f32(x, vmulq_f32(kf, f(EXP_LN2_HI)));
    let lo = vmulq_f32(kf, f(EXP_LN2_LO));
    let r = vsubq_f32(hi, lo);

    let xx = vmulq_f32(r, r);
    let c = vsubq_f32(r, vmulq_f32(xx, vaddq_f32(f(P1), vmulq_f32(xx, f(P2)))));
    let q = vdivq_f32(vmulq_f32(r, c), vsubq_f32(f(2.0), c));
    let y = vaddq_f32(f(1.0), vaddq_f32(vsubq_f32(q, lo), hi));
    let y = scalbnf4(y, k);

    let y = select(tiny, vaddq_f32(f(1.0), x), y);
    let y = select(overflow, vmulq_f32(x, f(f32::from_bits(0x7f00_0000))), y);
    let y = select(zero, f(0.0), y);
    select(nan, x, y)
}

/// `a & b` of two masks.
#[inline]
#[target_feature(enable = "neon")]
fn vandq_u32(a: uint32x4_t, b: uint32x4_t) -> uint32x4_t {
    vreinterpretq_u32_s32(vandq_s32(vreinterpretq_s32_u32(a), vreinterpretq_s32_u32(b)))
}

/// `!a & b` of two masks.
#[inline]
#[target_feature(enable = "neon")]
fn vandq_u32_not(a: uint32x4_t, b: uint32x4_t) -> uint32x4_t {
    vandq_u32(vmvnq_u32(a), b)
}

/// libm's `scalbnf(y, k)` for `−150 ≤ k ≤ 128` (what [`expf4`] produces).
#[target_feature(enable = "neon")]
fn scalbnf4(y: float32x4_t, k: int32x4_t) -> float32x4_t {
    let i = vdupq_n_s32;
    let big = vcgtq_s32(k, i(127));
    let small = vcgtq_s32(i(-126), k);
    let pre =
        select(big, vdupq_n_f32(f32::from_bits(0x7f00_0000)), select(small, vdupq_n_f32(f32::from_bits(0x0c80_0000)), vdupq_n_f32(1.0)));
    let shift = select_i(big, i(-127), select_i(small, i(102), i(0)));
    let n = vaddq_s32(k, shift);
    let scale = vreinterpretq_f32_s32(vshlq_n_s32::<23>(vaddq_s32(n, i(0x7f))));
    vmulq_f32(vmulq_f32(y, pre), scale)
}

/// libm's `log1pf(x)` in each lane with `x ≥ +0`, `+∞` or NaN (what `expf`
/// returns); other lanes get unspecified values.
#[target_feature(enable = "neon")]
fn log1pf4(x: float32x4_t) -> float32x4_t {
    let f = vdupq_n_f32;
    let i = vdupq_n_s32;
    let ix = vreinterpretq_s32_f32(x);
    let keep = vorrq_u32(vcgtq_s32(i(0x3380_0000), ix), vcgtq_s32(ix, i(0x7f7f_ffff)));
    let reduce = above(ix, 0x3ed4_13cf);

    let u = vaddq_f32(f(1.0), x);
    let iu = vaddq_s32(vreinterpretq_s32_f32(u), i(0x3f80_0000 - 0x3f35_04f3));
    let k = vsubq_s32(vreinterpretq_s32_u32(vshrq_n_u32::<23>(vreinterpretq_u32_s32(iu))), i(0x7f));
    let c_big = vsubq_f32(f(1.0), vsubq_f32(u, x));
    let c_small = vsubq_f32(x, vsubq_f32(u, f(1.0)));
    let c = vdivq_f32(select(vcgtq_s32(k, i(1)), c_big, c_small), u);
    let c = select(vcgtq_s32(k, i(24)), f(0.0), c);
    let f_red = vsubq_f32(vreinterpretq_f32_s32(vaddq_s32(vandq_s32(iu, i(0x007f_ffff)), i(0x3f35_04f3))), f(1.0));

    let fr = select(reduce, f_red, x);
    let c = select(reduce, c, f(0.0));
    let dk = select(reduce, vcvtq_f32_s32(k), f(0.0));

    let s = vdivq_f32(fr, vaddq_f32(f(2.0), fr));
    let z = vmulq_f32(s, s);
    let w = vmulq_f32(z, z);
    let t1 = vmulq_f32(w, vaddq_f32(f(LG2), vmulq_f32(w, f(LG4))));
    let t2 = vmulq_f32(z, vaddq_f32(f(LG1), vmulq_f32(w, f(LG3))));
    let r = vaddq_f32(t2, t1);
    let hfsq = vmulq_f32(vmulq_f32(f(0.5), fr), fr);
    let v = vaddq_f32(vmulq_f32(s, vaddq_f32(hfsq, r)), vaddq_f32(vmulq_f32(dk, f(LOG_LN2_LO)), c));
    let v = vaddq_f32(vaddq_f32(vsubq_f32(v, hfsq), fr), vmulq_f32(dk, f(LOG_LN2_HI)));
    select(keep, x, v)
}
