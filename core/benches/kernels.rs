//! Per-kernel benches: conv2d reference vs optimized on representative layer
//! shapes, max pooling and upsampling (reference vs optimized), and ELU
//! (scalar vs vector).
//!
//! `cargo bench -p dpvo-core --bench kernels` (add `-- conv2d` to filter).
//! Criterion reports time per call and, for conv2d, FLOP/s (throughput in
//! "elements" = FLOPs, a multiply-add counting 2).

use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use dpvo_core::flash_writer::SplitMix64;
use dpvo_core::kernels::{self, Activation, Backend, Conv2d, Pool2d, ResizeMode, Upsample};
use half::f16;

fn random(n: usize, scale: f32, seed: u64) -> Vec<f16> {
    let mut r = SplitMix64(seed);
    (0..n).map(|_| f16::from_f32(scale * ((r.next_u64() >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0))).collect()
}

/// (name, layer): the stems, encoder 3×3s and decoder 3×3s with and without a
/// skip input, from the slowest layers of `dpvo bench --preset edge`.
fn conv_shapes() -> [(&'static str, Conv2d); 8] {
    [
        // tiny DepthNet stem: 7×7 stride 2 on the RGB frame.
        ("stem_7x7s2_3to16_192x64", Conv2d::same([3, 0], 16, 64, 192, 7, 2, Activation::Relu)),
        // edge encoder stage 2: 3×3 stride 1, 64 → 64 at 52×16.
        ("enc_3x3s1_64to64_52x16", Conv2d::same([64, 0], 64, 16, 52, 3, 1, Activation::Relu)),
        // edge decoder: 3×3 on [upsampled ; skip] = 32 + 32 → 32 at 52×16, ELU.
        ("dec_3x3s1_32+32to32_52x16", Conv2d::same([32, 32], 32, 16, 52, 3, 1, Activation::Elu(1.0))),
        // edge DepthNet stem: 7×7 stride 2, 3 → 32 at 416×128.
        ("stem_7x7s2_3to32_416x128", Conv2d::same([3, 0], 32, 128, 416, 7, 2, Activation::Relu)),
        // edge encoder stage 4: 256 → 256 at 13×4.
        ("enc_3x3s1_256to256_13x4", Conv2d::same([256, 0], 256, 4, 13, 3, 1, Activation::Relu)),
        // edge DepthNet full-resolution decoder: 16 → 16 at 416×128, ELU.
        ("dec_3x3s1_16to16_416x128", Conv2d::same([16, 0], 16, 128, 416, 3, 1, Activation::Elu(1.0))),
        // The same with ReLU: the difference is ELU's cost.
        ("dec_3x3s1_16to16_416x128_relu", Conv2d::same([16, 0], 16, 128, 416, 3, 1, Activation::Relu)),
        // edge PoseNet full-resolution decoder: 8 → 8 at 416×128, ELU.
        ("dec_3x3s1_8to8_416x128", Conv2d::same([8, 0], 8, 128, 416, 3, 1, Activation::Elu(1.0))),
    ]
}

fn conv2d(c: &mut Criterion) {
    let mut g = c.benchmark_group("conv2d");
    g.sample_size(10).warm_up_time(Duration::from_millis(500)).measurement_time(Duration::from_secs(2));
    for (name, p) in conv_shapes() {
        let x0 = random(p.in_len(0), 1.0, 1);
        let x1 = random(p.in_len(1), 1.0, 2);
        let fan_in = (p.cin_total() * p.kh as usize * p.kw as usize) as f32;
        let w = random(p.weight_len(), (6.0 / fan_in).sqrt(), 3);
        let b = random(p.cout as usize, 0.05, 4);
        let mut want = vec![f16::ZERO; p.out_len()];
        kernels::reference::conv2d(&p, &x0, &x1, &w, &b, None, &mut want).unwrap();
        let mut y = vec![f16::ONE; p.out_len()];
        Backend::fastest().conv2d(&p, &x0, &x1, &w, &b, None, &mut y).unwrap();
        assert!(want.iter().zip(&y).all(|(a, b)| a.to_bits() == b.to_bits()), "{name}: optimized differs from the reference");
        g.throughput(Throughput::Elements(2 * p.macs()));
        g.bench_function(BenchmarkId::new("reference", name), |bch| {
            bch.iter(|| kernels::reference::conv2d(&p, black_box(&x0), &x1, &w, &b, None, &mut y).unwrap())
        });
        g.bench_function(BenchmarkId::new("optimized", name), |bch| {
            bch.iter(|| Backend::fastest().conv2d(&p, black_box(&x0), &x1, &w, &b, None, &mut y).unwrap())
        });
    }
    g.finish();
}

fn pool_upsample(c: &mut Criterion) {
    let mut g = c.benchmark_group("pool_upsample");
    g.sample_size(20).warm_up_time(Duration::from_millis(300)).measurement_time(Duration::from_secs(1));
    // edge DepthNet max pool: 3×3 stride 2, pads 1, 32 channels 208×64 → 104×32.
    let (c_, ih, iw) = (32u16, 64u16, 208u16);
    let p = Pool2d::max_3x3_s2(c_, ih, iw);
    let x = random(c_ as usize * ih as usize * iw as usize, 1.0, 5);
    let mut y = vec![f16::ZERO; p.c as usize * p.out_h as usize * p.out_w as usize];
    g.bench_function("maxpool_3x3s2_32ch_208x64/reference", |bch| bch.iter(|| kernels::pool2d(&p, black_box(&x), &mut y).unwrap()));
    g.bench_function("maxpool_3x3s2_32ch_208x64/optimized", |bch| {
        bch.iter(|| Backend::fastest().pool2d(&p, black_box(&x), &mut y).unwrap())
    });
    // edge decoder upsampling: 2× on 64 channels 52×16, nearest and bilinear.
    for (name, mode) in
        [("upsample2x_nearest_64ch_52x16", ResizeMode::Nearest), ("upsample2x_bilinear_64ch_52x16", ResizeMode::BilinearHalfPixel)]
    {
        let u = Upsample { mode, c: 64, in_h: 16, in_w: 52, fy: 2, fx: 2 };
        let x = random(64 * 16 * 52, 1.0, 6);
        let mut y = vec![f16::ZERO; 64 * u.out_h() as usize * u.out_w() as usize];
        g.bench_function(format!("{name}/reference"), |bch| bch.iter(|| kernels::upsample(&u, black_box(&x), &mut y).unwrap()));
        g.bench_function(format!("{name}/optimized"), |bch| bch.iter(|| Backend::fastest().upsample(&u, black_box(&x), &mut y).unwrap()));
    }
    g.finish();
}

/// ELU, sigmoid and softplus on one full-resolution 16-channel layer's
/// outputs (16 × 416 × 128 values, half of them negative): the scalar
/// activation against the vector one the optimized kernels use.
#[cfg(target_arch = "x86_64")]
fn activations(c: &mut Criterion) {
    let mut g = c.benchmark_group("activation");
    g.sample_size(20).warm_up_time(Duration::from_millis(300)).measurement_time(Duration::from_secs(1));
    let x: Vec<f32> = random(16 * 416 * 128, 2.0, 7).iter().map(|v| v.to_f32()).collect();
    let mut y = x.clone();
    g.throughput(Throughput::Elements(x.len() as u64));
    let acts =
        [("elu", Activation::Elu(1.0)), ("sigmoid", Activation::Sigmoid), ("softplus", Activation::Softplus { scale: 1.0, offset: 0.0 })];
    for (name, act) in acts {
        g.bench_function(format!("{name}/scalar_852k"), |bch| {
            bch.iter(|| {
                for (o, &v) in y.iter_mut().zip(black_box(&x)) {
                    *o = act.apply(v);
                }
            })
        });
        g.bench_function(format!("{name}/vector_852k"), |bch| {
            bch.iter(|| {
                y.copy_from_slice(black_box(&x));
                assert!(kernels::x86_64::activate_in_place(act, &mut y), "this CPU lacks AVX2");
            })
        });
    }
    g.finish();
}

/// No vector activations on this target.
#[cfg(not(target_arch = "x86_64"))]
fn activations(_: &mut Criterion) {}

criterion_group!(benches, conv2d, pool_upsample, activations);
criterion_main!(benches);
