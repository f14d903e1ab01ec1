//! Every reference kernel against a naive f64 implementation on seeded random
//! shapes and values.
//!
//! Bound: the f16 result `y` of an exact value `r` (computed in f64 from the
//! same f16 inputs) satisfies `|y − r| ≤ ulp16(r) / 2 + n · 2⁻²³ · Σ|terms| + 2⁻²⁴`:
//! one f16 rounding, plus f32 rounding of an `n`-term accumulation (each of the
//! `n` steps contributes at most one f32 half-ulp of the running magnitude,
//! itself at most Σ|terms|), plus one f16 subnormal half-step.

mod common;

use dpvo_core::flash_writer::SplitMix64;
use dpvo_core::kernels::{self, Activation, Conv2d, Pool2d, PoolKind, ResizeMode, Upsample};
use half::f16;

fn rand_vec(rng: &mut SplitMix64, n: usize, scale: f32) -> Vec<f16> {
    (0..n).map(|_| f16::from_f32(scale * rng.uniform_pm1())).collect()
}

fn half_ulp16(r: f64) -> f64 {
    let a = r.abs().max(6.1e-5);
    let e = a.log2().floor();
    2f64.powf(e - 10.0) / 2.0
}

fn assert_close(y: f16, r: f64, n: usize, mag: f64, what: &str) {
    let bound = half_ulp16(r) * 1.0001 + n as f64 * 2f64.powi(-23) * mag + 2f64.powi(-24);
    let err = (y.to_f64() - r).abs();
    assert!(err <= bound, "{what}: got {} want {r} (err {err:e} > bound {bound:e})", y.to_f64());
}

fn act64(act: Activation, x: f64) -> f64 {
    match act {
        Activation::None => x,
        Activation::Relu => x.max(0.0),
        Activation::Elu(a) => {
            if x > 0.0 {
                x
            } else {
                a as f64 * (x.exp() - 1.0)
            }
        }
        Activation::Sigmoid => 1.0 / (1.0 + (-x).exp()),
        Activation::Softplus { scale, offset } => (1.0 + x.exp()).ln() * scale as f64 + offset as f64,
    }
}

#[test]
fn conv2d_matches_f64_on_random_shapes() {
    let mut rng = SplitMix64(7);
    let acts =
        [Activation::None, Activation::Relu, Activation::Elu(1.0), Activation::Sigmoid, Activation::Softplus { scale: 1.0, offset: 0.01 }];
    for case in 0..60 {
        let pick = |rng: &mut SplitMix64, lo: u64, hi: u64| (lo + rng.next_u64() % (hi - lo + 1)) as u16;
        let cin = [pick(&mut rng, 1, 6), if case % 3 == 0 { pick(&mut rng, 1, 4) } else { 0 }];
        let cout = pick(&mut rng, 1, 5);
        let (in_h, in_w) = (pick(&mut rng, 1, 11), pick(&mut rng, 1, 13));
        let (kh, kw) = (pick(&mut rng, 1, 5) as u8, pick(&mut rng, 1, 7) as u8);
        let (sh, sw) = (pick(&mut rng, 1, 3) as u8, pick(&mut rng, 1, 3) as u8);
        let (pt, pl) = (pick(&mut rng, 0, kh as u64 - 1) as u8, pick(&mut rng, 0, kw as u64 - 1) as u8);
        let out_h = (in_h + pt as u16).saturating_sub(kh as u16) / sh as u16 + 1;
        let out_w = (in_w + pl as u16).saturating_sub(kw as u16) / sw as u16 + 1;
        let act = acts[case % acts.len()];
        let p = Conv2d { cin, cout, in_h, in_w, out_h, out_w, kh, kw, sh, sw, pad_top: pt, pad_left: pl, act };
        let x0 = rand_vec(&mut rng, p.in_len(0), 2.0);
        let x1 = rand_vec(&mut rng, p.in_len(1), 2.0);
        let w = rand_vec(&mut rng, p.weight_len(), 0.5);
        let b = rand_vec(&mut rng, cout as usize, 0.5);
        let res = if case % 2 == 0 { Some(rand_vec(&mut rng, p.out_len(), 1.0)) } else { None };
        let mut y = vec![f16::ZERO; p.out_len()];
        kernels::conv2d(&p, &x0, &x1, &w, &b, res.as_deref(), &mut y).unwrap();
        let cin_t = p.cin_total();
        let (ih, iw) = (in_h as usize, in_w as usize);
        for co in 0..cout as usize {
            for oy in 0..out_h as usize {
                for ox in 0..out_w as usize {
                    let mut acc = b[co].to_f64();
                    let mut mag = acc.abs();
                    let mut n = 1;
                    for ci in 0..cin_t {
                        for ky in 0..kh as usize {
                            for kx in 0..kw as usize {
                                let iy = (oy * sh as usize + ky) as isize - pt as isize;
                                let ix = (ox * sw as usize + kx) as isize - pl as isize;
                                if iy < 0 || ix < 0 || iy >= ih as isize || ix >= iw as isize {
                                    continue;
                                }
                                let xv = if ci < cin[0] as usize {
                                    x0[(ci * ih + iy as usize) * iw + ix as usize]
                                } else {
                                    x1[((ci - cin[0] as usize) * ih + iy as usize) * iw + ix as usize]
                                };
                                let t = w[((co * cin_t + ci) * kh as usize + ky) * kw as usize + kx].to_f64() * xv.to_f64();
                                acc += t;
                                mag += t.abs();
                                n += 1;
                            }
                        }
                    }
                    let i = (co * out_h as usize + oy) * out_w as usize + ox;
                    if let Some(r) = &res {
                        acc += r[i].to_f64();
                        mag += r[i].to_f64().abs();
                        n += 1;
                    }
                    // Activations here are 1-Lipschitz, so the pre-activation bound carries over;
                    // libm's exp/log add a few f32 ulps, covered by one extra term.
                    assert_close(y[i], act64(act, acc), n + 2, mag + 1.0, &format!("conv case {case} {p:?}"));
                }
            }
        }
    }
}

#[test]
fn pool_upsample_and_reductions_match_f64() {
    let mut rng = SplitMix64(11);
    for case in 0..40 {
        let c = 1 + (rng.next_u64() % 4) as u16;
        let (h, w) = (1 + (rng.next_u64() % 9) as u16, 1 + (rng.next_u64() % 9) as u16);
        let x = rand_vec(&mut rng, c as usize * h as usize * w as usize, 4.0);
        // 3×3 / 2 pad 1 pooling, max and average (count_include_pad both ways).
        for kind in [PoolKind::Max, PoolKind::Avg { count_include_pad: false }, PoolKind::Avg { count_include_pad: true }] {
            let out = |n: u16| kernels::pool_out_size(n, 3, 2, 1, 1, 1, false);
            let p =
                Pool2d { kind, c, in_h: h, in_w: w, out_h: out(h), out_w: out(w), kh: 3, kw: 3, sh: 2, sw: 2, dh: 1, dw: 1, pads: [1; 4] };
            let mut y = vec![f16::ZERO; c as usize * p.out_h as usize * p.out_w as usize];
            kernels::pool2d(&p, &x, &mut y).unwrap();
            for ch in 0..c as usize {
                for oy in 0..p.out_h as usize {
                    for ox in 0..p.out_w as usize {
                        let mut vals = vec![];
                        let mut window = 0;
                        for ky in 0..3isize {
                            for kx in 0..3isize {
                                let (iy, ix) = (oy as isize * 2 + ky - 1, ox as isize * 2 + kx - 1);
                                if iy >= -1 && iy <= h as isize && ix >= -1 && ix <= w as isize {
                                    window += 1;
                                }
                                if iy >= 0 && ix >= 0 && iy < h as isize && ix < w as isize {
                                    vals.push(x[(ch * h as usize + iy as usize) * w as usize + ix as usize].to_f64());
                                }
                            }
                        }
                        let r = match kind {
                            PoolKind::Max => vals.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
                            PoolKind::Avg { count_include_pad } => {
                                vals.iter().sum::<f64>() / if count_include_pad { window } else { vals.len() } as f64
                            }
                        };
                        let mag: f64 = vals.iter().map(|v| v.abs()).sum();
                        let got = y[(ch * p.out_h as usize + oy) * p.out_w as usize + ox];
                        assert_close(got, r, vals.len() + 1, mag, &format!("pool {kind:?} case {case}"));
                    }
                }
            }
        }
        // 2× upsampling, all three modes.
        for mode in [ResizeMode::Nearest, ResizeMode::BilinearHalfPixel, ResizeMode::BilinearAlignCorners] {
            let p = Upsample { mode, c, in_h: h, in_w: w, fy: 2, fx: 2 };
            let (oh, ow) = (p.out_h() as usize, p.out_w() as usize);
            let mut y = vec![f16::ZERO; c as usize * oh * ow];
            kernels::upsample(&p, &x, &mut y).unwrap();
            let src = |o: usize, n: usize, no: usize| -> f64 {
                match mode {
                    ResizeMode::Nearest => (o / 2) as f64,
                    ResizeMode::BilinearHalfPixel => ((o as f64 + 0.5) / 2.0 - 0.5).clamp(0.0, (n - 1) as f64),
                    ResizeMode::BilinearAlignCorners => {
                        if no > 1 {
                            o as f64 * (n - 1) as f64 / (no - 1) as f64
                        } else {
                            0.0
                        }
                    }
                }
            };
            for ch in 0..c as usize {
                let at = |yy: usize, xx: usize| x[(ch * h as usize + yy) * w as usize + xx].to_f64();
                for oy in 0..oh {
                    for ox in 0..ow {
                        let (sy, sx) = (src(oy, h as usize, oh), src(ox, w as usize, ow));
                        let (y0, x0) = (sy.floor() as usize, sx.floor() as usize);
                        let (y1, x1) = ((y0 + 1).min(h as usize - 1), (x0 + 1).min(w as usize - 1));
                        let (ly, lx) = (sy - y0 as f64, sx - x0 as f64);
                        let r = (1.0 - ly) * ((1.0 - lx) * at(y0, x0) + lx * at(y0, x1)) + ly * ((1.0 - lx) * at(y1, x0) + lx * at(y1, x1));
                        let got = y[(ch * oh + oy) * ow + ox];
                        assert_close(got, r, 8, 4.0 * 4.0, &format!("upsample {mode:?}"));
                    }
                }
            }
        }
        // Global pools and channel reductions.
        let hw = h as usize * w as usize;
        let (mut avg, mut mx) = (vec![f16::ZERO; c as usize], vec![f16::ZERO; c as usize]);
        kernels::global_avg_max_pool(c as usize, hw, &x, &mut avg, &mut mx).unwrap();
        for ch in 0..c as usize {
            let v: Vec<f64> = x[ch * hw..(ch + 1) * hw].iter().map(|v| v.to_f64()).collect();
            let mag: f64 = v.iter().map(|a| a.abs()).sum::<f64>() / hw as f64;
            assert_close(avg[ch], v.iter().sum::<f64>() / hw as f64, hw + 1, mag, "global avg");
            assert_eq!(mx[ch].to_f64(), v.iter().cloned().fold(f64::NEG_INFINITY, f64::max), "global max");
        }
        let (mut mean, mut cmax) = (vec![f16::ZERO; hw], vec![f16::ZERO; hw]);
        kernels::channel_mean_max(c as usize, hw, &x, &mut mean, &mut cmax).unwrap();
        for i in 0..hw {
            let v: Vec<f64> = (0..c as usize).map(|ch| x[ch * hw + i].to_f64()).collect();
            let mag: f64 = v.iter().map(|a| a.abs()).sum::<f64>() / c as f64;
            assert_close(mean[i], v.iter().sum::<f64>() / c as f64, c as usize + 1, mag, "channel mean");
            assert_eq!(cmax[i].to_f64(), v.iter().cloned().fold(f64::NEG_INFINITY, f64::max), "channel max");
        }
    }
}

#[test]
fn linear_attention_and_elementwise_match_f64() {
    let mut rng = SplitMix64(5);
    for _ in 0..30 {
        let c = 1 + (rng.next_u64() % 40) as usize;
        let hid = 1 + (rng.next_u64() % 8) as usize;
        let (avg, max) = (rand_vec(&mut rng, c, 2.0), rand_vec(&mut rng, c, 2.0));
        let (w1, b1) = (rand_vec(&mut rng, hid * c, 0.5), rand_vec(&mut rng, hid, 0.2));
        let (w2, b2) = (rand_vec(&mut rng, c * hid, 0.5), rand_vec(&mut rng, c, 0.2));
        let mut hidden = vec![f16::ZERO; 2 * hid];
        let mut a_c = vec![f16::ZERO; c];
        kernels::channel_attention(&avg, &max, &w1, &b1, &w2, &b2, &mut hidden, &mut a_c).unwrap();
        let mlp1 = |v: &[f16], j: usize| -> (f64, f64) {
            let mut acc = b1[j].to_f64();
            let mut mag = acc.abs();
            for i in 0..c {
                let t = w1[j * c + i].to_f64() * v[i].to_f64();
                acc += t;
                mag += t.abs();
            }
            (acc.max(0.0), mag)
        };
        for j in 0..hid {
            let (ra, ma) = mlp1(&avg, j);
            let (rm, mm) = mlp1(&max, j);
            assert_close(hidden[j], ra, c + 1, ma, "hidden avg");
            assert_close(hidden[hid + j], rm, c + 1, mm, "hidden max");
        }
        for o in 0..c {
            // Second layer from the stored (rounded) hidden values, as the contract says.
            let mut s = 2.0 * b2[o].to_f64();
            let mut mag = s.abs();
            for j in 0..hid {
                let t = w2[o * hid + j].to_f64() * (hidden[j].to_f64() + hidden[hid + j].to_f64());
                s += t;
                mag += t.abs();
            }
            assert_close(a_c[o], 1.0 / (1.0 + (-s).exp()), 2 * hid + 4, mag, "channel attention");
        }
        // the activations, on f16 inputs, rounded to f16
        let n = 1 + (rng.next_u64() % 50) as usize;
        let a = rand_vec(&mut rng, n, 8.0);
        for act in [Activation::Relu, Activation::Elu(1.0), Activation::Sigmoid, Activation::Softplus { scale: 2.0, offset: 0.5 }] {
            for &x in &a {
                let r = act64(act, x.to_f64());
                assert_close(f16::from_f32(act.apply(x.to_f32())), r, 4, r.abs() + 1.0, "activation");
            }
        }
    }
}

#[test]
fn kernels_reject_wrong_lengths_without_panicking() {
    let p = Conv2d::same([2, 0], 3, 4, 4, 3, 1, Activation::None);
    let x = vec![f16::ZERO; 31];
    let w = vec![f16::ZERO; p.weight_len()];
    let b = vec![f16::ZERO; 3];
    let mut y = vec![f16::ZERO; p.out_len()];
    assert!(kernels::conv2d(&p, &x, &[], &w, &b, None, &mut y).is_err());
    let mut short = vec![f16::ZERO; 3];
    assert!(kernels::scale_pixels(&[], &mut short).is_err());
}
