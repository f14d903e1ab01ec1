//! What callers write of the pipeline's output, byte-identical on host and
//! device: KITTI pose lines (C's `%.9e` for every number, without an
//! allocator) and 16-bit depth (depth × 256 in network units, as KITTI
//! stores metres × 256; docs/design.md §6).

use core::fmt;

use crate::error::{Error, Result};
use crate::pose::odometry::FramePose;
use crate::pose::se3::kitti_row;

/// One KITTI pose line (no newline): the 12 numbers of `[R | t]`
/// (camera-to-world, row-major, [`kitti_row`]), separated by single spaces,
/// each as [`CExp`] writes it (C's `%.9e`, e.g. `1.000000000e+00`). Host and
/// device write `poses.txt` as `KittiLine` + `'\n'` for every frame, so their
/// files are identical byte for byte.
#[derive(Debug, Clone, Copy)]
pub struct KittiLine(pub [f64; 12]);

impl KittiLine {
    /// The line of a pose.
    pub fn of(pose: &FramePose) -> KittiLine {
        KittiLine(kitti_row(&pose.pose))
    }
}

impl fmt::Display for KittiLine {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, v) in self.0.iter().enumerate() {
            if i > 0 {
                f.write_str(" ")?;
            }
            fmt::Display::fmt(&CExp(*v), f)?;
        }
        Ok(())
    }
}

/// An `f64` written as C's `printf("%.9e")`: one digit, a point, nine
/// digits, `e`, the exponent's sign and at least two exponent digits
/// (`-1.234567890e-05`); `nan`, `inf`, `-inf` for the non-finite. Rust's
/// float formatting rounds the exact binary value to nearest, ties to even,
/// as glibc does, so the digits agree with C (and NumPy's `%.9e`).
#[derive(Debug, Clone, Copy)]
pub struct CExp(pub f64);

/// A small `fmt::Write` buffer on the stack.
struct StackBuf {
    buf: [u8; 40],
    len: usize,
}

impl fmt::Write for StackBuf {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        let b = s.as_bytes();
        let end = self.len.checked_add(b.len()).filter(|&e| e <= self.buf.len()).ok_or(fmt::Error)?;
        self.buf[self.len..end].copy_from_slice(b);
        self.len = end;
        Ok(())
    }
}

impl fmt::Display for CExp {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let v = self.0;
        if v.is_nan() {
            return f.write_str("nan");
        }
        if v.is_infinite() {
            return f.write_str(if v > 0.0 { "inf" } else { "-inf" });
        }
        let mut s = StackBuf { buf: [0; 40], len: 0 };
        fmt::write(&mut s, format_args!("{v:.9e}"))?;
        let text = core::str::from_utf8(&s.buf[..s.len]).map_err(|_| fmt::Error)?;
        // Rust writes `1.234567890e-5` / `1.234567890e5`.
        let (mantissa, exp) = text.split_once('e').ok_or(fmt::Error)?;
        let (sign, digits) = match exp.strip_prefix('-') {
            Some(d) => ('-', d),
            None => ('+', exp),
        };
        f.write_str(mantissa)?;
        f.write_str("e")?;
        f.write_str(if sign == '-' { "-" } else { "+" })?;
        if digits.len() < 2 {
            f.write_str("0")?;
        }
        f.write_str(digits)
    }
}

/// Depth × 256 as in KITTI depth PNGs (docs/design.md §6; here `d` is in
/// network units, where KITTI has metres), quantised: 0 ("no value")
/// for a non-finite or non-positive depth; otherwise `round(d · 256)` (ties
/// away from zero, in f32) clamped to `1..=65535`, so that a valid depth never
/// reads as "no value" and a far one saturates at 255.996.
pub fn depth_to_u16(d: f32) -> u16 {
    if !d.is_finite() || d <= 0.0 {
        return 0;
    }
    let q = libm::roundf(d * 256.0);
    if q >= 65535.0 {
        65535
    } else if q < 1.0 {
        1
    } else {
        q as u16
    }
}

/// [`depth_to_u16`] over a whole map (`out.len() == depth.len()`, else
/// [`Error::BadLength`]).
pub fn quantise_depth(depth: &[f32], out: &mut [u16]) -> Result<()> {
    if depth.len() != out.len() {
        return Err(Error::BadLength("quantised depth output"));
    }
    for (o, &d) in out.iter_mut().zip(depth) {
        *o = depth_to_u16(d);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::fmt::Write;

    fn fmt_exp(v: f64) -> StackBuf {
        let mut s = StackBuf { buf: [0; 40], len: 0 };
        write!(s, "{}", CExp(v)).unwrap();
        s
    }

    fn as_str(s: &StackBuf) -> &str {
        core::str::from_utf8(&s.buf[..s.len]).unwrap()
    }

    #[test]
    fn c_exp_matches_printf() {
        let cases: [(f64, &str); 9] = [
            (1.0, "1.000000000e+00"),
            (0.0, "0.000000000e+00"),
            (-0.0, "-0.000000000e+00"),
            (-1.234567890123e-5, "-1.234567890e-05"),
            (6.02214076e23, "6.022140760e+23"),
            (1e-300, "1.000000000e-300"),
            (0.5, "5.000000000e-01"),
            (f64::NAN, "nan"),
            (f64::NEG_INFINITY, "-inf"),
        ];
        for (v, want) in cases {
            assert_eq!(as_str(&fmt_exp(v)), want, "{v}");
        }
    }

    #[test]
    fn depth_quantisation() {
        assert_eq!(depth_to_u16(f32::NAN), 0);
        assert_eq!(depth_to_u16(-1.0), 0);
        assert_eq!(depth_to_u16(0.0), 0);
        assert_eq!(depth_to_u16(1e-6), 1);
        assert_eq!(depth_to_u16(1.0), 256);
        assert_eq!(depth_to_u16(1.0 + 1.5 / 256.0), 258);
        assert_eq!(depth_to_u16(300.0), 65535);
        assert_eq!(depth_to_u16(f32::INFINITY), 0);
    }
}
