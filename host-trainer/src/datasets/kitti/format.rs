//! KITTI odometry file formats: `calib.txt`, `poses/NN.txt`, `times.txt`, 8-bit image
//! and 16-bit depth PNGs, and the typed [`DataError`] every reader failure becomes.
//!
//! Depth PNGs are 16-bit grayscale holding depth along the optical axis in metres ×
//! 256; 0 means "no value".

use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::{Path, PathBuf};

use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ExtendedColorType, ImageEncoder};
use nalgebra::Matrix3;

use crate::cli_error::CliError;
use crate::datasets::camera::{pose_from_row_major, Pose};

/// A dataset-reading failure. Every message starts with the path it is about.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// A directory the layout requires is absent.
    #[error("{}: missing directory ({what})", .path.display())]
    MissingDir {
        /// The directory looked for.
        path: PathBuf,
        /// What it should hold.
        what: &'static str,
    },
    /// The image directory holds no PNG.
    #[error("{}: no PNG images", .path.display())]
    NoImages {
        /// The image directory.
        path: PathBuf,
    },
    /// A file could not be read.
    #[error("{}: cannot read: {source}", .path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// An image could not be decoded.
    #[error("{}: unreadable image: {source}", .path.display())]
    Image {
        /// The image.
        path: PathBuf,
        /// The decoder's complaint.
        source: image::ImageError,
    },
    /// An image's size differs from the sequence's first image.
    #[error("{}: image is {found_w}x{found_h} but {first} is {w}x{h} (mixed image sizes)", .path.display())]
    MixedSizes {
        /// The odd image.
        path: PathBuf,
        /// Its size.
        found_w: u32,
        /// Its size.
        found_h: u32,
        /// The first image's file name.
        first: String,
        /// The first image's size.
        w: u32,
        /// The first image's size.
        h: u32,
    },
    /// A calibration or pose line does not hold 12 numbers.
    #[error("{}: line {line}: expected 12 numbers, found {count}", .path.display())]
    WrongCount {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// Numbers found.
        count: usize,
    },
    /// A token is not a number.
    #[error("{}: line {line}: not a number: {token:?}", .path.display())]
    NotANumber {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// The token.
        token: String,
    },
    /// A number that parses but is NaN or infinite.
    #[error("{}: line {line}: not a finite number: {token:?}", .path.display())]
    NotFinite {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// The token.
        token: String,
    },
    /// Numbers that parse but mean nothing: a pose whose rotation block is no
    /// rotation, a timestamp that does not increase.
    #[error("{}: line {line}: {what}", .path.display())]
    BadValue {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        what: String,
    },
    /// A camera projection no camera has (a focal length that is not positive).
    #[error("{}: camera projection has {what}", .path.display())]
    BadProjection {
        /// The calibration file.
        path: PathBuf,
        /// What is wrong.
        what: String,
    },
    /// No camera projection in the calibration file.
    #[error("{}: no P2:/P0: line and no bare 12-number line", .path.display())]
    NoProjection {
        /// The calibration file.
        path: PathBuf,
    },
    /// The pose or timestamp file has a different number of entries than the images.
    #[error("{}: {entries} {what} for {frames} frames", .path.display())]
    CountMismatch {
        /// The file.
        path: PathBuf,
        /// "poses" or "timestamps".
        what: &'static str,
        /// Entries in the file.
        entries: usize,
        /// Images in the sequence.
        frames: usize,
    },
    /// A depth PNG is not 16-bit grayscale, or not the image size.
    #[error("{}: bad depth PNG: {what}", .path.display())]
    DepthFormat {
        /// The depth file.
        path: PathBuf,
        /// What is wrong.
        what: String,
    },
    /// A frame index past the end of the sequence.
    #[error("{}: frame {index} out of range ({len} frames)", .path.display())]
    FrameIndex {
        /// The sequence directory.
        path: PathBuf,
        /// Requested index.
        index: usize,
        /// Frames in the sequence.
        len: usize,
    },
    /// A requested network resolution of zero.
    #[error("{}: invalid target size {w}x{h}", .path.display())]
    BadSize {
        /// The sequence directory.
        path: PathBuf,
        /// Requested width.
        w: u32,
        /// Requested height.
        h: u32,
    },
}

impl From<DataError> for CliError {
    fn from(e: DataError) -> CliError {
        CliError::Input(e.to_string())
    }
}

fn read_text(path: &Path) -> Result<String, DataError> {
    std::fs::read_to_string(path).map_err(|source| DataError::Io { path: path.to_path_buf(), source })
}

fn parse_numbers(path: &Path, line_no: usize, text: &str) -> Result<Vec<f64>, DataError> {
    text.split_whitespace()
        .map(|tok| {
            let v = tok.parse::<f64>().map_err(|_| DataError::NotANumber {
                path: path.to_path_buf(),
                line: line_no,
                token: tok.to_string(),
            })?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(DataError::NotFinite { path: path.to_path_buf(), line: line_no, token: tok.to_string() })
            }
        })
        .collect()
}

fn twelve(path: &Path, line: usize, v: Vec<f64>) -> Result<[f64; 12], DataError> {
    let count = v.len();
    v.try_into().map_err(|_| DataError::WrongCount { path: path.to_path_buf(), line, count })
}

/// A parsed `calib.txt`: labelled 3×4 matrices (`P0`…`P3`, `Tr`) and bare 12-number
/// lines (as in KITTI's single-camera samples), in file order.
#[derive(Debug, Clone, Default)]
pub struct Calib {
    /// Labelled matrices, row-major.
    pub labelled: BTreeMap<String, [f64; 12]>,
    /// Unlabelled 12-number lines.
    pub bare: Vec<[f64; 12]>,
}

impl Calib {
    /// The projection matrix of camera `want` (`"P2"` or `"P0"`): that label, else the
    /// other of P2/P0, else the first bare line.
    pub fn projection(&self, want: &str) -> Option<[f64; 12]> {
        let other = if want == "P2" { "P0" } else { "P2" };
        self.labelled.get(want).or_else(|| self.labelled.get(other)).or_else(|| self.bare.first()).copied()
    }
    /// [`Calib::projection`] of `path`'s calibration, checked: present, and
    /// with positive focal lengths (`P[0][0]`, `P[1][1]`).
    pub fn checked_projection(&self, want: &str, path: &Path) -> Result<[f64; 12], DataError> {
        let p = self.projection(want).ok_or_else(|| DataError::NoProjection { path: path.to_path_buf() })?;
        for (what, f) in [("fx", p[0]), ("fy", p[5])] {
            if f <= 0.0 {
                return Err(DataError::BadProjection {
                    path: path.to_path_buf(),
                    what: format!("focal length {what} = {f} (must be positive)"),
                });
            }
        }
        Ok(p)
    }
}

/// Reads `calib.txt` ([`parse_calib`]).
pub fn read_calib(path: &Path) -> Result<Calib, DataError> {
    parse_calib(path, &read_text(path)?)
}

/// Parses the text of calibration file `path` (named in errors). Lines labelled
/// `P<digit>:` or `Tr:` and unlabelled lines must hold 12 finite numbers; other
/// labelled lines are ignored.
pub fn parse_calib(path: &Path, text: &str) -> Result<Calib, DataError> {
    let mut calib = Calib::default();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        match line.split_once(':') {
            Some((label, rest)) => {
                let label = label.trim();
                let is_matrix =
                    label == "Tr" || (label.len() >= 2 && label.starts_with('P') && label[1..].chars().all(|c| c.is_ascii_digit()));
                if is_matrix {
                    let v = twelve(path, i + 1, parse_numbers(path, i + 1, rest)?)?;
                    calib.labelled.insert(label.to_string(), v);
                }
            }
            None => calib.bare.push(twelve(path, i + 1, parse_numbers(path, i + 1, line)?)?),
        }
    }
    Ok(calib)
}

/// Reads a KITTI pose file ([`parse_poses`]).
pub fn read_poses(path: &Path) -> Result<Vec<Pose>, DataError> {
    parse_poses(path, &read_text(path)?)
}

/// Parses the text of KITTI pose file `path` (named in errors): one
/// camera-to-world `[R | t]` per non-blank line, 12 finite numbers.
pub fn parse_poses(path: &Path, text: &str) -> Result<Vec<Pose>, DataError> {
    let mut poses = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let v = twelve(path, i + 1, parse_numbers(path, i + 1, line)?)?;
        check_rotation(path, i + 1, &v)?;
        poses.push(pose_from_row_major(&v));
    }
    Ok(poses)
}

/// How far a pose's rotation block may be from orthonormal, as the largest
/// entry of `|RᵀR − I|`: ground truth printed with 6 significant digits is
/// within 1e-5; a block that is further off is a different matrix.
const ROTATION_TOLERANCE: f64 = 1e-3;

/// Refuses a pose line whose rotation block (row-major `v[0..3]`, `v[4..7]`,
/// `v[8..11]`) is not a rotation: far from orthonormal, or a reflection.
fn check_rotation(path: &Path, line: usize, v: &[f64; 12]) -> Result<(), DataError> {
    let r = Matrix3::new(v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10]);
    let off = (r.transpose() * r - Matrix3::identity()).abs().max();
    let det = r.determinant();
    if off <= ROTATION_TOLERANCE && det > 0.0 {
        Ok(())
    } else {
        Err(DataError::BadValue {
            path: path.to_path_buf(),
            line,
            what: format!("the rotation block is not a rotation (largest entry of |RᵀR − I| {off:.3e}, det R {det:.3e})"),
        })
    }
}

/// Reads `times.txt` ([`parse_times`]).
pub fn read_times(path: &Path) -> Result<Vec<f64>, DataError> {
    parse_times(path, &read_text(path)?)
}

/// Parses the text of timestamp file `path` (named in errors): one finite
/// timestamp (seconds) per non-blank line, each later than the one before.
pub fn parse_times(path: &Path, text: &str) -> Result<Vec<f64>, DataError> {
    let mut times: Vec<f64> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let v = parse_numbers(path, i + 1, line)?;
        match v.len() {
            0 => continue,
            1 => {
                if let Some(&last) = times.last() {
                    if v[0] <= last {
                        let what = format!("timestamp {} does not increase (previous {last})", v[0]);
                        return Err(DataError::BadValue { path: path.to_path_buf(), line: i + 1, what });
                    }
                }
                times.push(v[0])
            }
            count => return Err(DataError::WrongCount { path: path.to_path_buf(), line: i + 1, count }),
        }
    }
    Ok(times)
}

/// A depth map: metres along the optical axis, row-major, 0 = no value.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthMap {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Depth per pixel, metres (0: none).
    pub data: Vec<f32>,
}

impl DepthMap {
    /// Depth at pixel `(u, v)`, metres (0: none).
    pub fn at(&self, u: u32, v: u32) -> f32 {
        self.data[(v * self.width + u) as usize]
    }

    /// Nearest-neighbour resampling to `width × height`: target pixel `(u, v)` takes
    /// the source pixel under its centre, `floor((u + 0.5)·W/W')` (no mixing across
    /// depth edges, "no value" stays 0).
    pub fn resize_nearest(&self, width: u32, height: u32) -> DepthMap {
        let sx = self.width as f64 / width as f64;
        let sy = self.height as f64 / height as f64;
        let mut data = Vec::with_capacity((width * height) as usize);
        for v in 0..height {
            let y = (((v as f64 + 0.5) * sy) as u32).min(self.height - 1);
            for u in 0..width {
                let x = (((u as f64 + 0.5) * sx) as u32).min(self.width - 1);
                data.push(self.at(x, y));
            }
        }
        DepthMap { width, height, data }
    }
}

/// Reads a 16-bit depth PNG (metres × 256, 0 = none).
pub fn read_depth_png(path: &Path) -> Result<DepthMap, DataError> {
    let img = image::open(path).map_err(|source| DataError::Image { path: path.to_path_buf(), source })?;
    match img {
        image::DynamicImage::ImageLuma16(b) => {
            Ok(DepthMap { width: b.width(), height: b.height(), data: b.as_raw().iter().map(|&d| d as f32 / 256.0).collect() })
        }
        other => {
            Err(DataError::DepthFormat { path: path.to_path_buf(), what: format!("expected 16-bit grayscale, found {:?}", other.color()) })
        }
    }
}

/// The 16-bit code of a depth in metres: `round(256·z)`, 0 for no value or ≥ 256 m.
pub fn depth_code(z: f32) -> u16 {
    let c = (z as f64 * 256.0).round();
    if z > 0.0 && c < 65536.0 {
        (c as u16).max(1)
    } else {
        0
    }
}

/// Encodes an 8-bit RGB image (HWC) as PNG bytes.
pub fn encode_rgb_png(width: u32, height: u32, rgb: &[u8]) -> anyhow::Result<Vec<u8>> {
    let mut out = Vec::new();
    PngEncoder::new_with_quality(Cursor::new(&mut out), CompressionType::Fast, FilterType::Adaptive).write_image(
        rgb,
        width,
        height,
        ExtendedColorType::Rgb8,
    )?;
    Ok(out)
}

/// Encodes a depth map (metres, 0 = none) as a 16-bit PNG with [`depth_code`].
pub fn encode_depth_png(width: u32, height: u32, depth: &[f32]) -> anyhow::Result<Vec<u8>> {
    let bytes: Vec<u8> = depth.iter().flat_map(|&z| depth_code(z).to_ne_bytes()).collect();
    let mut out = Vec::new();
    PngEncoder::new_with_quality(Cursor::new(&mut out), CompressionType::Fast, FilterType::Adaptive).write_image(
        &bytes,
        width,
        height,
        ExtendedColorType::L16,
    )?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn calib_labels_bare_lines_and_counts() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("calib.txt");
        let row = "1 0 2 0 0 3 4 0 0 0 1 0";
        std::fs::write(&p, format!("P0: {row}\nP2: 7 0 8 0 0 7 9 0 0 0 1 0\nK_00: 1 2 3\nTr: {row}\n")).unwrap();
        let c = read_calib(&p).unwrap();
        assert_eq!(c.projection("P2").unwrap()[0], 7.0);
        assert_eq!(c.projection("P0").unwrap()[0], 1.0);
        std::fs::write(&p, format!("{row}\n{row}")).unwrap();
        assert_eq!(read_calib(&p).unwrap().projection("P2").unwrap()[2], 2.0);
        std::fs::write(&p, "P2: 1 2 3\n").unwrap();
        let e = read_calib(&p).unwrap_err().to_string();
        assert!(e.contains("calib.txt") && e.contains("line 1") && e.contains("found 3"), "{e}");
        std::fs::write(&p, "P2: 1 2 x 4 5 6 7 8 9 10 11 12\n").unwrap();
        assert!(read_calib(&p).unwrap_err().to_string().contains("\"x\""));
        // NaN and infinities parse as floats but are refused, naming file, line and token.
        for bad in ["NaN", "inf", "-inf", "nan"] {
            std::fs::write(&p, format!("P0: {row}\nP2: 7 0 8 0 0 {bad} 9 0 0 0 1 0\n")).unwrap();
            let e = read_calib(&p).unwrap_err().to_string();
            assert!(e.contains("calib.txt") && e.contains("line 2") && e.contains("not a finite number") && e.contains(bad), "{e}");
        }
        // A zero or negative focal length is no camera.
        for (row, what) in [("0 0 8 0 0 7 9 0 0 0 1 0", "fx = 0"), ("7 0 8 0 0 -7 9 0 0 0 1 0", "fy = -7")] {
            std::fs::write(&p, format!("P2: {row}\n")).unwrap();
            let e = read_calib(&p).unwrap().checked_projection("P2", &p).unwrap_err().to_string();
            assert!(e.contains("calib.txt") && e.contains(what), "{e}");
        }
        std::fs::write(&p, "K: 1 2 3\n").unwrap();
        assert!(read_calib(&p).unwrap().checked_projection("P2", &p).unwrap_err().to_string().contains("no P2:/P0: line"));
    }

    #[test]
    fn poses_and_times_refuse_non_finite_numbers() {
        let dir = tempfile::tempdir().unwrap();
        let poses = dir.path().join("00.txt");
        std::fs::write(&poses, "1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 NaN 0 1 0 0 0 0 1 0\n").unwrap();
        let e = read_poses(&poses).unwrap_err().to_string();
        assert!(e.contains("00.txt") && e.contains("line 2") && e.contains("NaN"), "{e}");
        let times = dir.path().join("times.txt");
        std::fs::write(&times, "0.0\ninf\n").unwrap();
        let e = read_times(&times).unwrap_err().to_string();
        assert!(e.contains("times.txt") && e.contains("line 2") && e.contains("not a finite number"), "{e}");
        std::fs::write(&times, "0.0\n0.1\n").unwrap();
        assert_eq!(read_times(&times).unwrap(), vec![0.0, 0.1]);
    }

    /// Found by the `text_readers` fuzz target: a `times.txt` whose
    /// timestamps repeat or go back was read, and `dpvo run --format tum`
    /// wrote a file that `dpvo eval` refuses.
    #[test]
    fn times_must_increase() {
        let p = Path::new("times.txt");
        for (text, line) in [("0.0\n0.1\n0.1\n", 3), ("1.0\n\n0.5\n", 3)] {
            let e = parse_times(p, text).unwrap_err().to_string();
            assert!(e.contains("times.txt") && e.contains(&format!("line {line}")) && e.contains("does not increase"), "{e}");
        }
        assert_eq!(parse_times(p, "0\n0.1\n\n0.2\n").unwrap(), vec![0.0, 0.1, 0.2]);
    }

    /// A pose line whose rotation block is no rotation gave a pose of NaN (all
    /// zeros) or was silently turned into another rotation (a reflection, a
    /// scaled block); each is refused, naming the line. KITTI's own 6-digit
    /// ground truth passes.
    #[test]
    fn pose_rotation_blocks_must_be_rotations() {
        let p = Path::new("00.txt");
        let good = "1 0 0 0 0 1 0 0 0 0 1 0\n";
        for bad in ["0 0 0 0 0 0 0 0 0 0 0 0", "1 0 0 0 0 1 0 0 0 0 -1 0", "2 0 0 0 0 2 0 0 0 0 2 0", "1 1 0 0 0 1 0 0 0 0 1 0"] {
            let e = parse_poses(p, &format!("{good}{bad}\n")).unwrap_err().to_string();
            assert!(e.contains("00.txt") && e.contains("line 2") && e.contains("not a rotation"), "{bad}: {e}");
        }
        let kitti = "1.000000e+00 9.043680e-12 2.326809e-11 5.551115e-17 9.043683e-12 1.000000e+00 2.392370e-10 3.330669e-16 2.326810e-11 2.392370e-10 9.999999e-01 -4.440892e-16\n\
                     9.999978e-01 5.272628e-04 -2.066935e-03 -4.690294e-02 -5.296506e-04 9.999992e-01 -1.154865e-03 -2.839928e-02 2.066324e-03 1.155958e-03 9.999971e-01 8.586941e-01\n";
        let poses = parse_poses(p, kitti).unwrap();
        assert_eq!(poses.len(), 2);
        assert!((poses[1].translation.vector.z - 0.8586941).abs() < 1e-12);
    }

    #[test]
    fn depth_png_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d.png");
        let depth = [0.0f32, 1.0, 12.3456, 300.0, 255.99];
        std::fs::write(&p, encode_depth_png(5, 1, &depth).unwrap()).unwrap();
        let d = read_depth_png(&p).unwrap();
        assert_eq!(d.data[0], 0.0);
        assert_eq!(d.data[1], 1.0);
        assert!((d.data[2] - 12.3456).abs() <= 1.0 / 512.0);
        assert_eq!(d.data[3], 0.0, "beyond 256 m is no value");
        assert!((d.data[4] - 255.99).abs() < 0.01);
        let r = d.resize_nearest(10, 2);
        assert_eq!((r.at(2, 0), r.at(3, 1)), (1.0, 1.0));
    }
}
