//! Tests of the synthetic data: determinism of `dpvo synth` and
//! geometric self-consistency of its ground truth (the assumption the
//! photometric loss rests on). The reader's tests are in `kitti_reader.rs`.
//!
//! Everything runs at small sizes (96×32, 192×64; 416×128 for one check) and a
//! handful of frames (the whole file takes a few seconds). The warp tests read
//! the files `dpvo synth` wrote with the parsers of `synth_files` (not the
//! crate's reader), so they check the files themselves, conventions included.

mod synth_files;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};
use synth_files::{dpvo_synth, read_depth, read_p2, read_poses, read_rgb};

// ---------------------------------------------------------------------------
// Helpers
// ---------------------------------------------------------------------------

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
