//! Issue 3's tests of the synthetic data and the KITTI-layout reader:
//! determinism of `dpvo synth`, geometric self-consistency of its ground truth (the
//! assumption the photometric loss rests on), the reader on synthetic output and on
//! real KITTI frames (`../shared/data/kitti-gray-sample`), and the reader's errors.
//!
//! Everything runs at small sizes (96×32, 192×64; 416×128 for one check) and a
//! handful of frames (the whole file takes a few seconds). The warp tests read the files `dpvo synth` wrote with its own small parsers (not the
//! crate's reader), so they check the files themselves, conventions included.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use dpvo_trainer::data::camera::Intrinsics;
use dpvo_trainer::data::{DataError, Sequence};
use image::ExtendedColorType;
use nalgebra::{Matrix3, Vector3};

/// The real KITTI frames shipped with the workspace (`/work/shared/data/...` when the
/// repository is `/work/main`).
const KITTI_GRAY_SAMPLE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/data/kitti-gray-sample");

// ---------------------------------------------------------------------------
// Helpers
// ---------------------------------------------------------------------------

/// Runs `dpvo synth ARGS --out OUT` (with extra environment `env`) and asserts success.
fn dpvo_synth(out: &Path, args: &[&str], env: &[(&str, &str)]) {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_dpvo"));
    cmd.arg("synth").args(args).arg("--out").arg(out);
    for (k, v) in env {
        cmd.env(k, v);
    }
    let o = cmd.output().expect("running dpvo synth");
    assert!(o.status.success(), "dpvo synth {args:?} failed ({}):\n{}", o.status, String::from_utf8_lossy(&o.stderr));
}

/// Every file under `root`, by path relative to `root`, with its bytes.
fn tree(root: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(root: &Path, dir: &Path, out: &mut BTreeMap<PathBuf, Vec<u8>>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                out.insert(p.strip_prefix(root).unwrap().to_path_buf(), std::fs::read(&p).unwrap());
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(root, root, &mut out);
    out
}

/// An 8-bit RGB PNG: `(width, height, HWC bytes)`.
fn read_rgb(path: &Path) -> (usize, usize, Vec<u8>) {
    let img = image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let img = match img {
        image::DynamicImage::ImageRgb8(b) => b,
        other => panic!("{}: expected 8-bit RGB, found {:?}", path.display(), other.color()),
    };
    (img.width() as usize, img.height() as usize, img.into_raw())
}

/// A 16-bit depth PNG in metres (code / 256, 0 = none).
fn read_depth(path: &Path) -> (usize, usize, Vec<f64>) {
    match image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())) {
        image::DynamicImage::ImageLuma16(b) => {
            (b.width() as usize, b.height() as usize, b.as_raw().iter().map(|&c| c as f64 / 256.0).collect())
        }
        other => panic!("{}: expected 16-bit gray, found {:?}", path.display(), other.color()),
    }
}

fn numbers(line: &str) -> Vec<f64> {
    line.split_whitespace().map(|t| t.parse().unwrap()).collect()
}

/// The `P2:` line of `calib.txt` as `(fx, fy, cx, cy)`, checking `P = K [I | 0]`.
fn read_p2(path: &Path) -> (f64, f64, f64, f64) {
    let text = std::fs::read_to_string(path).unwrap();
    let line = text.lines().find_map(|l| l.strip_prefix("P2:")).expect("a P2: line");
    let p = numbers(line);
    assert_eq!(p.len(), 12, "{line}");
    for i in [1, 3, 4, 7, 8, 9, 11] {
        assert_eq!(p[i], 0.0, "P2[{i}] of a monocular K [I | 0]");
    }
    assert_eq!(p[10], 1.0);
    (p[0], p[5], p[2], p[6])
}

/// `poses/NN.txt`: camera-to-world `(R, t)` per line.
fn read_poses(path: &Path) -> Vec<(Matrix3<f64>, Vector3<f64>)> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let v = numbers(l);
            assert_eq!(v.len(), 12, "{l}");
            let r = Matrix3::new(v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10]);
            (r, Vector3::new(v[3], v[7], v[11]))
        })
        .collect()
}

/// Bilinear sample of channel `c` of an HWC RGB image at index coordinates `(x, y)`
/// (pixel `u`'s centre is `x = u`); the caller keeps `(x, y)` inside
/// `[0, w−1] × [0, h−1]`.
fn bilinear(img: &[f64], w: usize, h: usize, x: f64, y: f64, c: usize) -> f64 {
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    let at = |u: usize, v: usize| img[(v * w + u) * 3 + c];
    (1.0 - fy) * ((1.0 - fx) * at(x0, y0) + fx * at(x1, y0)) + fy * ((1.0 - fx) * at(x0, y1) + fx * at(x1, y1))
}

/// 3×3 box filter of an HWC RGB image (the border averages what is inside): cuts
/// the sensor noise by ~3× so that systematic brightness changes show.
fn box3(img: &[f64], w: usize, h: usize) -> Vec<f64> {
    let mut out = vec![0.0; img.len()];
    for v in 0..h {
        for u in 0..w {
            for c in 0..3 {
                let (mut sum, mut n) = (0.0, 0.0);
                for y in v.saturating_sub(1)..(v + 2).min(h) {
                    for x in u.saturating_sub(1)..(u + 2).min(w) {
                        sum += img[(y * w + x) * 3 + c];
                        n += 1.0;
                    }
                }
                out[(v * w + u) * 3 + c] = sum / n;
            }
        }
    }
    out
}

/// A sequence as `dpvo synth` wrote it, read with this file's own parsers.
struct GroundTruth {
    w: usize,
    h: usize,
    /// `(fx, fy, cx, cy)` from `P2:`.
    k: (f64, f64, f64, f64),
    /// Camera-to-world `(R, t)`.
    poses: Vec<(Matrix3<f64>, Vector3<f64>)>,
    /// Frames, HWC, 8-bit levels as `f64`.
    frames: Vec<Vec<f64>>,
    /// Depth maps, metres (0: none).
    depths: Vec<Vec<f64>>,
}

fn read_ground_truth(root: &Path, seq: &str) -> GroundTruth {
    let dir = root.join("sequences").join(seq);
    let k = read_p2(&dir.join("calib.txt"));
    let poses = read_poses(&root.join("poses").join(format!("{seq}.txt")));
    let (mut w, mut h, mut frames, mut depths) = (0, 0, Vec::new(), Vec::new());
    for i in 0..poses.len() {
        let name = format!("{i:06}.png");
        let (fw, fh, rgb) = read_rgb(&dir.join("image_2").join(&name));
        let (dw, dh, z) = read_depth(&dir.join("depth").join(&name));
        assert_eq!((dw, dh), (fw, fh), "{name}: depth and image sizes");
        (w, h) = (fw, fh);
        frames.push(rgb.iter().map(|&b| b as f64).collect());
        depths.push(z);
    }
    assert!(poses.len() >= 2 && w > 0);
    GroundTruth { w, h, k, poses, frames, depths }
}

/// What [`warp_stats`] measured over all consecutive pairs of a sequence.
#[derive(Debug, Default)]
struct WarpStats {
    /// Mean |I_i − warp(I_{i+1})| over visible pixels (valid depth in frame i,
    /// projecting inside frame i+1) and channels, 8-bit levels.
    warped: f64,
    /// Mean |I_i − I_{i+1}| over the same pixels (no warp).
    unwarped: f64,
    /// Mean signed I_i − warp(I_{i+1}) (a brightness change of the same surface
    /// point: negative when it is brighter in the later frame).
    bias: f64,
    /// Mean level of I_i over the visible pixels.
    level: f64,
    /// Visible pixels / all pixels of the target frames.
    visible: f64,
    /// Fraction of visible pixels whose depth predicted in frame i+1 lies within ±2 %
    /// of the range of that frame's depth map at the four pixels around the projected
    /// point: a check of depth, poses and intrinsics that does not involve lighting
    /// (the rest are occlusions).
    depth_agree: f64,
    /// `warped` over the co-visible pixels only (depth agrees, and the four pixels do
    /// not straddle a depth discontinuity, max/min < 1.25).
    covis_warped: f64,
    /// `unwarped` over the same co-visible pixels.
    covis_unwarped: f64,
}

impl WarpStats {
    fn ratio(&self) -> f64 {
        self.warped / self.unwarped
    }
    fn covis_ratio(&self) -> f64 {
        self.covis_warped / self.covis_unwarped
    }
}

/// Warps frame i+1 into frame i for every consecutive pair of `gt` with frame i's
/// ground-truth depth, the ground-truth poses and the intrinsics: pixel `(u, v)` of
/// frame i at depth `z` is `p_i = z·((u − cx)/fx, (v − cy)/fy, 1)`, in frame i+1
/// `p_j = R_jᵀ (R_i p_i + t_i − t_j)`, projected to `(fx·x/z + cx, fy·y/z + cy)` and
/// sampled bilinearly from `frames[i+1]` (`frames` is `gt.frames` or a filtered copy).
fn warp_stats(gt: &GroundTruth, frames: &[Vec<f64>]) -> WarpStats {
    let (w, h) = (gt.w, gt.h);
    let (fx, fy, cx, cy) = gt.k;
    let (mut sum_w, mut sum_n, mut sum_b, mut sum_l) = (0f64, 0f64, 0f64, 0f64);
    let (mut cov_w, mut cov_n) = (0f64, 0f64);
    let (mut visible, mut total, mut agree, mut covis) = (0usize, 0usize, 0usize, 0usize);
    for i in 0..gt.poses.len() - 1 {
        let (img_i, img_j) = (&frames[i], &frames[i + 1]);
        let (z_i, z_j) = (&gt.depths[i], &gt.depths[i + 1]);
        let (ri, ti) = gt.poses[i];
        let (rj, tj) = gt.poses[i + 1];
        let rel_r = rj.transpose() * ri;
        let rel_t = rj.transpose() * (ti - tj);
        for v in 0..h {
            for u in 0..w {
                total += 1;
                let z = z_i[v * w + u];
                if z <= 0.0 {
                    continue; // sky: no depth
                }
                let p_j = rel_r * (Vector3::new((u as f64 - cx) / fx, (v as f64 - cy) / fy, 1.0) * z) + rel_t;
                if p_j.z <= 1e-6 {
                    continue;
                }
                let x = fx * p_j.x / p_j.z + cx;
                let y = fy * p_j.y / p_j.z + cy;
                if !(0.0..=(w - 1) as f64).contains(&x) || !(0.0..=(h - 1) as f64).contains(&y) {
                    continue;
                }
                visible += 1;
                let (x0, y0) = (x.floor() as usize, y.floor() as usize);
                let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
                let around = [z_j[y0 * w + x0], z_j[y0 * w + x1], z_j[y1 * w + x0], z_j[y1 * w + x1]];
                let lo = around.iter().copied().fold(f64::INFINITY, f64::min);
                let hi = around.iter().copied().fold(0.0, f64::max);
                let agrees = lo > 0.0 && p_j.z >= 0.98 * lo && p_j.z <= 1.02 * hi;
                let co = agrees && hi < 1.25 * lo;
                agree += agrees as usize;
                covis += co as usize;
                for c in 0..3 {
                    let target = img_i[(v * w + u) * 3 + c];
                    let d_w = target - bilinear(img_j, w, h, x, y, c);
                    let d_n = (target - img_j[(v * w + u) * 3 + c]).abs();
                    sum_w += d_w.abs();
                    sum_n += d_n;
                    sum_b += d_w;
                    sum_l += target;
                    if co {
                        cov_w += d_w.abs();
                        cov_n += d_n;
                    }
                }
            }
        }
    }
    let n = (3 * visible).max(1) as f64;
    let nc = (3 * covis).max(1) as f64;
    WarpStats {
        warped: sum_w / n,
        unwarped: sum_n / n,
        bias: sum_b / n,
        level: sum_l / n,
        visible: visible as f64 / total.max(1) as f64,
        depth_agree: agree as f64 / visible.max(1) as f64,
        covis_warped: cov_w / nc,
        covis_unwarped: cov_n / nc,
    }
}

/// Renders `scene` (12 frames, `size`, `seed`) with `dpvo synth`, warps every pair,
/// prints the figures and returns `(raw, 3×3-box-filtered)` statistics.
fn measure_warp(tmp: &Path, scene: &str, size: &str, seed: &str) -> (WarpStats, WarpStats) {
    let root = tmp.join(format!("{scene}-{size}-{seed}"));
    dpvo_synth(&root, &["--scene", scene, "--frames", "12", "--seed", seed, "--size", size], &[]);
    let gt = read_ground_truth(&root, "00");
    let raw = warp_stats(&gt, &gt.frames);
    let smooth: Vec<Vec<f64>> = gt.frames.iter().map(|f| box3(f, gt.w, gt.h)).collect();
    let boxed = warp_stats(&gt, &smooth);
    eprintln!(
        "{scene} {size} seed {seed}: warped/unwarped {:.3} ({:.2} vs {:.2} levels), co-visible {:.3}, \
         3x3-box {:.3}; brightness change {:+.2} levels ({:+.1} % of {:.0}); visible {:.1} %, depth agrees {:.1} %",
        raw.ratio(),
        raw.warped,
        raw.unwarped,
        raw.covis_ratio(),
        boxed.ratio(),
        -raw.bias,
        -100.0 * raw.bias / raw.level,
        raw.level,
        100.0 * raw.visible,
        100.0 * raw.depth_agree,
    );
    assert!(raw.visible > 0.5, "{scene} {size} seed {seed}: too few visible pixels to judge: {raw:?}");
    assert!(raw.unwarped > 2.0, "{scene} {size} seed {seed}: the camera barely moves, the test would be vacuous: {raw:?}");
    (raw, boxed)
}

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
// 1. Determinism
// ---------------------------------------------------------------------------

/// Same arguments → byte-identical files (every file of the tree: frames, depth,
/// calib, times, poses; no stray temporaries), also when the second run uses one
/// rayon thread instead of the default pool (rendering is parallel over rows and
/// frames and must not depend on scheduling). Another seed → a different sequence:
/// every frame, every depth map and the poses differ, while calib.txt and times.txt
/// (which depend only on size and frame count) stay the same. Both scenes; urban with
/// movers and jolts so those code paths are covered too.
#[test]
fn synth_same_seed_is_byte_identical_and_another_seed_differs() {
    let tmp = tempfile::tempdir().unwrap();
    for (scene, extra) in [("urban", &["--movers", "2", "--abrupt"][..]), ("tunnel", &["--abrupt"][..])] {
        let run = |name: &str, seed: &str, env: &[(&str, &str)]| {
            let out = tmp.path().join(format!("{scene}-{name}"));
            let mut args = vec!["--scene", scene, "--frames", "6", "--seed", seed, "--size", "96x32"];
            args.extend_from_slice(extra);
            dpvo_synth(&out, &args, env);
            tree(&out)
        };
        let a = run("a", "11", &[]);
        let b = run("b", "11", &[("RAYON_NUM_THREADS", "1")]);
        let c = run("c", "12", &[]);
        // 6 frames + 6 depth maps + calib + times + poses.
        assert_eq!(a.len(), 15, "{scene}: files {:?}", a.keys().collect::<Vec<_>>());
        assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>(), "{scene}: same file names");
        for (path, bytes) in &a {
            assert!(bytes == &b[path], "{scene}: {} differs between two runs with seed 11", path.display());
        }
        assert_eq!(a.keys().collect::<Vec<_>>(), c.keys().collect::<Vec<_>>());
        for (path, bytes) in &a {
            let name = path.file_name().unwrap().to_string_lossy();
            let same = bytes == &c[path];
            if name == "calib.txt" || name == "times.txt" {
                assert!(same, "{scene}: {} should not depend on the seed", path.display());
            } else {
                assert!(!same, "{scene}: {} is the same for seeds 11 and 12", path.display());
            }
        }
    }
}

// ---------------------------------------------------------------------------
// 2. Geometric self-consistency
// ---------------------------------------------------------------------------
//
// Figures measured when these tests were written (12 frames = 11 pairs per seed,
// the generator as these tests were written; they print them, `-- --nocapture`):
//
// | scene, size   | seeds | warped/unwarped, visible px | co-visible px | depth agrees      |
// |---------------|-------|-----------------------------|---------------|-------------------|
// | urban 416×128 | 1–5,8 | 0.25–0.32                   | 0.20–0.28     | 97–98 % (1–2)     |
// | urban 192×64  | 1–5,8 | 0.32–0.42                   | 0.26–0.36     | 97–98 % (1–2)     |
// | tunnel 192×64 | 1–5,8 | 0.72–0.92                   | same          | 99.9–100 % (1–3)  |
//
// Urban: the warped error (≈ 5 levels against ≈ 15 without warp) is concentrated on
// edges: every pixel is one ray through its centre (no anti-aliasing), so an edge
// pixel lands between two pixels of the next frame and bilinear sampling mixes both
// surfaces; with 1–2 m of motion per frame, disocclusions add to it. Edge pixels are a
// larger share of a smaller image, hence the ratio grows as the size shrinks (seed 3:
// 0.31 at 416×128, 0.41 at 192×64, ≈ 0.55 at 96×32). Averaging 2×2 supersampled frames
// (rendered at twice the size) brings 192×64 to 0.25–0.34: the geometry is exact, the
// residual is sampling. The "below a third" therefore holds at 416×128, not at
// the training size 192×64, where a measured bound is asserted instead.
//
// Tunnel: the walls are dark and the sensor noise (σ ≈ 4 levels at their brightness,
// from the sensor model) is of the order of the frame-to-frame change (≈ 5 levels
// without warp), so the warp can only remove a part of the difference; and the head
// lamp moves with the camera: a surface point is up to ≈ 1.4 levels (≈ 3 %) brighter
// in the next frame as the camera approaches it, and the lit spot stays put in the
// image. After a 3×3 box filter (noise down ~3×) the warp is even worse than no warp
// for seeds 3–8 (ratio 1.17–1.34; 0.60–0.75 for seeds 1–2): brightness constancy is
// broken by about the size of the signal. The geometry is exact all the same (depth
// agreement ≈ 100 %).

/// The photometric loss's assumption holds for `urban` (static: no movers): warping
/// frame i+1 into frame i with frame i's ground-truth depth (16-bit PNG, metres ×
/// 256), the ground-truth camera-to-world poses and the `P2` intrinsics, bilinear
/// sampling with pixel `u`'s centre at index coordinate `u`, reproduces frame i. At
/// 416×128 the mean absolute error over visible pixels (valid depth, projecting inside
/// frame i+1) is below a third of the error without warp (the criterion); at
/// the training size 192×64, where aliased edges weigh more (see the table above),
/// below 0.5 over visible and below 0.45 over co-visible pixels. In both, the depth
/// predicted in frame i+1 agrees with that frame's depth map for ≥ 90 % of the visible
/// pixels (the rest are occlusions).
#[test]
fn urban_warp_with_ground_truth_reproduces_the_frame() {
    let tmp = tempfile::tempdir().unwrap();
    for seed in ["1", "2"] {
        let (s, _) = measure_warp(tmp.path(), "urban", "416x128", seed);
        assert!(s.ratio() < 1.0 / 3.0, "urban 416x128 seed {seed}: warp error is not below a third of no warp: {s:?}");
        assert!(s.depth_agree > 0.9, "urban 416x128 seed {seed}: depth maps and poses disagree: {s:?}");
        let (s, _) = measure_warp(tmp.path(), "urban", "192x64", seed);
        assert!(s.ratio() < 0.5, "urban 192x64 seed {seed}: warp error ratio {:.3} ≥ 0.5: {s:?}", s.ratio());
        assert!(s.covis_ratio() < 0.45, "urban 192x64 seed {seed}: co-visible ratio {:.3} ≥ 0.45: {s:?}", s.covis_ratio());
        assert!(s.depth_agree > 0.9, "urban 192x64 seed {seed}: depth maps and poses disagree: {s:?}");
    }
}

/// The same warp on `tunnel` (192×64), whose head lamp moves with the camera (a
/// surface brightens as the camera approaches it, the lit spot stays in place in the
/// image) and whose exposure drifts, on purpose, under sensor noise of the order of
/// the frame-to-frame change: the warp still beats no warp (ratio < 0.95, measured
/// 0.72–0.92, see above) but far less than in `urban`, while the geometry is as exact:
/// the predicted depth agrees with the next frame's depth map for ≥ 95 % of the
/// visible pixels.
#[test]
fn tunnel_warp_with_ground_truth_beats_no_warp_despite_the_head_lamp() {
    let tmp = tempfile::tempdir().unwrap();
    for seed in ["1", "2", "3"] {
        let (s, _) = measure_warp(tmp.path(), "tunnel", "192x64", seed);
        assert!(s.ratio() < 0.95, "tunnel seed {seed}: warp error ratio {:.3} ≥ 0.95: {s:?}", s.ratio());
        assert!(s.depth_agree > 0.95, "tunnel seed {seed}: depth maps and poses disagree: {s:?}");
    }
}

// ---------------------------------------------------------------------------
// 3. The reader on synthetic output and on real KITTI frames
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
    let k = Intrinsics::kitti_like(192, 64);
    let close = |a: Intrinsics, b: Intrinsics| {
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
// 4. Reader errors name the path and the problem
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
