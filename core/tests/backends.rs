//! Every kernel backend against the scalar reference: bit-identical outputs
//! on random shapes (odd sizes, both strides, borders, concatenated inputs,
//! residuals, every activation), signed zeros and non-finite values, and on
//! both whole networks, serially and with every convolution split across
//! threads. [`backend_tests!`] instantiates the same tests for each backend
//! of the target; a backend the CPU lacks is reported and skipped.

mod common;

use dpvo_core::flash_writer::SplitMix64;
use dpvo_core::kernels::{self, Activation, Backend, Conv2d};
use dpvo_core::nets::parallel::{ConvPart, Parallelism};
use dpvo_core::{DepthNet, FlashImage, Frame, NetSpec, PoseNet, PoseOutput, Preset};
use half::f16;

/// The bit-identity tests for the backend `$backend` (an
/// `Option<&'static Backend>`: `None` where the CPU lacks it).
macro_rules! backend_tests {
    ($name:ident, $backend:expr) => {
        mod $name {
            use super::*;

            fn backend() -> Option<&'static Backend> {
                let b: Option<&'static Backend> = $backend;
                if b.is_none() {
                    eprintln!("{}: skipped, this CPU lacks the backend", stringify!($name));
                }
                b
            }

            #[test]
            fn conv2d_is_bit_identical_on_random_shapes() {
                backend().map(super::conv2d_random_shapes);
            }

            #[test]
            fn conv2d_is_bit_identical_on_blocking_edge_cases() {
                backend().map(super::conv2d_blocking_edge_cases);
            }

            #[test]
            fn conv2d_channel_lanes_are_bit_identical() {
                backend().map(super::conv2d_channel_lanes);
            }

            #[test]
            fn conv2d_matches_signed_zeros_and_non_finite_weights() {
                backend().map(super::conv2d_signed_zeros_and_non_finite_weights);
            }

            #[test]
            fn de_pixel_kernels_are_bit_identical() {
                backend().map(super::de_pixel_kernels);
            }

            #[test]
            fn upsample_is_bit_identical() {
                backend().map(super::upsample_cases);
            }

            #[test]
            fn pool2d_is_bit_identical() {
                backend().map(super::pool2d_cases);
            }

            #[test]
            fn whole_networks_are_bit_identical_with_any_split() {
                backend().map(super::whole_networks);
            }
        }
    };
}

backend_tests!(portable, Backend::by_name("portable"));
#[cfg(target_arch = "x86_64")]
backend_tests!(x86_64_avx2, kernels::x86_64::avx2());
#[cfg(target_arch = "x86_64")]
backend_tests!(x86_64_avx512, kernels::x86_64::avx512());
#[cfg(all(target_arch = "aarch64", target_feature = "neon"))]
backend_tests!(aarch64_neon, Some(&kernels::aarch64::NEON));

/// The run-time choice on x86-64 agrees with the standard library's
/// detection: AVX-512 where the CPU has AVX-512F (and AVX2, FMA, F16C),
/// else AVX2 where it has those, else the portable kernels.
#[cfg(target_arch = "x86_64")]
#[test]
fn the_fastest_backend_is_the_widest_the_cpu_has() {
    let avx2 = is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") && is_x86_feature_detected!("f16c");
    let want = match (avx2, is_x86_feature_detected!("avx512f")) {
        (true, true) => "x86-64 AVX-512",
        (true, false) => "x86-64 AVX2",
        _ => "portable",
    };
    assert_eq!(Backend::fastest().name(), want);
    assert_eq!(Backend::available().next().map(Backend::name), Some(want));
    assert_eq!(Backend::available().last().map(Backend::name), Some("reference"));
}

fn rand_vec(rng: &mut SplitMix64, n: usize, scale: f32) -> Vec<f16> {
    (0..n).map(|_| f16::from_f32(scale * rng.uniform_pm1())).collect()
}

fn bits(v: &[f16]) -> Vec<u16> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn conv2d_random_shapes(backend: &'static Backend) {
    let mut rng = SplitMix64(2024);
    let acts =
        [Activation::None, Activation::Relu, Activation::Elu(1.0), Activation::Sigmoid, Activation::Softplus { scale: 1.0, offset: 0.01 }];
    let mut vector_cases = 0;
    for case in 0..150 {
        let r = |rng: &mut SplitMix64, lo: u64, hi: u64| lo + rng.next_u64() % (hi - lo + 1);
        let k = [1u8, 3, 5, 7][case % 4];
        let s = 1 + (case / 4 % 2) as u8;
        let cin = [r(&mut rng, 1, 9) as u16, if case % 3 == 0 { r(&mut rng, 1, 5) as u16 } else { 0 }];
        let cout = r(&mut rng, 1, 11) as u16;
        let (h, w) = (r(&mut rng, 1, 12) as u16, r(&mut rng, 1, 70) as u16);
        let p = Conv2d::same(cin, cout, h, w, k, s, acts[case % acts.len()]);
        if p.out_w >= 16 + 2 * k as u16 {
            vector_cases += 1;
        }
        let x0 = rand_vec(&mut rng, p.in_len(0), 3.0);
        let x1 = rand_vec(&mut rng, p.in_len(1), 3.0);
        let wt = rand_vec(&mut rng, p.weight_len(), 0.5);
        let b = rand_vec(&mut rng, cout as usize, 0.5);
        let res = (case % 2 == 1).then(|| rand_vec(&mut rng, p.out_len(), 1.0));
        let mut y_ref = vec![f16::ZERO; p.out_len()];
        let mut y_opt = vec![f16::ONE; p.out_len()];
        kernels::conv2d(&p, &x0, &x1, &wt, &b, res.as_deref(), &mut y_ref).unwrap();
        backend.conv2d(&p, &x0, &x1, &wt, &b, res.as_deref(), &mut y_opt).unwrap();
        assert!(bits(&y_ref) == bits(&y_opt), "case {case}: {p:?}");
    }
    assert!(vector_cases > 20, "too few cases reach the vector path: {vector_cases}");
}

/// Random inputs (two of them where `p` has a second), weights, biases and,
/// with `with_res`, a residual for `p`; `backend`'s convolution must give
/// the reference's bits.
fn assert_conv_bit_identical(backend: &Backend, rng: &mut SplitMix64, p: &Conv2d, with_res: bool) {
    let x0 = rand_vec(rng, p.in_len(0), 2.0);
    let x1 = rand_vec(rng, p.in_len(1), 2.0);
    let wt = rand_vec(rng, p.weight_len(), 0.3);
    let b = rand_vec(rng, p.cout as usize, 0.5);
    let res = with_res.then(|| rand_vec(rng, p.out_len(), 1.0));
    let mut y_ref = vec![f16::ZERO; p.out_len()];
    let mut y_opt = vec![f16::ONE; p.out_len()];
    kernels::conv2d(p, &x0, &x1, &wt, &b, res.as_deref(), &mut y_ref).unwrap();
    backend.conv2d(p, &x0, &x1, &wt, &b, res.as_deref(), &mut y_opt).unwrap();
    assert!(bits(&y_ref) == bits(&y_opt), "{p:?}");
}

/// Shapes chosen to reach every register-block shape (1 to 13 output
/// channels, narrow and wide rows), rows kept staged from one output row to
/// the next (every shape with all channels in one group, at stride 1 and 2),
/// input channels staged in several groups (wide rows with many channels),
/// weight chunks (many taps per channel), a one-channel block over 6300
/// taps, and the reference fallback (a 7×7 stride-2 row too wide for one
/// channel's stage).
fn conv2d_blocking_edge_cases(backend: &'static Backend) {
    let mut rng = SplitMix64(99);
    let mut shapes = Vec::new();
    for cout in 1..=13 {
        shapes.push(Conv2d::same([3, 2], cout, 5, 70, 3, 1, Activation::Elu(1.0)));
        shapes.push(Conv2d::same([2, 0], cout, 4, 13, 5, 2, Activation::Relu));
    }
    shapes.push(Conv2d::same([80, 16], 7, 4, 200, 3, 1, Activation::None));
    shapes.push(Conv2d::same([300, 0], 30, 3, 9, 3, 1, Activation::Relu));
    shapes.push(Conv2d::same([700, 0], 7, 2, 17, 3, 1, Activation::Sigmoid));
    shapes.push(Conv2d::same([1, 0], 3, 3, 4800, 7, 2, Activation::Elu(1.0)));
    for p in shapes {
        assert_conv_bit_identical(backend, &mut rng, &p, p.cout % 2 == 0);
    }
}

/// Channel-lane blocks (16, 32, 48 or 64 output channels, rows of up to 128
/// columns): random kernels, strides, widths from 1 to 130 (129 and 130 use
/// column blocks), two inputs, residuals and every activation; then weight
/// chunks of one 16-channel block (256 input channels, 3×3) and input
/// channels staged in several groups.
fn conv2d_channel_lanes(backend: &'static Backend) {
    let mut rng = SplitMix64(77);
    let acts =
        [Activation::None, Activation::Relu, Activation::Elu(1.0), Activation::Sigmoid, Activation::Softplus { scale: 1.0, offset: 0.01 }];
    let mut shapes = Vec::new();
    for case in 0..60u64 {
        let r = |rng: &mut SplitMix64, lo: u64, hi: u64| lo + rng.next_u64() % (hi - lo + 1);
        let k = [1u8, 3, 5, 7][case as usize % 4];
        let s = 1 + (case / 4 % 2) as u8;
        let cin = [r(&mut rng, 1, 40) as u16, if case % 3 == 0 { r(&mut rng, 1, 24) as u16 } else { 0 }];
        let cout = [16u16, 32, 48, 64][case as usize % 4];
        let w = [1u16, 2, 3, 13, 26, 52, 127, 128, 129, 130][case as usize % 10] * s as u16;
        shapes.push((Conv2d::same(cin, cout, r(&mut rng, 1, 9) as u16, w, k, s, acts[case as usize % acts.len()]), case % 2 == 1));
    }
    shapes.push((Conv2d::same([256, 0], 48, 4, 13, 3, 1, Activation::Relu), true));
    shapes.push((Conv2d::same([128, 72], 16, 3, 128, 3, 1, Activation::Elu(1.0)), false));
    for (p, with_res) in shapes {
        assert_conv_bit_identical(backend, &mut rng, &p, with_res);
    }
}

/// The cases where a padded tap could change a result: a `−0` sum (bias −0,
/// inputs −0, positive weights, so every product is −0) in identity and ELU
/// layers, with and without a −0 residual; and non-finite weights, whose
/// `w · 0` is NaN where the reference skips the tap.
fn conv2d_signed_zeros_and_non_finite_weights(backend: &'static Backend) {
    let nz = f16::from_f32(-0.0);
    for (act, cout) in [Activation::None, Activation::Elu(1.0), Activation::Relu].into_iter().flat_map(|a| [(a, 5u16), (a, 16)]) {
        for k in [3u8, 5] {
            let p = Conv2d::same([3, 0], cout, 6, 37, k, 1 + (k == 5) as u8, act);
            let x = vec![nz; p.in_len(0)];
            let wt = vec![f16::from_f32(0.25); p.weight_len()];
            let b = vec![nz; cout as usize];
            for res in [None, Some(vec![nz; p.out_len()])] {
                let mut y_ref = vec![f16::ZERO; p.out_len()];
                let mut y_opt = vec![f16::ONE; p.out_len()];
                kernels::conv2d(&p, &x, &[], &wt, &b, res.as_deref(), &mut y_ref).unwrap();
                backend.conv2d(&p, &x, &[], &wt, &b, res.as_deref(), &mut y_opt).unwrap();
                assert!(bits(&y_ref) == bits(&y_opt), "{act:?} k {k} residual {}", res.is_some());
                if act == Activation::None && res.is_none() {
                    assert!(y_ref.iter().all(|v| v.to_bits() == 0x8000), "the case keeps −0 sums");
                }
            }
        }
    }
    let mut rng = SplitMix64(5);
    // Column blocks (6 channels) and channel lanes (16; 4·9 = 36 taps: the
    // bad weight in the 8×8-transposed part, then in the scalar tail).
    for (cout, at) in [(6u16, 7usize), (16, 7), (16, 3 * 36 + 35)] {
        let p = Conv2d::same([4, 0], cout, 5, 40, 3, 1, Activation::None);
        let x = rand_vec(&mut rng, p.in_len(0), 1.0);
        let b = rand_vec(&mut rng, cout as usize, 0.5);
        for bad in [f16::INFINITY, f16::NAN] {
            let mut wt = rand_vec(&mut rng, p.weight_len(), 0.5);
            wt[at] = bad;
            let mut y_ref = vec![f16::ZERO; p.out_len()];
            let mut y_opt = vec![f16::ONE; p.out_len()];
            kernels::conv2d(&p, &x, &[], &wt, &b, None, &mut y_ref).unwrap();
            backend.conv2d(&p, &x, &[], &wt, &b, None, &mut y_opt).unwrap();
            assert!(bits(&y_ref) == bits(&y_opt), "weight {bad} at {at}, {cout} channels");
        }
    }
}

fn de_pixel_kernels(backend: &'static Backend) {
    let mut rng = SplitMix64(77);
    for case in 0..80 {
        let c = 1 + (rng.next_u64() % 20) as usize;
        let hw = 1 + (rng.next_u64() % 70) as usize;
        // Every fifth case holds a NaN or an infinity (a maximum that keeps
        // its running value past a NaN, a NaN rounded to f16).
        let mut x = rand_vec(&mut rng, c * hw, 4.0);
        if case % 5 == 0 {
            let i = case % x.len();
            x[i] = [f16::NAN, f16::INFINITY, f16::NEG_INFINITY][case % 3];
        }
        let (mut m_ref, mut x_ref) = (vec![f16::ZERO; hw], vec![f16::ZERO; hw]);
        let (mut m_opt, mut x_opt) = (vec![f16::ONE; hw], vec![f16::ONE; hw]);
        kernels::channel_mean_max(c, hw, &x, &mut m_ref, &mut x_ref).unwrap();
        backend.channel_mean_max(c, hw, &x, &mut m_opt, &mut x_opt).unwrap();
        assert!(bits(&m_ref) == bits(&m_opt) && bits(&x_ref) == bits(&x_opt), "channel_mean_max case {case}: c {c}, hw {hw}");
        let (mut a_ref, mut g_ref) = (vec![f16::ZERO; c], vec![f16::ZERO; c]);
        let (mut a_opt, mut g_opt) = (vec![f16::ONE; c], vec![f16::ONE; c]);
        kernels::global_avg_max_pool(c, hw, &x, &mut a_ref, &mut g_ref).unwrap();
        backend.global_avg_max_pool(c, hw, &x, &mut a_opt, &mut g_opt).unwrap();
        assert!(bits(&a_ref) == bits(&a_opt) && bits(&g_ref) == bits(&g_opt), "global_avg_max_pool case {case}: c {c}, hw {hw}");
        let sc = rand_vec(&mut rng, c, 2.0);
        let (mut a, mut b) = (x.clone(), x.clone());
        kernels::scale_channels(hw, &sc, &mut a).unwrap();
        backend.scale_channels(hw, &sc, &mut b).unwrap();
        assert!(bits(&a) == bits(&b), "scale_channels case {case}");
        let sp = rand_vec(&mut rng, hw, 2.0);
        let (mut a, mut b) = (x.clone(), x.clone());
        kernels::scale_pixels(&sp, &mut a).unwrap();
        backend.scale_pixels(&sp, &mut b).unwrap();
        assert!(bits(&a) == bits(&b), "scale_pixels case {case}");
    }
    // PoseNet's mask plane: every f16 bit pattern, in rows of odd lengths.
    let all: Vec<f16> = (0..=u16::MAX).map(f16::from_bits).collect();
    for row in all.chunks(997) {
        let (mut s_ref, mut s_opt) = (vec![0f32; row.len()], vec![1f32; row.len()]);
        Backend::reference().sigmoid_f16_into(row, &mut s_ref).unwrap();
        backend.sigmoid_f16_into(row, &mut s_opt).unwrap();
        assert!(s_ref.iter().zip(&s_opt).all(|(a, b)| a.to_bits() == b.to_bits()), "sigmoid_f16_into from {:?}", row[0]);
    }
    // Bad shapes give the reference's typed error.
    let mut out = vec![f16::ZERO; 3];
    assert!(backend.channel_mean_max(2, 3, &[f16::ZERO; 5], &mut out.clone(), &mut out).is_err());
    assert!(backend.sigmoid_f16_into(&all[..4], &mut [0f32; 5]).is_err());
}

/// Runs every part on its own OS thread (what a host does).
fn threads(parts: &mut [ConvPart<'_>], work: &(dyn Fn(&mut ConvPart<'_>) + Sync)) {
    std::thread::scope(|s| {
        for p in parts.iter_mut() {
            s.spawn(move || work(p));
        }
    });
}

/// Runs the parts last to first (any order must give the same bits).
fn reversed(parts: &mut [ConvPart<'_>], work: &(dyn Fn(&mut ConvPart<'_>) + Sync)) {
    for p in parts.iter_mut().rev() {
        work(p);
    }
}

/// Depth, motions and residual field of both nets with `set` and `par`, as bits.
fn run_nets(img: &FlashImage<'_>, frames: &[Vec<u8>; 3], set: &'static Backend, par: Parallelism) -> (Vec<u32>, PoseOutput, Vec<u32>) {
    let mut arena = vec![0u8; DepthNet::arena_bytes(img)];
    let mut d = DepthNet::new(img, &mut arena).unwrap();
    d.set_kernels(set);
    d.set_parallelism(par);
    let mut depth = vec![0f32; 96 * 64];
    d.run(Frame::Rgb(&frames[1]), &mut depth).unwrap();
    let mut arena = vec![0u8; PoseNet::arena_bytes(img)];
    let mut pn = PoseNet::new(img, &mut arena).unwrap();
    pn.set_kernels(set);
    pn.set_parallelism(par);
    let mut field = vec![0f32; 6 * 96 * 64];
    let f = [Frame::Rgb(&frames[0]), Frame::Rgb(&frames[1]), Frame::Rgb(&frames[2])];
    let m = pn.run(f, Some(&mut field)).unwrap();
    let to_bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    (to_bits(&depth), m, to_bits(&field))
}

/// Both nets with `backend`, serially, on threads and in reverse order, and
/// the reference on threads, all against the reference run serially.
fn whole_networks(backend: &'static Backend) {
    let spec = NetSpec::preset(Preset::Tiny).with_size(96, 64);
    let bytes = common::random_image(&spec, 77);
    let img = FlashImage::new_checked(&bytes).unwrap();
    let frames = [common::frame(96, 64, 4), common::frame(96, 64, 5), common::frame(96, 64, 6)];
    let serial = run_nets(&img, &frames, Backend::reference(), Parallelism::SERIAL);
    let mut cases = vec![("serial", backend, Parallelism::SERIAL)];
    for parts in [2, 3, 7, 16] {
        cases.push(("reference, threads", Backend::reference(), Parallelism::new(parts, threads).unwrap()));
        cases.push(("threads", backend, Parallelism::new(parts, threads).unwrap()));
        cases.push(("reversed", backend, Parallelism::new(parts, reversed).unwrap()));
    }
    for (what, set, par) in cases {
        let r = run_nets(&img, &frames, set, par);
        let name = set.name();
        assert!(r.0 == serial.0, "{name}, {what} ({} parts): depth differs", par.parts());
        assert_eq!(r.1, serial.1, "{name}, {what} ({} parts): motions differ", par.parts());
        assert!(r.2 == serial.2, "{name}, {what} ({} parts): residual field differs", par.parts());
    }
}

/// The vector ELU against the scalar one: every 61st negative bit pattern
/// ([`SWEEP_THINNING`] times thinner on aarch64)
/// (35 million values, all exponents), 512 patterns around each of libm's
/// branch points, both zeros, infinities, NaN and positive values.
#[cfg(any(target_arch = "x86_64", all(target_arch = "aarch64", target_feature = "neon")))]
#[test]
fn elu_vector_is_bit_identical_to_the_scalar_activation() {
    let mut xs: Vec<f32> = (0x8000_0000u32..=0xff80_0000).step_by(61 * SWEEP_THINNING).map(f32::from_bits).collect();
    for edge in [0x4195_b844u32, 0x3eb1_7218, 0x3f85_1592, 0x3300_0000, 0x0080_0000, 0x42b1_7217] {
        xs.extend((edge - 256..edge + 256).flat_map(|b| [f32::from_bits(b | 0x8000_0000), f32::from_bits(b)]));
    }
    xs.extend([0.0, -0.0, f32::INFINITY, f32::NEG_INFINITY, f32::NAN, -f32::NAN, 1.0, 3.5e-8, f32::MAX, f32::MIN]);
    for alpha in [1.0f32, 0.3] {
        let mut got = xs.clone();
        if !vector_activate(Activation::Elu(alpha), &mut got) {
            return eprintln!("skipped: this CPU lacks AVX2");
        }
        for (x, g) in xs.iter().zip(&got) {
            let want = Activation::Elu(alpha).apply(*x);
            assert!(want.to_bits() == g.to_bits(), "alpha {alpha}, x {x:e} ({:#010x}): {want:e} vs {g:e}", x.to_bits());
        }
    }
}

/// The vector sigmoid and softplus (libm's `expf` and `log1pf` repeated in
/// eight lanes) against the scalar activations: every 97th f32 bit pattern
/// ([`SWEEP_THINNING`] times thinner on aarch64)
/// of either sign, 512 patterns around each of `expf`'s and `log1pf`'s branch
/// points and softplus's cut at 20, both zeros, infinities and NaN.
#[cfg(any(target_arch = "x86_64", all(target_arch = "aarch64", target_feature = "neon")))]
#[test]
fn sigmoid_and_softplus_vectors_are_bit_identical_to_the_scalar_activations() {
    let mut xs: Vec<f32> = (0u32..=u32::MAX).step_by(97 * SWEEP_THINNING).map(f32::from_bits).collect();
    let edges = [
        0x42ae_ac50u32,
        0x42b1_7218,
        0x42cf_f1b5,
        0x3eb1_7218,
        0x3f85_1592,
        0x3900_0000, // expf
        0x3ed4_13d0,
        0x3380_0000,
        0x3f35_04f3,
        0x4b80_0000,
        0x4000_0000, // log1pf
        0x41a0_0000,
        0x3f80_0000,
        0x0080_0000,
        0x4190_0000, // 20, 1, smallest normal, expf(x) near 2^25
    ];
    for edge in edges {
        xs.extend((edge - 256..edge + 256).flat_map(|b| [f32::from_bits(b | 0x8000_0000), f32::from_bits(b)]));
    }
    xs.extend([0.0, -0.0, f32::INFINITY, f32::NEG_INFINITY, f32::NAN, -f32::NAN, f32::MAX, f32::MIN]);
    for act in [Activation::Sigmoid, Activation::Softplus { scale: 1.0, offset: 0.0 }, Activation::Softplus { scale: 0.37, offset: 0.01 }] {
        let mut got = xs.clone();
        if !vector_activate(act, &mut got) {
            return eprintln!("skipped: this CPU lacks AVX2");
        }
        for (x, g) in xs.iter().zip(&got) {
            let want = act.apply(*x);
            assert!(want.to_bits() == g.to_bits(), "{act:?}, x {x:e} ({:#010x}): {want:e} vs {g:e}", x.to_bits());
        }
    }
}

/// How much thinner the activation sweeps below are than their stated
/// strides: 1 natively on x86-64; 16 on aarch64, which CI runs under QEMU
/// (still every exponent, and every branch point's neighbours in full).
#[cfg(target_arch = "x86_64")]
const SWEEP_THINNING: usize = 1;
/// See the x86-64 value.
#[cfg(not(target_arch = "x86_64"))]
const SWEEP_THINNING: usize = 16;

/// The vector activations of this target's backend (x86-64: AVX2, `false`
/// where the CPU lacks it; aarch64: NEON) applied to `x` in place.
#[cfg(target_arch = "x86_64")]
fn vector_activate(act: Activation, x: &mut [f32]) -> bool {
    kernels::x86_64::activate_in_place(act, x)
}

/// The vector activations of this target's backend (x86-64: AVX2, `false`
/// where the CPU lacks it; aarch64: NEON) applied to `x` in place.
#[cfg(all(target_arch = "aarch64", target_feature = "neon"))]
fn vector_activate(act: Activation, x: &mut [f32]) -> bool {
    kernels::aarch64::activate_in_place(act, x);
    true
}

/// Upsampling, both modes, random shapes and factors, with infinities and
/// NaNs in the input; bad shapes give the reference's error.
fn upsample_cases(backend: &'static Backend) {
    use dpvo_core::kernels::{ResizeMode, Upsample};
    let mut rng = SplitMix64(31);
    for case in 0..60 {
        let r = |rng: &mut SplitMix64, n: u64| 1 + (rng.next_u64() % n) as u16;
        let mode = [ResizeMode::Nearest, ResizeMode::BilinearHalfPixel, ResizeMode::BilinearAlignCorners][case % 3];
        let p = Upsample {
            mode,
            c: r(&mut rng, 5),
            in_h: r(&mut rng, 9),
            in_w: r(&mut rng, 40),
            fy: r(&mut rng, 3) as u8,
            fx: r(&mut rng, 3) as u8,
        };
        let mut x = rand_vec(&mut rng, p.c as usize * p.in_h as usize * p.in_w as usize, 4.0);
        for (k, v) in [f16::INFINITY, f16::NEG_INFINITY, f16::NAN, f16::from_bits(0x7c01)].into_iter().enumerate() {
            let i = (k * 7 + case) % x.len();
            x[i] = v;
        }
        let n = p.c as usize * p.out_h() as usize * p.out_w() as usize;
        let (mut y_ref, mut y_opt) = (vec![f16::ZERO; n], vec![f16::ONE; n]);
        kernels::upsample(&p, &x, &mut y_ref).unwrap();
        backend.upsample(&p, &x, &mut y_opt).unwrap();
        assert!(bits(&y_ref) == bits(&y_opt), "case {case}: {p:?}");
    }
    // Rows wider than the optimized kernel's 256-value conversion chunk.
    for (in_w, fy, fx) in [(300u16, 2u8, 2u8), (517, 1, 3), (256, 3, 1)] {
        let p = Upsample { mode: ResizeMode::Nearest, c: 2, in_h: 3, in_w, fy, fx };
        let mut x = rand_vec(&mut rng, 6 * in_w as usize, 4.0);
        x[280] = f16::from_bits(0x7c01);
        let n = p.c as usize * p.out_h() as usize * p.out_w() as usize;
        let (mut y_ref, mut y_opt) = (vec![f16::ZERO; n], vec![f16::ONE; n]);
        kernels::upsample(&p, &x, &mut y_ref).unwrap();
        backend.upsample(&p, &x, &mut y_opt).unwrap();
        assert!(bits(&y_ref) == bits(&y_opt), "{p:?}");
    }
    let p = Upsample { mode: ResizeMode::Nearest, c: 2, in_h: 3, in_w: 4, fy: 2, fx: 2 };
    let mut y = vec![f16::ZERO; 96];
    assert_eq!(backend.upsample(&p, &[f16::ZERO; 23], &mut y), kernels::upsample(&p, &[f16::ZERO; 23], &mut y));
    assert!(backend.upsample(&p, &[f16::ZERO; 23], &mut y).is_err());
}

/// Pooling, max and average, random windows, strides, dilations and pads
/// (windows wider than the input included), with `±0`, infinities and NaNs.
fn pool2d_cases(backend: &'static Backend) {
    use dpvo_core::kernels::{Pool2d, PoolKind};
    let mut rng = SplitMix64(41);
    let mut interior_cases = 0;
    for case in 0..120 {
        let r = |rng: &mut SplitMix64, n: u64| (rng.next_u64() % n) as u16;
        let (kh, kw) = (1 + r(&mut rng, 4) as u8, 1 + r(&mut rng, 4) as u8);
        let (sh, sw, dh, dw) = (1 + r(&mut rng, 3) as u8, 1 + r(&mut rng, 3) as u8, 1 + r(&mut rng, 2) as u8, 1 + r(&mut rng, 2) as u8);
        let pads = [r(&mut rng, 3) as u8, r(&mut rng, 3) as u8, r(&mut rng, 3) as u8, r(&mut rng, 3) as u8];
        // Every tenth case has rows wider than the buffered interior's 512 values.
        let (in_h, in_w) = (1 + r(&mut rng, 12), if case % 10 == 9 { 500 + r(&mut rng, 40) } else { 1 + r(&mut rng, 40) });
        let out = |n: u16, k: u8, s: u8, d: u8, a: u8, b: u8| {
            let span = (k as i32 - 1) * d as i32 + 1;
            ((n as i32 + a as i32 + b as i32 - span) / s as i32 + 1).max(1) as u16
        };
        let kind = if case % 4 == 3 { PoolKind::Avg { count_include_pad: case % 8 == 7 } } else { PoolKind::Max };
        let p = Pool2d {
            kind,
            c: 1 + r(&mut rng, 4),
            in_h,
            in_w,
            out_h: out(in_h, kh, sh, dh, pads[0], pads[2]),
            out_w: out(in_w, kw, sw, dw, pads[1], pads[3]),
            kh,
            kw,
            sh,
            sw,
            dh,
            dw,
            pads,
        };
        if p.out_w > 2 && p.out_h > 2 {
            interior_cases += 1;
        }
        let mut x = rand_vec(&mut rng, p.c as usize * in_h as usize * in_w as usize, 3.0);
        let specials = [f16::NAN, f16::INFINITY, f16::NEG_INFINITY, f16::ZERO, f16::from_f32(-0.0)];
        for k in 0..x.len() / 3 {
            let i = (k * 13 + case) % x.len();
            x[i] = specials[(k + case) % specials.len()];
        }
        let n = p.c as usize * p.out_h as usize * p.out_w as usize;
        let (mut y_ref, mut y_opt) = (vec![f16::ZERO; n], vec![f16::ONE; n]);
        kernels::pool2d(&p, &x, &mut y_ref).unwrap();
        backend.pool2d(&p, &x, &mut y_opt).unwrap();
        assert!(bits(&y_ref) == bits(&y_opt), "case {case}: {p:?}");
    }
    assert!(interior_cases > 30, "too few cases with an interior: {interior_cases}");
}
