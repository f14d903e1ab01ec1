//! Building blocks of the procedural materials: linear-light RGB arithmetic and
//! box-filtered (anti-aliased) patterns.
//!
//! Patterns take a coordinate in metres on the surface and the pixel footprint in
//! metres, and return the fraction of the footprint that the pattern covers, so sharp
//! features (window frames, lane markings, mortar joints, cables) are drawn with exact
//! area coverage at any distance instead of aliasing. Colours are linear light in
//! `[0, 1]` per channel; the sensor model applies exposure and the sRGB curve.

/// Linear-light RGB.
pub type Rgb = [f64; 3];

/// An sRGB colour given as 8-bit components, converted to linear light.
pub fn srgb(r: u8, g: u8, b: u8) -> Rgb {
    let f = |c: u8| {
        let c = c as f64 / 255.0;
        if c <= 0.04045 {
            c / 12.92
        } else {
            ((c + 0.055) / 1.055).powf(2.4)
        }
    };
    [f(r), f(g), f(b)]
}

/// Linear light to an sRGB-encoded value in `[0, 1]` (clamped).
#[inline]
pub fn linear_to_srgb(c: f64) -> f64 {
    let c = c.clamp(0.0, 1.0);
    if c <= 0.003_130_8 {
        12.92 * c
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    }
}

/// `a + t (b − a)` per channel.
#[inline]
pub fn mix(a: Rgb, b: Rgb, t: f64) -> Rgb {
    [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), a[2] + t * (b[2] - a[2])]
}

/// `a · k`.
#[inline]
pub fn scale(a: Rgb, k: f64) -> Rgb {
    [a[0] * k, a[1] * k, a[2] * k]
}

/// `a ⊙ b` (per channel).
#[inline]
pub fn mul(a: Rgb, b: Rgb) -> Rgb {
    [a[0] * b[0], a[1] * b[1], a[2] * b[2]]
}

/// `a + b`.
#[inline]
pub fn add(a: Rgb, b: Rgb) -> Rgb {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

/// Multiplies each channel by `1 + amount·(n, n·0.9, n·0.8)`: a slightly warm
/// brightness variation from a noise value `n` in about `[-1, 1]`.
#[inline]
pub fn vary(a: Rgb, n: f64, amount: f64) -> Rgb {
    [(a[0] * (1.0 + amount * n)).max(0.0), (a[1] * (1.0 + amount * 0.9 * n)).max(0.0), (a[2] * (1.0 + amount * 0.8 * n)).max(0.0)]
}

/// Fraction of the window `[x − fp/2, x + fp/2]` inside `[lo, hi]`.
#[inline]
pub fn box_coverage(x: f64, lo: f64, hi: f64, fp: f64) -> f64 {
    let fp = fp.max(1e-6);
    let a = (x - fp / 2.0).clamp(lo, hi);
    let b = (x + fp / 2.0).clamp(lo, hi);
    (b - a) / fp
}

/// Integral of the periodic pulse train (1 on `[0, width)` of every `period`) from 0 to x.
#[inline]
fn pulse_integral(x: f64, period: f64, width: f64) -> f64 {
    let n = (x / period).floor();
    n * width + (x - n * period).min(width)
}

/// Fraction of the window `[x − fp/2, x + fp/2]` covered by pulses of `width` repeating
/// every `period` (pulse `k` covers `[k·period, k·period + width)`); tends to the duty
/// cycle `width/period` when the footprint spans many periods.
#[inline]
pub fn pulse_coverage(x: f64, period: f64, width: f64, fp: f64) -> f64 {
    let fp = fp.max(1e-6);
    (pulse_integral(x + fp / 2.0, period, width) - pulse_integral(x - fp / 2.0, period, width)) / fp
}

/// Coverage of a grid of lines of `width` every `period` in two directions (mortar,
/// tile joints, panel seams): `1 − (1 − cu)(1 − cv)`.
#[inline]
pub fn grid_coverage(u: f64, v: f64, period_u: f64, period_v: f64, width: f64, fp: f64) -> f64 {
    let cu = pulse_coverage(u + width / 2.0, period_u, width, fp);
    let cv = pulse_coverage(v + width / 2.0, period_v, width, fp);
    1.0 - (1.0 - cu) * (1.0 - cv)
}

/// Index of the cell of size `period` containing `x`.
#[inline]
pub fn cell(x: f64, period: f64) -> i64 {
    (x / period).floor() as i64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coverage_is_exact_and_filters_to_duty_cycle() {
        assert!((box_coverage(0.0, -1.0, 1.0, 0.5) - 1.0).abs() < 1e-12);
        assert!((box_coverage(1.0, -1.0, 1.0, 0.5) - 0.5).abs() < 1e-12);
        assert!((pulse_coverage(0.1, 1.0, 0.2, 0.01) - 1.0).abs() < 1e-12);
        assert!((pulse_coverage(0.5, 1.0, 0.2, 0.01)).abs() < 1e-12);
        assert!((pulse_coverage(0.37, 1.0, 0.2, 50.0) - 0.2).abs() < 0.01);
        let g = grid_coverage(0.0, 0.5, 1.0, 1.0, 0.1, 0.01);
        assert!((g - 1.0).abs() < 1e-9);
    }

    #[test]
    fn srgb_round_trip() {
        let c = srgb(128, 64, 200);
        assert!((linear_to_srgb(c[0]) * 255.0 - 128.0).abs() < 0.01);
        assert!((linear_to_srgb(c[2]) * 255.0 - 200.0).abs() < 0.01);
    }
}
