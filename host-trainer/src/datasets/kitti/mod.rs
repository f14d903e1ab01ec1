//! The KITTI-layout dataset reader used by training, `check` and `run`.
//!
//! Layout: `ROOT/sequences/NN/image_2/*.png` (colour) or `image_0/*.png` (grayscale,
//! replicated to 3 channels), `ROOT/sequences/NN/calib.txt` (`P2:`/`P0:` lines, or
//! bare 12-number lines whose first is the camera), optional `times.txt`, optional
//! ground truth `ROOT/poses/NN.txt` (camera-to-world) and
//! `ROOT/sequences/NN/depth/*.png` (16-bit, metres × 256, same file names as the
//! images). Frames are resampled to the network resolution (area averaging when
//! shrinking, bilinear when enlarging, see [`super::resample`]) and the intrinsics
//! scaled to match: `fx' = fx·W'/W`, `cx' = (cx + 0.5)·W'/W − 0.5` (same in y).
//!
//! All images are checked at [`Sequence::open`] (headers only): every problem is
//! reported with the path it is about, as a [`DataError`].

pub mod format;

use std::path::{Path, PathBuf};

use super::camera::{IndexIntrinsics, Pose};
use super::resample::resize_rgb8;
use format::{read_calib, read_depth_png, read_poses, read_times, DataError, DepthMap};

/// One sequence of a KITTI-layout dataset, read at a fixed network resolution.
#[derive(Debug, Clone)]
pub struct Sequence {
    dir: PathBuf,
    images: Vec<PathBuf>,
    native: (u32, u32),
    size: (u32, u32),
    native_k: IndexIntrinsics,
    k: IndexIntrinsics,
    poses: Option<Vec<Pose>>,
    times: Option<Vec<f64>>,
    depth_dir: Option<PathBuf>,
    grayscale: bool,
}

fn image_size(path: &Path) -> Result<(u32, u32), DataError> {
    let err = |source| DataError::Image { path: path.to_path_buf(), source };
    image::ImageReader::open(path)
        .map_err(|e| err(image::ImageError::IoError(e)))?
        .with_guessed_format()
        .map_err(|e| err(image::ImageError::IoError(e)))?
        .into_dimensions()
        .map_err(err)
}

impl Sequence {
    /// Opens sequence `sequence` (e.g. `"00"`) under dataset root `root`, to be read at
    /// `size = (width, height)` pixels.
    pub fn open(root: &Path, sequence: &str, size: (u32, u32)) -> Result<Sequence, DataError> {
        let dir = root.join("sequences").join(sequence);
        if !dir.is_dir() {
            return Err(DataError::MissingDir { path: dir, what: "the sequence: expected ROOT/sequences/NN" });
        }
        if size.0 == 0 || size.1 == 0 {
            return Err(DataError::BadSize { path: dir, w: size.0, h: size.1 });
        }
        let (image_dir, grayscale) = if dir.join("image_2").is_dir() {
            (dir.join("image_2"), false)
        } else if dir.join("image_0").is_dir() {
            (dir.join("image_0"), true)
        } else {
            return Err(DataError::MissingDir { path: dir.join("image_2"), what: "the frames: expected image_2/ or image_0/" });
        };
        let entries = std::fs::read_dir(&image_dir).map_err(|source| DataError::Io { path: image_dir.clone(), source })?;
        let mut images: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("png")))
            .collect();
        images.sort();
        if images.is_empty() {
            return Err(DataError::NoImages { path: image_dir });
        }
        let native = image_size(&images[0])?;
        for p in &images[1..] {
            let s = image_size(p)?;
            if s != native {
                return Err(DataError::MixedSizes {
                    path: p.clone(),
                    found_w: s.0,
                    found_h: s.1,
                    first: images[0].file_name().unwrap_or_default().to_string_lossy().into_owned(),
                    w: native.0,
                    h: native.1,
                });
            }
        }
        let calib_path = dir.join("calib.txt");
        let calib = read_calib(&calib_path)?;
        let p = calib.checked_projection(if grayscale { "P0" } else { "P2" }, &calib_path)?;
        let native_k = IndexIntrinsics::from_projection(&p, native.0, native.1);
        let frames = images.len();
        let pose_path = root.join("poses").join(format!("{sequence}.txt"));
        let poses = if pose_path.is_file() {
            let poses = read_poses(&pose_path)?;
            if poses.len() != frames {
                return Err(DataError::CountMismatch { path: pose_path, what: "poses", entries: poses.len(), frames });
            }
            Some(poses)
        } else {
            None
        };
        let times_path = dir.join("times.txt");
        let times = if times_path.is_file() {
            let t = read_times(&times_path)?;
            if t.len() != frames {
                return Err(DataError::CountMismatch { path: times_path, what: "timestamps", entries: t.len(), frames });
            }
            Some(t)
        } else {
            None
        };
        let depth_dir = Some(dir.join("depth")).filter(|d| d.is_dir());
        Ok(Sequence { dir, images, native, size, native_k, k: native_k.scaled_to(size.0, size.1), poses, times, depth_dir, grayscale })
    }

    /// [`open`](Self::open), refusing a sequence without `depth/` ground truth.
    pub fn open_with_depth(root: &Path, sequence: &str, size: (u32, u32)) -> Result<Sequence, DataError> {
        let seq = Sequence::open(root, sequence, size)?;
        if seq.depth_dir.is_none() {
            return Err(DataError::MissingDir {
                path: seq.dir.join("depth"),
                what: "the ground-truth depth: expected depth/ beside the frames",
            });
        }
        Ok(seq)
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.images.len()
    }

    /// Whether the sequence has no frames (never true for an opened sequence).
    pub fn is_empty(&self) -> bool {
        self.images.is_empty()
    }

    /// The sequence directory `ROOT/sequences/NN`.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Path of frame `i`'s image file.
    pub fn image_path(&self, i: usize) -> &Path {
        &self.images[i]
    }

    /// Network resolution `(width, height)`.
    pub fn size(&self) -> (u32, u32) {
        self.size
    }

    /// Resolution of the files `(width, height)`.
    pub fn native_size(&self) -> (u32, u32) {
        self.native
    }

    /// Whether frames come from `image_0` (grayscale).
    pub fn is_grayscale(&self) -> bool {
        self.grayscale
    }

    /// Intrinsics at the network resolution.
    pub fn intrinsics(&self) -> IndexIntrinsics {
        self.k
    }

    /// Intrinsics of the files.
    pub fn native_intrinsics(&self) -> IndexIntrinsics {
        self.native_k
    }

    fn check_index(&self, i: usize) -> Result<(), DataError> {
        if i < self.len() {
            Ok(())
        } else {
            Err(DataError::FrameIndex { path: self.dir.clone(), index: i, len: self.len() })
        }
    }

    /// Frame `i` as 8-bit RGB, HWC, at the network resolution (`3·W'·H'` bytes).
    pub fn frame_rgb8(&self, i: usize) -> Result<Vec<u8>, DataError> {
        self.check_index(i)?;
        let path = &self.images[i];
        let img = image::open(path).map_err(|source| DataError::Image { path: path.clone(), source })?.to_rgb8();
        if img.dimensions() != self.native {
            return Err(DataError::MixedSizes {
                path: path.clone(),
                found_w: img.width(),
                found_h: img.height(),
                first: self.images[0].file_name().unwrap_or_default().to_string_lossy().into_owned(),
                w: self.native.0,
                h: self.native.1,
            });
        }
        let (w, h) = self.native;
        Ok(resize_rgb8(img.as_raw(), w as usize, h as usize, self.size.0 as usize, self.size.1 as usize))
    }

    /// Frame `i` as `f32` CHW in `[0, 1]` at the network resolution: exactly
    /// [`frame_rgb8`](Self::frame_rgb8)` / 255`, so training and the edge runtime see
    /// the same numbers.
    pub fn frame_chw(&self, i: usize) -> Result<Vec<f32>, DataError> {
        let hwc = self.frame_rgb8(i)?;
        let n = (self.size.0 * self.size.1) as usize;
        let mut chw = vec![0f32; 3 * n];
        for (p, px) in hwc.chunks_exact(3).enumerate() {
            for c in 0..3 {
                chw[c * n + p] = px[c] as f32 / 255.0;
            }
        }
        Ok(chw)
    }

    /// Ground-truth camera-to-world pose of frame `i`, when `poses/NN.txt` exists.
    pub fn gt_pose(&self, i: usize) -> Option<Pose> {
        self.poses.as_ref().and_then(|p| p.get(i).copied())
    }

    /// All ground-truth poses, when present.
    pub fn gt_poses(&self) -> Option<&[Pose]> {
        self.poses.as_deref()
    }

    /// Timestamps (seconds), when `times.txt` exists.
    pub fn timestamps(&self) -> Option<&[f64]> {
        self.times.as_deref()
    }

    /// Whether a `depth/` directory exists.
    pub fn has_depth(&self) -> bool {
        self.depth_dir.is_some()
    }

    /// Ground-truth depth of frame `i` at the files' resolution (metres, 0 = none), when
    /// `depth/<image name>` exists. Use [`DepthMap::resize_nearest`] for the network
    /// resolution.
    pub fn gt_depth(&self, i: usize) -> Result<Option<DepthMap>, DataError> {
        self.check_index(i)?;
        let Some(dir) = &self.depth_dir else {
            return Ok(None);
        };
        let path = dir.join(self.images[i].file_name().unwrap_or_default());
        if !path.is_file() {
            return Ok(None);
        }
        let d = read_depth_png(&path)?;
        if (d.width, d.height) != self.native {
            return Err(DataError::DepthFormat {
                path,
                what: format!("{}x{} but the images are {}x{}", d.width, d.height, self.native.0, self.native.1),
            });
        }
        Ok(Some(d))
    }

    /// Training snippets `[i − stride, i, i + stride]` (target in the middle) for every
    /// `i` with both neighbours inside the sequence; empty when `stride` is 0 or the
    /// sequence is too short.
    pub fn snippets(&self, stride: usize) -> Vec<[usize; 3]> {
        if stride == 0 || self.len() <= 2 * stride {
            return Vec::new();
        }
        (stride..self.len() - stride).map(|i| [i - stride, i, i + stride]).collect()
    }
}
