//! What callers write of the pipeline's output, byte-identical on host and
//! device: KITTI pose lines (C's `%.9e` for every number, without an
//! allocator), 16-bit depth (depth × 256 in network units, as KITTI
//! stores metres × 256; docs/design.md §6) and the depth PNG that holds it.

use core::fmt;

use crate::error::{Error, Result};
use crate::flash_image::CRC;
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

/// Bytes of one stored deflate block's payload at most.
const STORED_BLOCK: usize = 65535;

/// Bytes [`write_depth_png`] writes for a `width × height` map: signature,
/// IHDR, one IDAT of a zlib stream of stored blocks (one filter byte and
/// `2 · width` bytes a row), IEND. `None` when it does not fit a `usize` or a
/// PNG chunk (2³¹ − 1 bytes).
pub fn depth_png_len(width: usize, height: usize) -> Option<usize> {
    let raw = width.checked_mul(2)?.checked_add(1)?.checked_mul(height)?;
    let blocks = raw.div_ceil(STORED_BLOCK).max(1);
    let zlib = blocks.checked_mul(5)?.checked_add(raw)?.checked_add(6)?;
    if zlib > i32::MAX as usize {
        return None;
    }
    zlib.checked_add(8 + 25 + 12 + 12)
}

/// A quantised depth map ([`quantise_depth`], row-major, `width × height`)
/// as a 16-bit grayscale PNG in `out`; returns the bytes written
/// ([`depth_png_len`]). Every row has filter type 0 and the deflate stream is
/// stored blocks: the bytes are a function of the values alone, so every
/// writer of this format — `dpvo run`, `dpvo-fw`, the C interface, a
/// microcontroller — writes the same file without an allocator or a
/// compressor. [`Error::BadLength`] when `depth` is not `width · height`
/// values or the size is 0 or too large for a PNG; [`Error::OutputTooSmall`]
/// when `out` is short.
pub fn write_depth_png(depth: &[u16], width: usize, height: usize, out: &mut [u8]) -> Result<usize> {
    if width == 0 || height == 0 || width > u32::MAX as usize || height > u32::MAX as usize {
        return Err(Error::BadLength("depth PNG size"));
    }
    let total = depth_png_len(width, height).ok_or(Error::BadLength("depth PNG size"))?;
    if width.checked_mul(height) != Some(depth.len()) {
        return Err(Error::BadLength("depth map"));
    }
    if out.len() < total {
        return Err(Error::OutputTooSmall { needed: total, got: out.len() });
    }
    let mut w = PngWriter { out, at: 0 };
    w.put(&[0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n']);
    let mut ihdr = [0u8; 13];
    ihdr[..4].copy_from_slice(&(width as u32).to_be_bytes());
    ihdr[4..8].copy_from_slice(&(height as u32).to_be_bytes());
    // Bit depth 16, colour type 0 (gray); deflate, adaptive filtering, no interlace.
    ihdr[8..].copy_from_slice(&[16, 0, 0, 0, 0]);
    w.chunk(b"IHDR", |w| w.put(&ihdr));
    let zlib = total - (8 + 25 + 12 + 12);
    w.put(&(zlib as u32).to_be_bytes());
    let idat = w.at;
    w.put(b"IDAT");
    // CMF 0x78 (deflate, 32 KiB window), FLG 0x01 (no dictionary, check bits).
    w.put(&[0x78, 0x01]);
    let raw = (2 * width + 1) * height;
    let mut adler = Adler32::new();
    let mut left_in_block = 0usize;
    let mut emitted = 0usize;
    let mut byte = |w: &mut PngWriter<'_>, b: u8| {
        if left_in_block == 0 {
            left_in_block = (raw - emitted).min(STORED_BLOCK);
            let last = emitted + left_in_block == raw;
            let len = left_in_block as u16;
            w.put(&[u8::from(last)]);
            w.put(&len.to_le_bytes());
            w.put(&(!len).to_le_bytes());
        }
        w.put(&[b]);
        adler.push(b);
        left_in_block -= 1;
        emitted += 1;
    };
    for row in depth.chunks_exact(width) {
        byte(&mut w, 0);
        for &v in row {
            let [hi, lo] = v.to_be_bytes();
            byte(&mut w, hi);
            byte(&mut w, lo);
        }
    }
    w.put(&adler.finish().to_be_bytes());
    w.crc_from(idat);
    w.chunk(b"IEND", |_| {});
    Ok(w.at)
}

/// Appends to a buffer whose length [`write_depth_png`] has checked.
struct PngWriter<'a> {
    out: &'a mut [u8],
    at: usize,
}

impl PngWriter<'_> {
    fn put(&mut self, bytes: &[u8]) {
        self.out[self.at..self.at + bytes.len()].copy_from_slice(bytes);
        self.at += bytes.len();
    }

    /// Length, type, what `body` writes, CRC.
    fn chunk(&mut self, kind: &[u8; 4], body: impl FnOnce(&mut Self)) {
        let len_at = self.at;
        self.put(&[0; 4]);
        let start = self.at;
        self.put(kind);
        body(self);
        let len = (self.at - start - 4) as u32;
        self.out[len_at..start].copy_from_slice(&len.to_be_bytes());
        self.crc_from(start);
    }

    /// The CRC of a chunk's type and data, which start at `start`.
    fn crc_from(&mut self, start: usize) {
        let crc = CRC.checksum(&self.out[start..self.at]);
        self.put(&crc.to_be_bytes());
    }
}

/// zlib's Adler-32 of the uncompressed bytes.
struct Adler32 {
    a: u32,
    b: u32,
}

impl Adler32 {
    const MOD: u32 = 65521;

    fn new() -> Adler32 {
        Adler32 { a: 1, b: 0 }
    }

    fn push(&mut self, byte: u8) {
        self.a = (self.a + byte as u32) % Self::MOD;
        self.b = (self.b + self.a) % Self::MOD;
    }

    fn finish(&self) -> u32 {
        (self.b << 16) | self.a
    }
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

    /// Lengths follow the layout; the file starts with the signature and
    /// ends with IEND's fixed CRC; a map over one stored block splits into
    /// blocks of at most 65535 bytes whose headers hold LEN and its
    /// complement; short outputs and wrong sizes are refused.
    #[test]
    fn depth_png_layout() {
        let mut out = [0u8; 200];
        let n = write_depth_png(&[0x1234, 0xabcd], 2, 1, &mut out).unwrap();
        assert_eq!(Some(n), depth_png_len(2, 1));
        assert_eq!(n, 8 + 25 + 12 + (2 + 5 + 5 + 4) + 12);
        assert_eq!(&out[..8], b"\x89PNG\r\n\x1a\n");
        assert_eq!(&out[n - 12..n], &[0, 0, 0, 0, b'I', b'E', b'N', b'D', 0xae, 0x42, 0x60, 0x82]);
        // IDAT: zlib header, one final stored block of 5 bytes, the row.
        let idat = 8 + 25;
        assert_eq!(&out[idat + 4..idat + 8], b"IDAT");
        assert_eq!(&out[idat + 8..idat + 20], &[0x78, 0x01, 1, 5, 0, 0xfa, 0xff, 0, 0x12, 0x34, 0xab, 0xcd]);
        assert_eq!(write_depth_png(&[0; 2], 2, 1, &mut out[..n - 1]), Err(Error::OutputTooSmall { needed: n, got: n - 1 }));
        assert_eq!(write_depth_png(&[0; 3], 2, 1, &mut out), Err(Error::BadLength("depth map")));
        assert_eq!(write_depth_png(&[], 0, 1, &mut out), Err(Error::BadLength("depth PNG size")));
        assert_eq!(depth_png_len(usize::MAX / 2, 2), None);
        // 32768 pixels a row: 65537 raw bytes, two blocks (65535 and 2 bytes).
        assert_eq!(depth_png_len(32768, 1), Some(8 + 25 + 12 + 65537 + 10 + 6 + 12));
    }
}
