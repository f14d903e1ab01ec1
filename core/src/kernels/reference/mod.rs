//! Portable scalar reference kernels. Every optimized kernel is tested
//! bit-for-bit against these.
//!
//! Lengths are checked once at the top of each kernel; a wrong length returns
//! [`Error::BadLength`] naming the argument.

use half::f16;

use super::{Activation, Conv2d, Pool2d, PoolKind, ResizeMode, Upsample};
use crate::error::{Error, Result};

fn check(ok: bool, what: &'static str) -> Result<()> {
    if ok {
        Ok(())
    } else {
        Err(Error::BadLength(what))
    }
}

/// 2-D convolution (see [`Conv2d`]).
///
/// Accumulation order per output element `(co, oy, ox)`: `acc = bias[co]`;
/// then for input channel `ci` ascending over the concatenation (input 0's
/// channels first), `ky` ascending, `kx` ascending, skipping taps outside the
/// input: `acc = fmaf(w, x, acc)`; then `acc = acc + residual` (one f32 add);
/// then the activation; then rounding to f16.
pub fn conv2d(p: &Conv2d, x0: &[f16], x1: &[f16], w: &[f16], b: &[f16], residual: Option<&[f16]>, y: &mut [f16]) -> Result<()> {
    check_conv(p, x0, x1, w, b, residual, y)?;
    conv2d_channels(p, x0, x1, w, b, residual, 0..p.cout as usize, y);
    Ok(())
}

/// Output channels `cos` of [`conv2d`] into `y_part` (those channels' planes,
/// contiguous, `cos.len() · out_h · out_w` values). Lengths must have passed
/// [`check_conv`] for the whole output.
#[allow(clippy::too_many_arguments)]
pub(crate) fn conv2d_channels(
    p: &Conv2d,
    x0: &[f16],
    x1: &[f16],
    w: &[f16],
    b: &[f16],
    residual: Option<&[f16]>,
    cos: core::ops::Range<usize>,
    y_part: &mut [f16],
) {
    conv2d_channels_with(libm::fmaf, p, x0, x1, w, b, residual, cos, y_part)
}

/// [`conv2d_channels`] with a given multiply-add (see [`conv_point_with`]).
/// A backend passes its hardware's and gets the reference's bits.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(crate) fn conv2d_channels_with<F: Fn(f32, f32, f32) -> f32 + Copy>(
    fma: F,
    p: &Conv2d,
    x0: &[f16],
    x1: &[f16],
    w: &[f16],
    b: &[f16],
    residual: Option<&[f16]>,
    cos: core::ops::Range<usize>,
    y_part: &mut [f16],
) {
    let (out_h, out_w) = (p.out_h as usize, p.out_w as usize);
    for (j, co) in cos.enumerate() {
        for oy in 0..out_h {
            for ox in 0..out_w {
                y_part[(j * out_h + oy) * out_w + ox] = conv_point_with(fma, p, x0, x1, w, b, residual, co, oy, ox);
            }
        }
    }
}

/// The length checks of [`conv2d`], shared with the optimized kernels.
pub(crate) fn check_conv(p: &Conv2d, x0: &[f16], x1: &[f16], w: &[f16], b: &[f16], residual: Option<&[f16]>, y: &[f16]) -> Result<()> {
    check(x0.len() == p.in_len(0), "conv2d x0")?;
    check(x1.len() == p.in_len(1), "conv2d x1")?;
    check(w.len() == p.weight_len(), "conv2d weight")?;
    check(b.len() == p.cout as usize, "conv2d bias")?;
    check(y.len() == p.out_len(), "conv2d output")?;
    check(residual.is_none_or(|r| r.len() == p.out_len()), "conv2d residual")?;
    check(p.sh > 0 && p.sw > 0, "conv2d stride")
}

/// One output element of [`conv2d`], in the documented order, with the
/// multiply-add `fma(w, x, acc) = w·x + acc`, which must round once:
/// `libm::fmaf`, a hardware fused multiply-add, or `acc + w * x` (the
/// product of two f16 values is exact in f32, so only the add rounds; see
/// [`super::portable`]). Lengths must have passed [`check_conv`].
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(crate) fn conv_point_with<F: Fn(f32, f32, f32) -> f32>(
    fma: F,
    p: &Conv2d,
    x0: &[f16],
    x1: &[f16],
    w: &[f16],
    b: &[f16],
    residual: Option<&[f16]>,
    co: usize,
    oy: usize,
    ox: usize,
) -> f16 {
    let (in_h, in_w) = (p.in_h as isize, p.in_w as isize);
    let (kh, kw) = (p.kh as usize, p.kw as usize);
    let plane = p.in_h as usize * p.in_w as usize;
    let cin = p.cin_total();
    let wo = &w[co * cin * kh * kw..(co + 1) * cin * kh * kw];
    let mut acc = b[co].to_f32();
    for ci in 0..cin {
        let (src, c) = if ci < p.cin[0] as usize { (x0, ci) } else { (x1, ci - p.cin[0] as usize) };
        let xc = &src[c * plane..(c + 1) * plane];
        for ky in 0..kh {
            let iy = (oy * p.sh as usize + ky) as isize - p.pad_top as isize;
            if iy < 0 || iy >= in_h {
                continue;
            }
            for kx in 0..kw {
                let ix = (ox * p.sw as usize + kx) as isize - p.pad_left as isize;
                if ix < 0 || ix >= in_w {
                    continue;
                }
                let xv = xc[iy as usize * p.in_w as usize + ix as usize].to_f32();
                let wv = wo[(ci * kh + ky) * kw + kx].to_f32();
                acc = fma(wv, xv, acc);
            }
        }
    }
    if let Some(r) = residual {
        acc += r[(co * p.out_h as usize + oy) * p.out_w as usize + ox].to_f32();
    }
    f16::from_f32(p.act.apply(acc))
}

/// 2-D max or average pooling (see [`Pool2d`]).
///
/// Per output element: taps in `ky`, `kx` ascending order; max ignores padded
/// taps (−∞ if none is inside); average sums the inside taps in f32 (plain
/// adds) and divides once by the count (inside taps, or window positions
/// within the padded extent with `count_include_pad`).
pub fn pool2d(p: &Pool2d, x: &[f16], y: &mut [f16]) -> Result<()> {
    let plane = p.in_h as usize * p.in_w as usize;
    let out_plane = p.out_h as usize * p.out_w as usize;
    check(x.len() == p.c as usize * plane, "pool2d input")?;
    check(y.len() == p.c as usize * out_plane, "pool2d output")?;
    check(p.sh > 0 && p.sw > 0 && p.dh > 0 && p.dw > 0, "pool2d stride/dilation")?;
    for c in 0..p.c as usize {
        let xc = &x[c * plane..(c + 1) * plane];
        for oy in 0..p.out_h as usize {
            for ox in 0..p.out_w as usize {
                y[c * out_plane + oy * p.out_w as usize + ox] = pool_point(p, xc, oy, ox);
            }
        }
    }
    Ok(())
}

/// One output element of [`pool2d`] from one channel's plane `xc`.
pub(crate) fn pool_point(p: &Pool2d, xc: &[f16], oy: usize, ox: usize) -> f16 {
    let [pt, pl, pb, pr] = p.pads.map(|v| v as isize);
    let (in_h, in_w) = (p.in_h as isize, p.in_w as isize);
    let mut max = f32::NEG_INFINITY;
    let mut sum = 0.0f32;
    let (mut inside, mut padded) = (0u32, 0u32);
    for ky in 0..p.kh as isize {
        let iy = oy as isize * p.sh as isize + ky * p.dh as isize - pt;
        for kx in 0..p.kw as isize {
            let ix = ox as isize * p.sw as isize + kx * p.dw as isize - pl;
            if iy >= 0 && iy < in_h && ix >= 0 && ix < in_w {
                let v = xc[iy as usize * p.in_w as usize + ix as usize].to_f32();
                max = if v > max { v } else { max };
                sum += v;
                inside += 1;
            } else if iy >= -pt && iy < in_h + pb && ix >= -pl && ix < in_w + pr {
                padded += 1;
            }
        }
    }
    let v = match p.kind {
        PoolKind::Max => max,
        PoolKind::Avg { count_include_pad } => {
            let n = if count_include_pad { inside + padded } else { inside };
            if n == 0 {
                0.0
            } else {
                sum / n as f32
            }
        }
    };
    f16::from_f32(v)
}

/// Upsampling by integer factors (see [`Upsample`]).
///
/// Bilinear: with source coordinates `sy`, `sx`, `y0 = floor(sy)`, `y1 =
/// min(y0 + 1, in_h − 1)`, `ly = sy − y0` (same in x), the value is
/// `top + ly·(bottom − top)` with `top = a + lx·(b − a)`, `bottom = c + lx·(d −
/// c)`, each step one f32 multiply and one add (unfused).
pub fn upsample(p: &Upsample, x: &[f16], y: &mut [f16]) -> Result<()> {
    let (ih, iw) = (p.in_h as usize, p.in_w as usize);
    let (oh, ow) = (p.out_h() as usize, p.out_w() as usize);
    check(x.len() == p.c as usize * ih * iw, "upsample input")?;
    check(y.len() == p.c as usize * oh * ow, "upsample output")?;
    check(p.fy > 0 && p.fx > 0 && ih > 0 && iw > 0, "upsample factors")?;
    let coord = |o: usize, n_in: usize, n_out: usize, f: u8| -> (usize, usize, f32) {
        let s = match p.mode {
            ResizeMode::Nearest => return ((o / f as usize).min(n_in - 1), 0, 0.0),
            ResizeMode::BilinearHalfPixel => ((o as f32 + 0.5) / f as f32 - 0.5).max(0.0),
            ResizeMode::BilinearAlignCorners => {
                if n_out > 1 {
                    o as f32 * (n_in - 1) as f32 / (n_out - 1) as f32
                } else {
                    0.0
                }
            }
        };
        let i0 = (libm::floorf(s) as usize).min(n_in - 1);
        let i1 = (i0 + 1).min(n_in - 1);
        (i0, i1, s - i0 as f32)
    };
    for c in 0..p.c as usize {
        let xc = &x[c * ih * iw..(c + 1) * ih * iw];
        let yc = &mut y[c * oh * ow..(c + 1) * oh * ow];
        for oy in 0..oh {
            let (y0, y1, ly) = coord(oy, ih, oh, p.fy);
            for ox in 0..ow {
                let (x0, x1, lx) = coord(ox, iw, ow, p.fx);
                let v = if p.mode == ResizeMode::Nearest {
                    xc[y0 * iw + x0].to_f32()
                } else {
                    let a = xc[y0 * iw + x0].to_f32();
                    let b = xc[y0 * iw + x1].to_f32();
                    let cc = xc[y1 * iw + x0].to_f32();
                    let d = xc[y1 * iw + x1].to_f32();
                    let top = a + lx * (b - a);
                    let bottom = cc + lx * (d - cc);
                    top + ly * (bottom - top)
                };
                yc[oy * ow + ox] = f16::from_f32(v);
            }
        }
    }
    Ok(())
}

/// Per-channel global average and maximum of `x` (`c × hw`).
///
/// Average: f32 sum over pixels in order (plain adds), divided once by `hw`.
pub fn global_avg_max_pool(c: usize, hw: usize, x: &[f16], avg: &mut [f16], max: &mut [f16]) -> Result<()> {
    check(hw > 0 && x.len() == c * hw, "global pool input")?;
    check(avg.len() == c && max.len() == c, "global pool outputs")?;
    for ch in 0..c {
        let (mut s, mut m) = (0.0f32, f32::NEG_INFINITY);
        for &v in &x[ch * hw..(ch + 1) * hw] {
            let v = v.to_f32();
            s += v;
            m = if v > m { v } else { m };
        }
        avg[ch] = f16::from_f32(s / hw as f32);
        max[ch] = f16::from_f32(m);
    }
    Ok(())
}

/// Per-pixel mean and maximum over channels of `x` (`c × hw`): the two maps
/// of spatial attention. Mean: f32 sum over channels in order, divided once by `c`.
pub fn channel_mean_max(c: usize, hw: usize, x: &[f16], mean: &mut [f16], max: &mut [f16]) -> Result<()> {
    check(c > 0 && x.len() == c * hw, "channel_mean_max input")?;
    check(mean.len() == hw && max.len() == hw, "channel_mean_max outputs")?;
    for i in 0..hw {
        (mean[i], max[i]) = mean_max_at(c, hw, x, i);
    }
    Ok(())
}

/// Mean and maximum over the `c` channels of pixel `i` (see [`channel_mean_max`]).
pub(crate) fn mean_max_at(c: usize, hw: usize, x: &[f16], i: usize) -> (f16, f16) {
    let (mut s, mut m) = (0.0f32, f32::NEG_INFINITY);
    for ch in 0..c {
        let v = x[ch * hw + i].to_f32();
        s += v;
        m = if v > m { v } else { m };
    }
    (f16::from_f32(s / c as f32), f16::from_f32(m))
}

/// Fully connected layer: `y[o] = round(act(b[o] + Σ_i w[o, i]·x[i]))`,
/// `w` is `n_out × n_in`; accumulation `acc = b[o]`, then `fmaf` over `i` ascending.
pub fn linear(act: Activation, w: &[f16], b: &[f16], x: &[f16], y: &mut [f16]) -> Result<()> {
    let (n_in, n_out) = (x.len(), y.len());
    check(w.len() == n_in * n_out && b.len() == n_out, "linear weights")?;
    for (o, out) in y.iter_mut().enumerate() {
        *out = f16::from_f32(act.apply(dot(b[o], &w[o * n_in..(o + 1) * n_in], x)));
    }
    Ok(())
}

#[inline]
fn dot(bias: f16, w: &[f16], x: &[f16]) -> f32 {
    let mut acc = bias.to_f32();
    for (&wv, &xv) in w.iter().zip(x) {
        acc = libm::fmaf(wv.to_f32(), xv.to_f32(), acc);
    }
    acc
}

/// Channel attention of a DE module: `A_c = σ(MLP(avg) + MLP(max))`, the MLP
/// shared: `MLP(v) = W2·relu(W1·v + b1) + b2`, `W1` is `hid × c`, `W2` is `c × hid`.
///
/// The hidden activations are stored values (rounded to f16, in `hidden`,
/// `2·hid`: avg branch then max branch); each branch's second layer is an f32
/// [`linear`]-ordered dot product, the two are added in f32 (avg + max), then σ,
/// then rounding.
#[allow(clippy::too_many_arguments)]
pub fn channel_attention(
    avg: &[f16],
    max: &[f16],
    w1: &[f16],
    b1: &[f16],
    w2: &[f16],
    b2: &[f16],
    hidden: &mut [f16],
    a_c: &mut [f16],
) -> Result<()> {
    let c = avg.len();
    let hid = b1.len();
    check(max.len() == c && a_c.len() == c && b2.len() == c, "channel_attention vectors")?;
    check(w1.len() == hid * c && w2.len() == c * hid, "channel_attention weights")?;
    check(hidden.len() == 2 * hid, "channel_attention hidden")?;
    let (ha, hm) = hidden.split_at_mut(hid);
    linear(Activation::Relu, w1, b1, avg, ha)?;
    linear(Activation::Relu, w1, b1, max, hm)?;
    for (o, out) in a_c.iter_mut().enumerate() {
        let wo = &w2[o * hid..(o + 1) * hid];
        let s = dot(b2[o], wo, ha) + dot(b2[o], wo, hm);
        *out = f16::from_f32(super::sigmoid(s));
    }
    Ok(())
}

/// In place `x[ch, i] = round(x[ch, i] · s[ch])` for `x` of `c × hw`.
pub fn scale_channels(hw: usize, s: &[f16], x: &mut [f16]) -> Result<()> {
    check(hw > 0 && x.len() == s.len() * hw, "scale_channels")?;
    for (xc, &sv) in x.chunks_exact_mut(hw).zip(s) {
        let sv = sv.to_f32();
        for v in xc {
            *v = f16::from_f32(v.to_f32() * sv);
        }
    }
    Ok(())
}

/// In place `x[ch, i] = round(x[ch, i] · s[i])` for `x` of `c × hw`, `s` of `hw`.
pub fn scale_pixels(s: &[f16], x: &mut [f16]) -> Result<()> {
    check(!s.is_empty() && x.len() % s.len() == 0, "scale_pixels")?;
    for xc in x.chunks_exact_mut(s.len()) {
        for (v, &sv) in xc.iter_mut().zip(s) {
            *v = f16::from_f32(v.to_f32() * sv.to_f32());
        }
    }
    Ok(())
}

/// `dst[i] = sigmoid(src[i])` as f32 (PoseNet's mask plane); `dst` and `src`
/// of equal length (extra values of either are left alone).
pub fn sigmoid_f16_into(src: &[f16], dst: &mut [f32]) {
    for (d, s) in dst.iter_mut().zip(src) {
        *d = super::sigmoid(s.to_f32());
    }
}
