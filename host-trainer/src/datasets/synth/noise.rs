//! Procedural noise for textures: seeded gradient (Perlin-style) noise in 1, 2 and 3
//! dimensions and fractal sums of it whose octaves are band-limited to the pixel
//! footprint.
//!
//! The footprint (the size of one pixel projected onto the surface, metres) decides
//! which octaves are kept: an octave whose wavelength is below two footprints would
//! alias, so it fades out between four and two footprints. Textures therefore carry
//! detail at every scale the camera resolves — near walls show centimetre grain, far
//! walls metre-scale blotches — and never shimmer between frames.

use super::rng::mix64;

/// Quintic fade `6t^5 − 15t^4 + 10t^3` (C2-continuous interpolation weight).
#[inline]
fn fade(t: f64) -> f64 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

#[inline]
fn lattice(seed: u32, x: i64, y: i64, z: i64) -> u64 {
    mix64(
        (seed as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)
            ^ (x as u64).wrapping_mul(0x8cb9_2ba7_2f3d_8dd7)
            ^ (y as u64).wrapping_mul(0xd6e8_feb8_6659_fd93)
            ^ (z as u64).wrapping_mul(0xa076_1d64_78bd_642f),
    )
}

/// Dot product of the lattice gradient at a corner with the offset `(x, y, z)`.
/// Gradients are the 12 cube-edge directions (Perlin 2002), padded to 16.
#[inline]
fn grad3(h: u64, x: f64, y: f64, z: f64) -> f64 {
    match h >> 60 {
        0 | 12 => x + y,
        1 | 13 => -x + y,
        2 => x - y,
        3 => -x - y,
        4 => x + z,
        5 => -x + z,
        6 => x - z,
        7 => -x - z,
        8 | 14 => y + z,
        9 => -y + z,
        10 => y - z,
        _ => -y - z,
    }
}

/// Seeded 3-D gradient noise, roughly in `[-1, 1]`, zero at lattice points, unit period.
pub fn gradient3(seed: u32, x: f64, y: f64, z: f64) -> f64 {
    let (fx, fy, fz) = (x.floor(), y.floor(), z.floor());
    let (ix, iy, iz) = (fx as i64, fy as i64, fz as i64);
    let (x, y, z) = (x - fx, y - fy, z - fz);
    let (u, v, w) = (fade(x), fade(y), fade(z));
    let c = |dx: i64, dy: i64, dz: i64| grad3(lattice(seed, ix + dx, iy + dy, iz + dz), x - dx as f64, y - dy as f64, z - dz as f64);
    let x00 = lerp(u, c(0, 0, 0), c(1, 0, 0));
    let x10 = lerp(u, c(0, 1, 0), c(1, 1, 0));
    let x01 = lerp(u, c(0, 0, 1), c(1, 0, 1));
    let x11 = lerp(u, c(0, 1, 1), c(1, 1, 1));
    lerp(w, lerp(v, x00, x10), lerp(v, x01, x11))
}

/// Seeded 2-D gradient noise, roughly in `[-1, 1]`.
pub fn gradient2(seed: u32, x: f64, y: f64) -> f64 {
    gradient3(seed, x, y, 0.37)
}

/// Seeded 1-D smooth noise (gradient noise along a line), roughly in `[-1, 1]`.
pub fn gradient1(seed: u32, x: f64) -> f64 {
    let f = x.floor();
    let i = f as i64;
    let t = x - f;
    let g = |k: i64| (super::rng::unit(lattice(seed, i + k, 7, 11)) * 2.0 - 1.0) * 2.0;
    lerp(fade(t), g(0) * t, g(1) * (t - 1.0))
}

/// Linear interpolation `a + t (b − a)`.
#[inline]
pub fn lerp(t: f64, a: f64, b: f64) -> f64 {
    a + t * (b - a)
}

/// Hermite smoothstep of `x` between `e0` and `e1`, clamped to `[0, 1]`.
#[inline]
pub fn smoothstep(e0: f64, e1: f64, x: f64) -> f64 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Weight of an octave of wavelength `wavelength` (metres) at pixel footprint
/// `footprint` (metres): 1 above four footprints, 0 below two.
#[inline]
pub fn octave_weight(wavelength: f64, footprint: f64) -> f64 {
    smoothstep(2.0, 4.0, wavelength / footprint.max(1e-9))
}

/// Fractal sum ("fBm") of 3-D gradient noise.
///
/// `freq` is the base frequency (cycles per metre), `octaves` the most octaves, each
/// doubling the frequency with amplitude `gain` times the previous. Octaves too
/// fine for `footprint` (metres) fade out. The result is normalised by the sum of all
/// amplitudes, so it stays roughly in `[-1, 1]` and loses contrast (not brightness)
/// as detail is filtered away.
pub fn fbm3(seed: u32, p: [f64; 3], freq: f64, octaves: u32, gain: f64, footprint: f64) -> f64 {
    let mut sum = 0.0;
    let mut norm = 0.0;
    let mut amp = 1.0;
    let mut f = freq;
    for o in 0..octaves {
        let w = octave_weight(1.0 / f, footprint);
        norm += amp;
        if w > 0.0 {
            let s = seed.wrapping_add(o.wrapping_mul(0x9e37));
            sum += w * amp * gradient3(s, p[0] * f, p[1] * f, p[2] * f);
        }
        amp *= gain;
        f *= 2.03;
    }
    sum / norm
}

/// Fractal sum of 2-D gradient noise; same conventions as [`fbm3`].
pub fn fbm2(seed: u32, p: [f64; 2], freq: f64, octaves: u32, gain: f64, footprint: f64) -> f64 {
    fbm3(seed, [p[0], p[1], 0.0], freq, octaves, gain, footprint)
}

/// Ridged fractal noise in `[0, 1]`: sharp creases (rock cracks, strata) where the
/// underlying noise crosses zero; same conventions as [`fbm3`].
pub fn ridged3(seed: u32, p: [f64; 3], freq: f64, octaves: u32, gain: f64, footprint: f64) -> f64 {
    let mut sum = 0.0;
    let mut norm = 0.0;
    let mut amp = 1.0;
    let mut f = freq;
    for o in 0..octaves {
        let w = octave_weight(1.0 / f, footprint);
        norm += amp;
        if w > 0.0 {
            let s = seed.wrapping_add(o.wrapping_mul(0x7f4a));
            let n = gradient3(s, p[0] * f, p[1] * f, p[2] * f).abs();
            // Filtered-out octaves contribute their mean (≈0.35) instead of detail.
            sum += amp * (w * (1.0 - n) + (1.0 - w) * 0.65);
        } else {
            sum += amp * 0.65;
        }
        amp *= gain;
        f *= 2.03;
    }
    sum / norm
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gradient_noise_is_bounded_continuous_and_seeded() {
        let mut max: f64 = 0.0;
        for i in 0..5000 {
            let t = i as f64 * 0.0137;
            let v = gradient3(1, t, t * 0.7 + 3.0, -t * 1.3);
            max = max.max(v.abs());
            let dv = gradient3(1, t + 1e-6, t * 0.7 + 3.0, -t * 1.3) - v;
            assert!(dv.abs() < 1e-4, "discontinuity at {t}");
        }
        assert!(max < 1.5 && max > 0.3, "range {max}");
        assert_eq!(gradient3(1, 2.0, 3.0, 4.0), 0.0);
        assert_ne!(gradient3(1, 0.3, 0.4, 0.5), gradient3(2, 0.3, 0.4, 0.5));
        assert!(gradient1(3, 0.5).abs() <= 1.0);
    }

    #[test]
    fn fine_octaves_fade_with_footprint() {
        let p = [0.31, 1.7, -2.2];
        let fine = fbm3(5, p, 1.0, 8, 0.5, 1e-4);
        let coarse = fbm3(5, p, 1.0, 8, 0.5, 10.0);
        assert_eq!(coarse, 0.0, "everything below the footprint is filtered");
        assert!(fine.abs() <= 1.5);
        let r = ridged3(5, p, 1.0, 6, 0.5, 10.0);
        assert!((r - 0.65).abs() < 1e-12);
    }
}
