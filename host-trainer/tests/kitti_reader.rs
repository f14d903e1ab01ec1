//! Tests of the KITTI-layout reader: on `dpvo synth` output and on
//! real KITTI frames (`../shared/data/kitti-gray-sample`), and its errors,
//! which name the path and the problem.

mod synth_files;

use std::path::{Path, PathBuf};

use dpvo_trainer::datasets::camera::IndexIntrinsics;
use dpvo_trainer::datasets::{DataError, Sequence};
use image::ExtendedColorType;
use nalgebra::Vector3;
use synth_files::{dpvo_synth, read_depth, read_poses, read_rgb};

/// The real KITTI frames shipped with the workspace (`/work/shared/data/...` when the
/// repository is `/work/main`).
const KITTI_GRAY_SAMPLE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/data/kitti-gray-sample");

/// Writes an 8-bit RGB PNG of `w × h` (a gradient, so it is not constant).
fn write_rgb_png(path: &Path, w: u32, h: u32) {
    let px: Vec<u8> = (0..w * h * 3).map(|i| (i * 7 % 251) as u8).collect();
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    image::save_buffer(path, &px, w, h, ExtendedColorType::Rgb8).unwrap();
}

const CALIB_OK: &str = "P2: 50 0 15.5 0 0 50 7.5 0 0 0 1 0\n";
const POSE_LINE: &str = "1 0 0 0 0 1 0 0 0 0 1 0\n";

/// A valid 3-frame 32×16 sequence `root/sequences/00` with calib, poses and times.
fn small_sequence(root: &Path) -> PathBuf {
    let dir = root.join("sequences").join("00");
    for i in 0..3 {
        write_rgb_png(&dir.join("image_2").join(format!("{i:06}.png")), 32, 16);
    }
    std::fs::write(dir.join("calib.txt"), CALIB_OK).unwrap();
    std::fs::write(dir.join("times.txt"), "0\n0.1\n0.2\n").unwrap();
    std::fs::create_dir_all(root.join("poses")).unwrap();
    std::fs::write(root.join("poses").join("00.txt"), POSE_LINE.repeat(3)).unwrap();
    dir
}

/// Opens `root/sequences/00` at 16×8, expecting an error; returns it with its message.
fn open_err(root: &Path) -> (DataError, String) {
    let e = Sequence::open(root, "00", (16, 8)).expect_err("the sequence should not open");
    let msg = e.to_string();
    eprintln!("error: {msg}");
    (e, msg)
}

/// Asserts that `msg` starts with `path` (DataError's "PATH: problem" form) and names
/// the problem `what`.
fn assert_names(msg: &str, path: &Path, what: &str) {
    let p = path.display().to_string();
    assert!(msg.starts_with(&p), "message should start with the path {p}: {msg}");
    assert!(msg.contains(what), "message should say {what:?}: {msg}");
}

// ---------------------------------------------------------------------------
// 1. The reader on synthetic output and on real KITTI frames
// ---------------------------------------------------------------------------

/// The reader on `dpvo synth` output (192×64, sequence 04): frame count; native size
/// and colour; frames at the native size are the PNG bytes exactly and at 96×32 the
/// 2×2 area means (within rounding); intrinsics from `P2:` equal the generator's
/// KITTI-like camera and scale to 96×32 and 128×48 by `fx·W'/W`,
/// `cx' = (cx + 0.5)·W'/W − 0.5`; ground-truth poses (count, first = identity, the
/// file's values), timestamps at 10 Hz, depth maps; snippets `[i−s, i, i+s]` for
/// strides 1, 2, 5 and none for 0 or too long a stride.
#[test]
fn reader_on_synthetic_output() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path();
    let n = 12;
    dpvo_synth(root, &["--scene", "urban", "--frames", "12", "--seed", "5", "--size", "192x64", "--sequence", "04"], &[]);
    let native = Sequence::open(root, "04", (192, 64)).unwrap();
    let half = Sequence::open(root, "04", (96, 32)).unwrap();
    assert_eq!((half.len(), half.native_size(), half.size()), (n, (192, 64), (96, 32)));
    assert!(!half.is_grayscale() && !half.is_empty());
    assert_eq!(half.dir(), root.join("sequences").join("04"));

    // Frames.
    for i in [0, 7, 11] {
        let (w, h, png) = read_rgb(native.image_path(i));
        assert_eq!((w, h), (192, 64));
        assert_eq!(native.frame_rgb8(i).unwrap(), png, "frame {i} at native size is the file");
        let small = half.frame_rgb8(i).unwrap();
        assert_eq!(small.len(), 3 * 96 * 32);
        for v in 0..32 {
            for u in 0..96 {
                for c in 0..3 {
                    let at = |x: usize, y: usize| png[(y * 192 + x) * 3 + c] as f64;
                    let mean = (at(2 * u, 2 * v) + at(2 * u + 1, 2 * v) + at(2 * u, 2 * v + 1) + at(2 * u + 1, 2 * v + 1)) / 4.0;
                    let got = small[(v * 96 + u) * 3 + c] as f64;
                    assert!((got - mean).abs() <= 0.5 + 1e-3, "frame {i} ({u},{v},{c}): {got} vs 2x2 mean {mean}");
                }
            }
        }
        let chw = half.frame_chw(i).unwrap();
        assert_eq!(chw.len(), 3 * 96 * 32);
        assert_eq!(chw[96 * 32 + 5], small[5 * 3 + 1] as f32 / 255.0, "CHW = HWC / 255");
    }
    assert!(half.frame_rgb8(n).is_err(), "frame past the end");

    // Intrinsics.
    let k = IndexIntrinsics::kitti_like(192, 64);
    let close = |a: IndexIntrinsics, b: IndexIntrinsics| {
        assert_eq!((a.width, a.height), (b.width, b.height));
        for (x, y) in [(a.fx, b.fx), (a.fy, b.fy), (a.cx, b.cx), (a.cy, b.cy)] {
            assert!((x - y).abs() < 1e-6, "{a:?} vs {b:?}");
        }
    };
    close(native.intrinsics(), k);
    close(half.native_intrinsics(), k);
    close(half.intrinsics(), k.scaled_to(96, 32));
    let hk = half.intrinsics();
    assert!((hk.fx - k.fx / 2.0).abs() < 1e-6 && (hk.cx - 47.5).abs() < 1e-6 && (hk.cy - 15.5).abs() < 1e-6, "{hk:?}");
    let odd = Sequence::open(root, "04", (128, 48)).unwrap().intrinsics();
    assert!((odd.fx - k.fx * 128.0 / 192.0).abs() < 1e-6 && (odd.fy - k.fy * 48.0 / 64.0).abs() < 1e-6);
    assert!((odd.cx - ((k.cx + 0.5) * 128.0 / 192.0 - 0.5)).abs() < 1e-6);
    assert!((odd.cy - ((k.cy + 0.5) * 48.0 / 64.0 - 0.5)).abs() < 1e-6);

    // Ground truth.
    let poses = half.gt_poses().expect("poses/04.txt");
    assert_eq!(poses.len(), n);
    assert!((poses[0].to_homogeneous() - nalgebra::Matrix4::identity()).abs().max() < 1e-9);
    let file = read_poses(&root.join("poses").join("04.txt"));
    for (i, (r, t)) in file.iter().enumerate() {
        let p = half.gt_pose(i).unwrap();
        assert!((p.translation.vector - t).abs().max() < 1e-9, "pose {i}");
        assert!((p.rotation.to_rotation_matrix().matrix() - r).abs().max() < 1e-6, "pose {i}");
    }
    assert!(poses[n - 1].translation.vector.norm() > 1.0, "the camera moves");
    assert!(half.gt_pose(n).is_none());
    let times = half.timestamps().expect("times.txt");
    assert_eq!(times.len(), n);
    assert!(times.iter().enumerate().all(|(i, &t)| (t - i as f64 / 10.0).abs() < 1e-9), "{times:?}");
    assert!(half.has_depth());
    let d = half.gt_depth(3).unwrap().expect("depth/000003.png");
    let (_, _, file_d) = read_depth(&root.join("sequences/04/depth/000003.png"));
    assert_eq!((d.width, d.height), (192, 64));
    assert!(d.data.iter().zip(&file_d).all(|(&a, &b)| a as f64 == b));
    let dn = d.resize_nearest(96, 32);
    assert_eq!(dn.at(10, 20), d.at(21, 41), "nearest: the source pixel under the centre");

    // Snippets.
    assert_eq!(half.snippets(1).len(), n - 2);
    assert_eq!(half.snippets(1)[0], [0, 1, 2]);
    assert_eq!(*half.snippets(1).last().unwrap(), [n - 3, n - 2, n - 1]);
    let s2 = half.snippets(2);
    assert_eq!((s2.len(), s2[0], s2[s2.len() - 1]), (n - 4, [0, 2, 4], [7, 9, 11]));
    assert_eq!(half.snippets(5), vec![[0, 5, 10], [1, 6, 11]]);
    assert!(half.snippets(6).is_empty() && half.snippets(0).is_empty());
}

/// The reader on real KITTI frames: `../shared/data/kitti-gray-sample` (51 gray
/// 1241×376 frames, a calib.txt of bare 12-number lines, poses) arranged as
/// `DIR/sequences/07/image_0/%06d.png`, `calib.txt`, `DIR/poses/07.txt`. Checks:
/// grayscale detected and replicated to 3 equal channels (bytes exact at native
/// size), resized to 416×128 by area averaging (mean brightness kept), intrinsics
/// from the first bare line (the P0 camera) and scaled, 51 poses with the file's
/// values, no timestamps or depth (absent, not an error), snippets with stride.
#[test]
fn reader_on_kitti_gray_sample() {
    let src = Path::new(KITTI_GRAY_SAMPLE);
    assert!(
        src.join("image_l").is_dir(),
        "{}: the shared KITTI sample is missing (expected /work/shared/data/kitti-gray-sample next to the repository)",
        src.display()
    );
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path();
    let seq = root.join("sequences").join("07");
    let image_dir = seq.join("image_0");
    std::fs::create_dir_all(&image_dir).unwrap();
    let mut names: Vec<_> = std::fs::read_dir(src.join("image_l")).unwrap().map(|e| e.unwrap().file_name()).collect();
    names.sort();
    assert_eq!(names.len(), 51);
    for name in &names {
        std::fs::copy(src.join("image_l").join(name), image_dir.join(name)).unwrap();
    }
    std::fs::copy(src.join("calib.txt"), seq.join("calib.txt")).unwrap();
    std::fs::create_dir_all(root.join("poses")).unwrap();
    std::fs::copy(src.join("poses.txt"), root.join("poses").join("07.txt")).unwrap();

    let s = Sequence::open(root, "07", (416, 128)).unwrap();
    assert_eq!((s.len(), s.native_size(), s.size()), (51, (1241, 376), (416, 128)));
    assert!(s.is_grayscale());

    // Intrinsics: first bare line (P0) of the KITTI calib, scaled.
    let nk = s.native_intrinsics();
    assert_eq!((nk.fx, nk.fy, nk.cx, nk.cy), (718.856, 718.856, 607.1928, 185.2157));
    let k = s.intrinsics();
    assert_eq!((k.width, k.height), (416, 128));
    assert!((k.fx - 718.856 * 416.0 / 1241.0).abs() < 1e-9);
    assert!((k.fy - 718.856 * 128.0 / 376.0).abs() < 1e-9);
    assert!((k.cx - ((607.1928 + 0.5) * 416.0 / 1241.0 - 0.5)).abs() < 1e-9);
    assert!((k.cy - ((185.2157 + 0.5) * 128.0 / 376.0 - 0.5)).abs() < 1e-9);

    // Gray → 3 channels; exact at native size.
    let gray = image::open(image_dir.join("000010.png")).unwrap();
    assert_eq!(gray.color(), image::ColorType::L8, "the sample is 8-bit gray");
    let gray = gray.into_luma8().into_raw();
    let full = Sequence::open(root, "07", (1241, 376)).unwrap().frame_rgb8(10).unwrap();
    assert_eq!(full.len(), 3 * gray.len());
    assert!(full.chunks_exact(3).zip(&gray).all(|(px, &g)| px == [g, g, g]), "gray replicated to RGB");
    let small = s.frame_rgb8(10).unwrap();
    assert_eq!(small.len(), 3 * 416 * 128);
    assert!(small.chunks_exact(3).all(|px| px[0] == px[1] && px[1] == px[2]));
    let mean = |v: &[u8]| v.iter().map(|&x| x as f64).sum::<f64>() / v.len() as f64;
    let (m_full, m_small) = (mean(&gray), mean(&small));
    assert!((m_full - m_small).abs() < 0.5, "area averaging keeps the mean: {m_full} vs {m_small}");
    assert!(small.iter().any(|&x| x != small[0]), "not a flat image");

    // Ground truth.
    let poses = s.gt_poses().expect("poses/07.txt");
    assert_eq!(poses.len(), 51);
    assert!((poses[0].to_homogeneous() - nalgebra::Matrix4::identity()).abs().max() < 1e-6);
    let t1 = poses[1].translation.vector;
    assert!((t1 - Vector3::new(5.154656e-2, -2.424883e-2, 1.000725)).abs().max() < 1e-9, "{t1}");
    assert!(s.timestamps().is_none() && !s.has_depth());
    assert!(s.gt_depth(0).unwrap().is_none());
    assert_eq!(s.snippets(3).len(), 45);
    assert_eq!(s.snippets(3)[0], [0, 3, 6]);
}

// ---------------------------------------------------------------------------
// 2. Reader errors name the path and the problem
// ---------------------------------------------------------------------------

/// A missing sequence directory, and a sequence directory without `image_2/` or
/// `image_0/`: the message starts with the missing directory and says
/// "missing directory". (A valid small sequence opens, as the control.)
#[test]
fn reader_error_missing_directory() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path();
    let e = Sequence::open(root, "05", (16, 8)).unwrap_err();
    assert!(matches!(e, DataError::MissingDir { .. }), "{e:?}");
    assert_names(&e.to_string(), &root.join("sequences").join("05"), "missing directory");

    let dir = small_sequence(root);
    Sequence::open(root, "00", (16, 8)).expect("the control sequence opens");
    std::fs::rename(dir.join("image_2"), dir.join("frames")).unwrap();
    let (e, msg) = open_err(root);
    assert!(matches!(e, DataError::MissingDir { .. }), "{e:?}");
    assert_names(&msg, &dir.join("image_2"), "missing directory");
    assert!(msg.contains("image_0"), "{msg}");

    // An image directory with no PNG in it.
    std::fs::create_dir_all(dir.join("image_2")).unwrap();
    let (e, msg) = open_err(root);
    assert!(matches!(e, DataError::NoImages { .. }), "{e:?}");
    assert_names(&msg, &dir.join("image_2"), "no PNG images");
}

/// An unreadable image: a `.png` that is not a PNG fails at open (headers are
/// checked there), and a truncated PNG whose header is intact fails when the frame
/// is read; both messages start with the image's path and say "unreadable image".
#[test]
fn reader_error_unreadable_image() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path();
    let dir = small_sequence(root);
    let bad = dir.join("image_2").join("000001.png");
    std::fs::write(&bad, b"this is not a PNG").unwrap();
    let (e, msg) = open_err(root);
    assert!(matches!(e, DataError::Image { .. }), "{e:?}");
    assert_names(&msg, &bad, "unreadable image");

    write_rgb_png(&bad, 32, 16);
    let bytes = std::fs::read(&bad).unwrap();
    std::fs::write(&bad, &bytes[..bytes.len() / 2]).unwrap();
    let s = Sequence::open(root, "00", (16, 8)).expect("the header alone is intact");
    s.frame_rgb8(0).expect("frame 0 is fine");
    let e = s.frame_rgb8(1).unwrap_err();
    let msg = e.to_string();
    eprintln!("error: {msg}");
    assert!(matches!(e, DataError::Image { .. }), "{e:?}");
    assert_names(&msg, &bad, "unreadable image");
}

/// Mixed image sizes: the message starts with the odd image's path, gives both
/// sizes and the first image's name, and says "mixed image sizes".
#[test]
fn reader_error_mixed_image_sizes() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path();
    let dir = small_sequence(root);
    let odd = dir.join("image_2").join("000002.png");
    write_rgb_png(&odd, 30, 16);
    let (e, msg) = open_err(root);
    assert!(matches!(e, DataError::MixedSizes { .. }), "{e:?}");
    assert_names(&msg, &odd, "mixed image sizes");
    assert!(msg.contains("30x16") && msg.contains("32x16") && msg.contains("000000.png"), "{msg}");
}

/// Calibration problems: a `P2:` line (or a bare line) with the wrong count names
/// calib.txt, the line number and the count found; a non-number names the token; a
/// file without any projection and a missing calib.txt name the file too.
#[test]
fn reader_error_calib() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path();
    let dir = small_sequence(root);
    let calib = dir.join("calib.txt");

    std::fs::write(&calib, "P0: 1 0 0 0 0 1 0 0 0 0 1 0\nP2: 50 0 15.5 0 0 50 7.5 0 0 0 1\n").unwrap();
    let (e, msg) = open_err(root);
    assert!(matches!(e, DataError::WrongCount { line: 2, count: 11, .. }), "{e:?}");
    assert_names(&msg, &calib, "line 2: expected 12 numbers, found 11");

    std::fs::write(&calib, "50 0 15.5 0 0 50 7.5 0 0 0 1 0 9\n").unwrap();
    let (e, msg) = open_err(root);
    assert!(matches!(e, DataError::WrongCount { line: 1, count: 13, .. }), "{e:?}");
    assert_names(&msg, &calib, "expected 12 numbers, found 13");

    std::fs::write(&calib, "P2: 50 0 15.5 0 0 fifty 7.5 0 0 0 1 0\n").unwrap();
    let (e, msg) = open_err(root);
    assert!(matches!(e, DataError::NotANumber { .. }), "{e:?}");
    assert_names(&msg, &calib, "not a number: \"fifty\"");

    std::fs::write(&calib, "K_02: 1 2 3\n").unwrap();
    let (e, msg) = open_err(root);
    assert!(matches!(e, DataError::NoProjection { .. }), "{e:?}");
    assert_names(&msg, &calib, "no P2:/P0: line");

    std::fs::remove_file(&calib).unwrap();
    let (e, msg) = open_err(root);
    assert!(matches!(e, DataError::Io { .. }), "{e:?}");
    assert_names(&msg, &calib, "cannot read");
}

/// Ground truth that does not match the frames: a pose file with fewer (or more)
/// lines than images names the pose file and both counts; a pose line with the wrong
/// count names the file and the line; a times.txt with the wrong count likewise.
#[test]
fn reader_error_pose_count() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path();
    let dir = small_sequence(root);
    let poses = root.join("poses").join("00.txt");

    std::fs::write(&poses, POSE_LINE.repeat(2)).unwrap();
    let (e, msg) = open_err(root);
    assert!(matches!(e, DataError::CountMismatch { entries: 2, frames: 3, .. }), "{e:?}");
    assert_names(&msg, &poses, "2 poses for 3 frames");

    std::fs::write(&poses, POSE_LINE.repeat(4)).unwrap();
    let (_, msg) = open_err(root);
    assert_names(&msg, &poses, "4 poses for 3 frames");

    std::fs::write(&poses, format!("{POSE_LINE}{POSE_LINE}1 0 0 0 0 1 0 0 0 0 1\n")).unwrap();
    let (e, msg) = open_err(root);
    assert!(matches!(e, DataError::WrongCount { line: 3, count: 11, .. }), "{e:?}");
    assert_names(&msg, &poses, "line 3: expected 12 numbers, found 11");

    std::fs::write(&poses, POSE_LINE.repeat(3)).unwrap();
    let times = dir.join("times.txt");
    std::fs::write(&times, "0\n0.1\n").unwrap();
    let (e, msg) = open_err(root);
    assert!(matches!(e, DataError::CountMismatch { .. }), "{e:?}");
    assert_names(&msg, &times, "2 timestamps for 3 frames");
}

/// `open_with_depth` refuses a sequence without `depth/`, naming the
/// directory it looked for, and opens the same sequence once it is there.
#[test]
fn open_with_depth_requires_ground_truth_depth() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = small_sequence(tmp.path());
    let e = Sequence::open_with_depth(tmp.path(), "00", (16, 8)).unwrap_err();
    assert!(matches!(e, DataError::MissingDir { .. }), "{e:?}");
    assert_names(&e.to_string(), &dir.join("depth"), "ground-truth depth");
    std::fs::create_dir_all(dir.join("depth")).unwrap();
    assert!(Sequence::open_with_depth(tmp.path(), "00", (16, 8)).unwrap().has_depth());
}
