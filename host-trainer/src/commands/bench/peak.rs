//! This CPU's measured floating-point peak: independent chains of f32 fused
//! multiply-adds on `threads` OS threads at once.
//!
//! - x86-64 with AVX2 and FMA (checked at run time): 12 independent 256-bit
//!   `vfmadd` chains per thread (`acc = acc · a + b`). An FMA has a latency of
//!   4–5 cycles and two issue ports on current cores, so ≥ 10 chains keep both
//!   ports busy; 12 accumulators plus the two constants fit the 16 `ymm`
//!   registers. This is the ISA of the core's optimized kernels, so it is the
//!   peak `dpvo bench` compares them with (`peak_gflops`).
//! - x86-64 with AVX-512F: the same with 512-bit vectors
//!   ([`peak_gflops_avx512`], reported beside it).
//! - Elsewhere: a portable scalar fallback (12 chains of `f32::mul_add`);
//!   on aarch64 this is the scalar FMA peak, a quarter of NEON's.
//!
//! Each pass runs for about [`PASS_SECONDS`]; the best of [`PASSES`] passes
//! counts (a peak: interference from other processes only lowers it).

use std::hint::black_box;
use std::sync::Barrier;
use std::time::Instant;

/// Target duration of one timed pass.
pub const PASS_SECONDS: f64 = 0.08;
/// Timed passes (the best counts).
pub const PASSES: usize = 3;
/// Independent accumulator chains per thread.
pub const CHAINS: usize = 12;

/// Which loop measured the peak.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Isa {
    /// 256-bit AVX2 + FMA (8 f32 lanes).
    Avx2Fma,
    /// 512-bit AVX-512F (16 f32 lanes).
    Avx512,
    /// Portable scalar `mul_add` (1 lane).
    Scalar,
}

impl Isa {
    /// f32 lanes per FMA instruction.
    pub fn lanes(self) -> usize {
        match self {
            Isa::Avx2Fma => 8,
            Isa::Avx512 => 16,
            Isa::Scalar => 1,
        }
    }

    /// Name for reports.
    pub fn name(self) -> &'static str {
        match self {
            Isa::Avx2Fma => "avx2+fma (256-bit)",
            Isa::Avx512 => "avx512f (512-bit)",
            Isa::Scalar => "scalar mul_add",
        }
    }

    /// Whether this CPU runs it.
    pub fn available(self) -> bool {
        match self {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2Fma => std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma"),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => std::is_x86_feature_detected!("avx512f"),
            #[cfg(not(target_arch = "x86_64"))]
            Isa::Avx2Fma | Isa::Avx512 => false,
            Isa::Scalar => true,
        }
    }
}

/// A measured peak.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Peak {
    /// The loop used.
    pub isa: Isa,
    /// Threads run at once.
    pub threads: usize,
    /// GFLOP/s over all threads (an FMA counts 2).
    pub gflops: f64,
}

/// The peak of the core's ISA for `threads` threads: AVX2 + FMA where this
/// CPU has it, else the scalar fallback.
pub fn peak_gflops(threads: usize) -> Peak {
    let isa = if Isa::Avx2Fma.available() { Isa::Avx2Fma } else { Isa::Scalar };
    measure(isa, threads)
}

/// The AVX-512 peak for `threads` threads, where this CPU has AVX-512F.
pub fn peak_gflops_avx512(threads: usize) -> Option<Peak> {
    Isa::Avx512.available().then(|| measure(Isa::Avx512, threads))
}

/// Runs `iters` iterations of `isa`'s loop (all `CHAINS` chains each) and
/// returns a value depending on every chain. `isa` must be available.
fn fma_loop(isa: Isa, iters: u64) -> f32 {
    match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2Fma => {
            // SAFETY: `fma_avx2` only needs AVX2 and FMA, and `measure` runs
            // this ISA only when `Isa::available` detected both on this CPU.
            unsafe { x86::fma_avx2(iters) }
        }
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => {
            // SAFETY: `fma_avx512` only needs AVX-512F, detected at run time
            // by `Isa::available` before `measure` selects it.
            unsafe { x86::fma_avx512(iters) }
        }
        _ => fma_scalar(iters),
    }
}

/// Times `isa` on `threads` threads (at least 1; the caller checks the range).
pub fn measure(isa: Isa, threads: usize) -> Peak {
    assert!(isa.available(), "{} is not available on this CPU", isa.name());
    let threads = threads.max(1);
    // Calibrate on one thread: iterations for one pass of PASS_SECONDS.
    let mut iters: u64 = 1 << 14;
    loop {
        let t = Instant::now();
        black_box(fma_loop(isa, black_box(iters)));
        let s = t.elapsed().as_secs_f64();
        if s > 0.01 || iters > 1 << 40 {
            iters = ((iters as f64) * PASS_SECONDS / s.max(1e-9)).max(1.0) as u64;
            break;
        }
        iters *= 4;
    }
    let flops_per_thread = iters as f64 * (CHAINS * isa.lanes() * 2) as f64;
    let mut best = 0.0f64;
    for _ in 0..PASSES {
        let barrier = Barrier::new(threads);
        let secs = std::thread::scope(|s| {
            for _ in 1..threads {
                let barrier = &barrier;
                s.spawn(move || {
                    barrier.wait();
                    black_box(fma_loop(isa, black_box(iters)));
                });
            }
            barrier.wait();
            let t = Instant::now();
            black_box(fma_loop(isa, black_box(iters)));
            t
        });
        // The scope has joined every thread: the pass is over on all of them.
        let secs = secs.elapsed().as_secs_f64();
        best = best.max(flops_per_thread * threads as f64 / secs / 1e9);
    }
    Peak { isa, threads, gflops: best }
}

/// The portable loop: `CHAINS` scalar chains of `acc = acc · a + b`.
fn fma_scalar(iters: u64) -> f32 {
    let (a, b) = (black_box(0.999_999_f32), black_box(1e-7_f32));
    let mut acc = [0.5f32; CHAINS];
    for (k, v) in acc.iter_mut().enumerate() {
        *v += k as f32 * 1e-3;
    }
    for _ in 0..iters {
        for v in acc.iter_mut() {
            *v = v.mul_add(a, b);
        }
    }
    acc.iter().sum()
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use core::arch::x86_64::*;
    use std::hint::black_box;

    /// 12 chains of 256-bit `acc = acc · a + b` (see the module docs).
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn fma_avx2(iters: u64) -> f32 {
        let a = _mm256_set1_ps(black_box(0.999_999));
        let b = _mm256_set1_ps(black_box(1e-7));
        let s = |k: f32| _mm256_set1_ps(0.5 + k * 1e-3);
        let (mut c0, mut c1, mut c2, mut c3) = (s(0.0), s(1.0), s(2.0), s(3.0));
        let (mut c4, mut c5, mut c6, mut c7) = (s(4.0), s(5.0), s(6.0), s(7.0));
        let (mut c8, mut c9, mut c10, mut c11) = (s(8.0), s(9.0), s(10.0), s(11.0));
        for _ in 0..iters {
            c0 = _mm256_fmadd_ps(c0, a, b);
            c1 = _mm256_fmadd_ps(c1, a, b);
            c2 = _mm256_fmadd_ps(c2, a, b);
            c3 = _mm256_fmadd_ps(c3, a, b);
            c4 = _mm256_fmadd_ps(c4, a, b);
            c5 = _mm256_fmadd_ps(c5, a, b);
            c6 = _mm256_fmadd_ps(c6, a, b);
            c7 = _mm256_fmadd_ps(c7, a, b);
            c8 = _mm256_fmadd_ps(c8, a, b);
            c9 = _mm256_fmadd_ps(c9, a, b);
            c10 = _mm256_fmadd_ps(c10, a, b);
            c11 = _mm256_fmadd_ps(c11, a, b);
        }
        let s01 = _mm256_add_ps(_mm256_add_ps(c0, c1), _mm256_add_ps(c2, c3));
        let s45 = _mm256_add_ps(_mm256_add_ps(c4, c5), _mm256_add_ps(c6, c7));
        let s89 = _mm256_add_ps(_mm256_add_ps(c8, c9), _mm256_add_ps(c10, c11));
        // All 8 lanes (a use of every lane keeps the compiler from narrowing the loop).
        let v = _mm256_add_ps(_mm256_add_ps(s01, s45), s89);
        let q = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps::<1>(v));
        let q = _mm_hadd_ps(q, q);
        _mm_cvtss_f32(_mm_hadd_ps(q, q))
    }

    /// 12 chains of 512-bit `acc = acc · a + b`.
    #[target_feature(enable = "avx512f")]
    pub(super) fn fma_avx512(iters: u64) -> f32 {
        let a = _mm512_set1_ps(black_box(0.999_999));
        let b = _mm512_set1_ps(black_box(1e-7));
        let s = |k: f32| _mm512_set1_ps(0.5 + k * 1e-3);
        let (mut c0, mut c1, mut c2, mut c3) = (s(0.0), s(1.0), s(2.0), s(3.0));
        let (mut c4, mut c5, mut c6, mut c7) = (s(4.0), s(5.0), s(6.0), s(7.0));
        let (mut c8, mut c9, mut c10, mut c11) = (s(8.0), s(9.0), s(10.0), s(11.0));
        for _ in 0..iters {
            c0 = _mm512_fmadd_ps(c0, a, b);
            c1 = _mm512_fmadd_ps(c1, a, b);
            c2 = _mm512_fmadd_ps(c2, a, b);
            c3 = _mm512_fmadd_ps(c3, a, b);
            c4 = _mm512_fmadd_ps(c4, a, b);
            c5 = _mm512_fmadd_ps(c5, a, b);
            c6 = _mm512_fmadd_ps(c6, a, b);
            c7 = _mm512_fmadd_ps(c7, a, b);
            c8 = _mm512_fmadd_ps(c8, a, b);
            c9 = _mm512_fmadd_ps(c9, a, b);
            c10 = _mm512_fmadd_ps(c10, a, b);
            c11 = _mm512_fmadd_ps(c11, a, b);
        }
        let s01 = _mm512_add_ps(_mm512_add_ps(c0, c1), _mm512_add_ps(c2, c3));
        let s45 = _mm512_add_ps(_mm512_add_ps(c4, c5), _mm512_add_ps(c6, c7));
        let s89 = _mm512_add_ps(_mm512_add_ps(c8, c9), _mm512_add_ps(c10, c11));
        _mm512_reduce_add_ps(_mm512_add_ps(_mm512_add_ps(s01, s45), s89))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_available_loop_gives_a_finite_positive_peak() {
        for isa in [Isa::Avx2Fma, Isa::Avx512, Isa::Scalar] {
            if isa.available() {
                assert!(fma_loop(isa, 1000).is_finite());
            }
        }
        let p = peak_gflops(1);
        assert!(p.gflops.is_finite() && p.gflops > 0.0, "{p:?}");
    }

    #[test]
    fn loops_agree_on_the_chain_values() {
        // Every loop computes the same chains; the vector ones sum 8 or 16 lanes.
        let s = fma_scalar(100);
        for isa in [Isa::Avx2Fma, Isa::Avx512] {
            if isa.available() {
                let v = fma_loop(isa, 100);
                let want = s * isa.lanes() as f32;
                assert!((v - want).abs() <= 1e-4 * want.abs(), "{isa:?}: {v} vs {want}");
            }
        }
    }
}
