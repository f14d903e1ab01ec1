//! Deterministic pseudo-random numbers for the synthetic generator.
//!
//! Everything the generator draws comes from [`RandomStream`]s seeded from
//! `--seed`, or from the stateless [`hash`] functions (for per-pixel sensor noise and
//! procedural textures, so that pixels can be computed in any order, on any thread,
//! with byte-identical results). No platform or library RNG is involved, so a seed
//! means the same sequence on every machine and every version of the dependencies.

pub use dpvo_core::flash_writer::mix64;
use dpvo_core::flash_writer::SplitMix64;

/// Hashes a tuple of integers into 64 well-mixed bits (order matters).
#[inline]
pub fn hash(parts: &[u64]) -> u64 {
    let mut h = 0x9e37_79b9_7f4a_7c15u64;
    for &p in parts {
        h = mix64(h ^ p.wrapping_mul(0xd6e8_feb8_6659_fd93));
    }
    h
}

/// Maps 64 random bits to a uniform number in `[0, 1)` (53 bits of precision).
#[inline]
pub fn unit(bits: u64) -> f64 {
    (bits >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Maps 64 random bits to an (approximately) standard normal number.
///
/// Box–Muller on the two 32-bit halves; 32 bits per uniform is ample for noise.
#[inline]
pub fn normal(bits: u64) -> f64 {
    let u1 = ((bits >> 32) as f64 + 0.5) / 4_294_967_296.0;
    let u2 = ((bits & 0xffff_ffff) as f64) / 4_294_967_296.0;
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A seeded random stream: the core's [`SplitMix64`] and the draws the
/// generator and the trainer make from it.
#[derive(Debug, Clone)]
pub struct RandomStream(SplitMix64);

impl RandomStream {
    /// A stream seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        RandomStream(SplitMix64(seed))
    }

    /// The next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.0.next_u64()
    }

    /// Uniform in `[0, 1)`.
    pub fn uniform(&mut self) -> f64 {
        unit(self.next_u64())
    }

    /// Uniform in `[lo, hi)`.
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Uniform integer in `0..n` (`n > 0`).
    pub fn below(&mut self, n: u64) -> u64 {
        // Multiply-shift: bias below 2^-64 * n, irrelevant here.
        ((self.next_u64() as u128 * n as u128) >> 64) as u64
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        self.uniform() < p
    }

    /// −1 or +1 with equal probability.
    pub fn sign(&mut self) -> f64 {
        if self.next_u64() & 1 == 0 {
            -1.0
        } else {
            1.0
        }
    }

    /// Standard normal.
    pub fn normal(&mut self) -> f64 {
        normal(self.next_u64())
    }

    /// An independent stream derived from this one and `tag` (does not advance `self`).
    pub fn fork(&self, tag: u64) -> RandomStream {
        RandomStream::new(hash(&[self.0 .0, tag]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_first_values() {
        // Reference values of SplitMix64 seeded with 0 (from the published algorithm).
        let mut r = RandomStream::new(0);
        assert_eq!(r.next_u64(), 0xe220_a839_7b1d_cdaf);
        assert_eq!(r.next_u64(), 0x6e78_9e6a_a1b9_65f4);
    }

    #[test]
    fn uniform_and_normal_moments() {
        let mut r = RandomStream::new(7);
        let n = 20_000;
        let (mut s, mut s2, mut g, mut g2) = (0.0, 0.0, 0.0, 0.0);
        for _ in 0..n {
            let u = r.uniform();
            assert!((0.0..1.0).contains(&u));
            s += u;
            s2 += u * u;
            let x = r.normal();
            g += x;
            g2 += x * x;
        }
        let nf = n as f64;
        assert!((s / nf - 0.5).abs() < 0.01);
        assert!((s2 / nf - 1.0 / 3.0).abs() < 0.01);
        assert!((g / nf).abs() < 0.03);
        assert!((g2 / nf - 1.0).abs() < 0.05);
    }

    #[test]
    fn below_stays_in_range_and_forks_differ() {
        let mut r = RandomStream::new(3);
        for _ in 0..1000 {
            assert!(r.below(5) < 5);
        }
        assert_ne!(r.fork(1).next_u64(), r.fork(2).next_u64());
        assert_ne!(hash(&[1, 2]), hash(&[2, 1]));
    }
}
