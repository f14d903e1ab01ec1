//! `dpvo check --flash model.dpvo --run RUN --data DIR --sequence NN [--frames K] [--json]`:
//! the fp16 core against full precision, four ways (docs/design.md §5).
//!
//! On the first K frames of the sequence (default 8, at least 3; fewer if the
//! sequence is shorter) it runs
//! - (a) the Burn models of `RUN` in f32, inference mode (batch norm on its
//!   running statistics; no autodiff), the float reference;
//! - (b) the same networks in f32 through tract, from the ONNX export of `RUN`
//!   built in memory ([`crate::deploy::onnx_export`]: generated from the core's layer
//!   program with the folded f32 weights), an independent implementation;
//! - (c) the core on the flash image with its reference kernels;
//! - (d) the core with its optimized kernels.
//!
//! DepthNet runs on every frame; PoseNet on the K − 2 snippets
//! `[i − 1, i, i + 1]`, `i = 1 … K − 2`, residual field included when the
//! spec has it.
//!
//! # Figures (end to end)
//! - depth: per-pixel relative error `|core − burn| / burn` over all K maps,
//!   its p50, p99 and max, and a histogram of the ULP distance between the core's
//!   f16 depth and Burn's depth rounded to f16 (stderr);
//! - pose: rotation error `∠(R_core⁻¹ R_burn)` in degrees and translation
//!   relative error `‖t_core − t_burn‖ / max(‖t_burn‖, median ‖t_burn‖)`, max
//!   over both motions of every snippet ([`translation_rel_err_max`]);
//! - trajectory drift: both sets of motions chained the same way (as
//!   [`crate::learn::train::validate::predict_trajectory`]: the first step from the
//!   first snippet's "prev" motion inverted, then each snippet's "next"), the
//!   largest position difference over the K poses as % of the Burn path length;
//! - tract vs Burn: for each output quantity — a depth map, one 3-vector of the
//!   pose head (r0 or t0 of one source frame), one channel plane of the residual
//!   field — `max |tract − burn| / max |burn|` over its elements, the max over
//!   all quantities (normalising by the quantity's largest magnitude rather
//!   than per element keeps near-zero elements from dominating);
//! - whether (c) and (d) gave bit-identical depth maps, motions and fields.
//!
//! # Figures (per layer)
//! Every op's output of the core (reference kernels) against the same op in
//! tract, on the same frames and snippets ([`crate::commands::layer_check`]): the
//! normalised max and p99 error, printed as a table on stderr; the layer with
//! the largest error is named.
//!
//! # Bounds and exit codes
//! Depth p99 ≤ 0.5 %, max ≤ 2 %; rotation ≤ 0.01°; translation ≤ 0.5 %;
//! tract vs Burn ≤ 1e-4; optimized bit-identical to reference. Any broken:
//! exit 1 naming each broken bound (the report is printed first). Bad input —
//! an unreadable or refused flash image, one whose spec is not the run's, a
//! missing run, checkpoint or sequence, fewer than 3 frames — exit 2 naming
//! the file. `--json` prints one object with exactly the keys of
//! [`CheckReport`].

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use burn::tensor::{Device, Tensor};
use dpvo_core::graph::Net;
use dpvo_core::kernels::Backend;
use dpvo_core::{DepthNet, FlashImage, Frame, Motion, NetSpec, PoseNet, PoseOutput};
use half::f16;
use nalgebra::{Rotation3, Vector3};
use serde::Serialize;

use crate::cli_error::{CliError, CliResult};
use crate::commands::layer_check::{LayerError, LayerProbe};
use crate::datasets::kitti::Sequence;
use crate::deploy::flash_file::FlashBytes;
use crate::deploy::onnx_export::{frame_chw, run_onnx_bytes, TractNet};
use crate::learn::model::folded_tensors;
use crate::learn::train::data::frame_tensor;
use crate::learn::train::validate::chain_snippets;
use crate::learn::train::{load_run, Nets};

/// Depth relative error p99 bound (0.5 %).
pub const DEPTH_P99_BOUND: f64 = 0.005;
/// Depth relative error max bound (2 %).
pub const DEPTH_MAX_BOUND: f64 = 0.02;
/// Rotation error bound, degrees.
pub const ROT_DEG_BOUND: f64 = 0.01;
/// Translation relative error bound (0.5 %).
pub const TRANS_REL_BOUND: f64 = 0.005;
/// tract vs Burn relative error bound.
pub const TRACT_BOUND: f64 = 1e-4;
/// Frames when `--frames` is not given.
pub const DEFAULT_FRAMES: usize = 8;

/// `dpvo check` arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct CheckArgs {
    /// Flash image to check (`dpvo export`).
    #[arg(long)]
    pub flash: PathBuf,
    /// The run it was exported from (config.json, checkpoint.bin): the f32 reference.
    #[arg(long)]
    pub run: PathBuf,
    /// Dataset root in KITTI layout.
    #[arg(long)]
    pub data: PathBuf,
    /// Sequence name under DIR/sequences/.
    #[arg(long)]
    pub sequence: String,
    /// Frames to check (the first K; at least 3).
    #[arg(long, default_value_t = DEFAULT_FRAMES)]
    pub frames: usize,
    /// Print the figures as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

/// The `--json` object: exactly these keys.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CheckReport {
    /// Depth relative error, median.
    pub depth_rel_err_p50: f64,
    /// Depth relative error, 99th percentile.
    pub depth_rel_err_p99: f64,
    /// Depth relative error, max.
    pub depth_rel_err_max: f64,
    /// Rotation error, degrees, max.
    pub pose_rot_err_deg_max: f64,
    /// Translation relative error, max.
    pub pose_trans_rel_err_max: f64,
    /// Largest position difference of the chained trajectories, % of path length.
    pub traj_drift_pct: f64,
    /// tract vs Burn, max relative error (see the module docs).
    pub tract_vs_burn_rel_err_max: f64,
    /// Optimized kernels bit-identical to the reference.
    pub opt_vs_ref_bit_exact: bool,
    /// Frames checked.
    pub frames: usize,
}

/// Figures beyond the JSON keys (stderr report).
#[derive(Debug, Clone, PartialEq)]
pub struct CheckDetails {
    /// Depth pixels compared.
    pub depth_pixels: usize,
    /// Snippets run through PoseNet.
    pub snippets: usize,
    /// ULP distance histogram of depth (core f16 vs Burn rounded to f16):
    /// `(label, count)`.
    pub depth_ulp_histogram: Vec<(String, usize)>,
    /// Per-layer errors of the core against tract, DepthNet then PoseNet ops.
    pub layers: Vec<LayerError>,
    /// Smallest ‖t_burn‖ over the checked motions (network units).
    pub smallest_translation: f64,
    /// Median ‖t_burn‖ (network units): the translation error's denominator
    /// for motions smaller than it.
    pub median_translation: f64,
    /// Translation field `t(x, y)`: max |core − burn| / max |burn|, when the spec has it.
    pub field_rel_err_max: Option<f64>,
    /// The quantity with the largest tract vs Burn error.
    pub tract_worst: String,
    /// Burn trajectory path length (network units).
    pub path_length: f64,
    /// Smallest and largest Burn depth (network units).
    pub depth_range: (f32, f32),
}

/// What `dpvo check` measured.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckOutcome {
    /// The JSON figures.
    pub report: CheckReport,
    /// The rest.
    pub details: CheckDetails,
}

/// Options of [`check`].
#[derive(Debug, Clone)]
pub struct CheckOptions {
    /// Flash image.
    pub flash: PathBuf,
    /// Run directory.
    pub run: PathBuf,
    /// Dataset root.
    pub data: PathBuf,
    /// Sequence name.
    pub sequence: String,
    /// Frames (at least 3).
    pub frames: usize,
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((p * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1;
    sorted[i]
}

fn norm(v: &[f32]) -> f64 {
    v.iter().map(|&x| (x as f64).powi(2)).sum::<f64>().sqrt()
}

fn rot_err_deg(a: [f32; 3], b: [f32; 3]) -> f64 {
    let r = |v: [f32; 3]| Rotation3::from_scaled_axis(Vector3::new(v[0] as f64, v[1] as f64, v[2] as f64));
    (r(a).inverse() * r(b)).angle().to_degrees()
}

/// Median of the vectors' lengths (the lower one for an even count).
fn median_norm(v: &[[f32; 3]]) -> f64 {
    let mut sizes: Vec<f64> = v.iter().map(|t| norm(t)).collect();
    sizes.sort_by(f64::total_cmp);
    percentile(&sizes, 0.5)
}

/// Translation error of the core's motions against Burn's (both network
/// units), `max_k ‖core_k − burn_k‖ / max(‖burn_k‖, median_j ‖burn_j‖)`; NaN
/// for no motions or different counts.
///
/// Why the median in the denominator: f16 rounds the head's features, not its
/// answer, so a motion's absolute error does not shrink with the motion. Per
/// motion, `‖Δt‖ / ‖t‖` grows without bound as the camera stands still, so a
/// sequence with the camera at rest can fail any network. Against the median
/// motion a standstill is judged at the sequence's own scale, while a motion
/// at least as large as the median is still judged against itself.
pub fn translation_rel_err_max(core: &[[f32; 3]], burn: &[[f32; 3]]) -> f64 {
    if core.is_empty() || core.len() != burn.len() {
        return f64::NAN;
    }
    let median = median_norm(burn);
    core.iter().zip(burn).fold(0f64, |m, (c, b)| {
        let d = [c[0] - b[0], c[1] - b[1], c[2] - b[2]];
        let e = norm(&d) / norm(b).max(median);
        if e.is_nan() || e > m {
            e
        } else {
            m
        }
    })
}

/// `max |a − b| / max |b|` (0 when both are all zero).
pub fn rel_err_max_abs(a: &[f32], b: &[f32]) -> f64 {
    let scale = b.iter().fold(0f64, |m, &x| m.max((x as f64).abs()));
    let diff = a.iter().zip(b).fold(0f64, |m, (&x, &y)| m.max((x as f64 - y as f64).abs()));
    if a.len() != b.len() {
        return f64::INFINITY;
    }
    if diff == 0.0 {
        0.0
    } else {
        diff / scale
    }
}

/// f16 bit patterns as a monotone integer line (for ULP distances).
fn ordered(h: f16) -> i32 {
    let b = h.to_bits() as i32;
    if b & 0x8000 != 0 {
        -(b & 0x7fff)
    } else {
        b
    }
}

const ULP_BUCKETS: [(u32, &str); 8] =
    [(0, "0"), (1, "1"), (2, "2"), (4, "3-4"), (8, "5-8"), (16, "9-16"), (64, "17-64"), (u32::MAX, ">64")];

fn ulp_histogram(core: &[f32], burn: &[f32]) -> Vec<usize> {
    let mut h = vec![0usize; ULP_BUCKETS.len()];
    for (&c, &b) in core.iter().zip(burn) {
        let d = (ordered(f16::from_f32(c)) - ordered(f16::from_f32(b))).unsigned_abs();
        let k = ULP_BUCKETS.iter().position(|&(hi, _)| d <= hi).unwrap_or(ULP_BUCKETS.len() - 1);
        h[k] += 1;
    }
    h
}

/// Camera-to-world positions of the chain of snippet motions, chained as
/// training's validation and the device chain them ([`chain_snippets`]).
fn chain_positions(snippets: &[PoseOutput]) -> Vec<Vector3<f64>> {
    chain_snippets(snippets).iter().map(|p| p.translation.vector).collect()
}

fn bits_eq(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

fn motion_bits_eq(a: &PoseOutput, b: &PoseOutput) -> bool {
    let v = |o: &PoseOutput| [o.prev.rotation, o.prev.translation, o.next.rotation, o.next.translation].concat();
    bits_eq(&v(a), &v(b))
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_into_vec_as::<f32>().expect("f32 tensor")
}

/// Runs the check (see the module docs); bounds are judged by [`CheckOutcome::broken_bounds`].
pub fn check(opts: &CheckOptions) -> CliResult<CheckOutcome> {
    if opts.frames < 3 {
        return Err(CliError::usage(format!("--frames {}: at least 3 are needed (PoseNet takes snippets of three)", opts.frames)));
    }
    let flash = FlashBytes::read(&opts.flash)?;
    let img = flash.image(&opts.flash)?;
    let device = Device::flex(); // no autodiff: batch norm in inference form
    let (spec, nets) = load_matching_run(opts, &img, &device)?;
    let (w, h) = (spec.width as usize, spec.height as usize);
    let seq = Sequence::open(&opts.data, &opts.sequence, (w as u32, h as u32))?;
    if seq.len() < 3 {
        return Err(CliError::input(seq.dir(), format!("{} frames; the check needs at least 3", seq.len())));
    }
    let n = opts.frames.min(seq.len());
    let frames: Vec<Vec<u8>> = (0..n).map(|i| seq.frame_rgb8(i)).collect::<Result<_, _>>()?;

    // (b) tract, from the ONNX export in memory.
    let (depth_onnx, pose_onnx) = run_onnx_bytes(&spec, &nets).map_err(|e| CliError::internal(format!("ONNX export: {e}")))?;
    let tract_depth = TractNet::load(&depth_onnx, 3, h, w).map_err(|e| CliError::internal(format!("tract on the DepthNet ONNX: {e:#}")))?;
    let tract_pose = TractNet::load(&pose_onnx, 9, h, w).map_err(|e| CliError::internal(format!("tract on the PoseNet ONNX: {e:#}")))?;

    // (c), (d) the core.
    let mut depth_arena = vec![0u8; DepthNet::arena_bytes(&img) + 16];
    let mut dn = DepthNet::new(&img, &mut depth_arena).map_err(|e| CliError::input(&opts.flash, format!("DepthNet: {e}")))?;
    let mut pose_arena = vec![0u8; PoseNet::arena_bytes(&img) + 16];
    let mut pn = PoseNet::new(&img, &mut pose_arena).map_err(|e| CliError::input(&opts.flash, format!("PoseNet: {e}")))?;
    let mut depth_probe = LayerProbe::new(&spec, Net::Depth, &folded_tensors(&nets.depth.export_layers())).map_err(probe_err)?;
    let mut pose_probe = LayerProbe::new(&spec, Net::Pose, &folded_tensors(&nets.pose.export_layers())).map_err(probe_err)?;

    let mut tract_worst = TractWorst { err: 0.0, what: String::from("-") };
    let engines = Engines { nets: &nets, device: &device, w, h };
    let depth = engines.compare_depth(&frames, &mut dn, &tract_depth, &mut depth_probe, &mut tract_worst)?;
    let pose = engines.compare_pose(&frames, &mut pn, &tract_pose, &mut pose_probe, &mut tract_worst)?;
    let (pc, pb) = (chain_positions(&pose.core_chain), chain_positions(&pose.burn_chain));
    let path_length: f64 = pb.windows(2).map(|p| (p[1] - p[0]).norm()).sum();
    let max_dev = pc.iter().zip(&pb).fold(0f64, |m, (a, b)| m.max((a - b).norm()));
    let traj_drift_pct = if max_dev == 0.0 { 0.0 } else { 100.0 * max_dev / path_length };

    let rel = &depth.rel;
    let report = CheckReport {
        depth_rel_err_p50: percentile(rel, 0.5),
        depth_rel_err_p99: percentile(rel, 0.99),
        depth_rel_err_max: rel.last().copied().unwrap_or(f64::NAN),
        pose_rot_err_deg_max: pose.rot_max,
        pose_trans_rel_err_max: translation_rel_err_max(&pose.core_t, &pose.burn_t),
        traj_drift_pct,
        tract_vs_burn_rel_err_max: tract_worst.err,
        opt_vs_ref_bit_exact: depth.bit_exact && pose.bit_exact,
        frames: n,
    };
    let details = CheckDetails {
        depth_pixels: rel.len(),
        snippets: n - 2,
        depth_ulp_histogram: ULP_BUCKETS.iter().zip(depth.ulps).map(|(&(_, l), c)| (l.to_string(), c)).collect(),
        layers: depth_probe.errors().into_iter().chain(pose_probe.errors()).collect(),
        smallest_translation: pose.burn_t.iter().map(|t| norm(t)).fold(f64::INFINITY, f64::min),
        median_translation: median_norm(&pose.burn_t),
        field_rel_err_max: pose.field_max,
        tract_worst: tract_worst.what,
        path_length,
        depth_range: depth.range,
    };
    Ok(CheckOutcome { report, details })
}

fn probe_err(e: anyhow::Error) -> CliError {
    CliError::internal(format!("per-layer check: {e:#}"))
}

/// The run of `opts.run` (its config and networks), refused unless its
/// network spec is the image's.
fn load_matching_run(opts: &CheckOptions, img: &FlashImage<'_>, device: &Device) -> CliResult<(NetSpec, Nets)> {
    if !opts.run.is_dir() {
        return Err(CliError::input(&opts.run, "no such run directory"));
    }
    let ckpt = opts.run.join("checkpoint.bin");
    if !ckpt.is_file() {
        return Err(CliError::input(&ckpt, "no checkpoint in the run directory (has `dpvo train` saved one?)"));
    }
    let (config, nets) = load_run(&opts.run, device)?;
    let spec = config.net_spec().map_err(|e| CliError::input(opts.run.join("config.json"), e))?;
    if img.spec() != &spec {
        let s = img.spec();
        return Err(CliError::input(
            &opts.flash,
            format!(
                "its network spec ({} {}x{}) is not the run's ({} {}x{}, {}); export this run with `dpvo export --run {}`",
                s.preset.name(),
                s.width,
                s.height,
                spec.preset.name(),
                spec.width,
                spec.height,
                opts.run.join("config.json").display(),
                opts.run.display()
            ),
        ));
    }
    Ok((spec, nets))
}

/// The largest tract-against-Burn error seen, and where.
struct TractWorst {
    err: f64,
    what: String,
}

impl TractWorst {
    fn note(&mut self, err: f64, what: String) {
        // NaN counts as the worst.
        if !(err <= self.err) {
            *self = TractWorst { err, what };
        }
    }
}

/// The f32 networks (Burn) the core and tract are held to, at `w × h`.
struct Engines<'a> {
    nets: &'a Nets,
    device: &'a Device,
    w: usize,
    h: usize,
}

/// DepthNet's comparison over every frame.
struct DepthComparison {
    /// |core − Burn| / Burn of every pixel, sorted (NaN last).
    rel: Vec<f64>,
    ulps: Vec<usize>,
    /// Burn's depth range.
    range: (f32, f32),
    bit_exact: bool,
}

/// PoseNet's comparison over every snippet.
struct PoseComparison {
    rot_max: f64,
    /// The residual field's largest error, with the field on.
    field_max: Option<f64>,
    core_t: Vec<[f32; 3]>,
    burn_t: Vec<[f32; 3]>,
    core_chain: Vec<PoseOutput>,
    burn_chain: Vec<PoseOutput>,
    bit_exact: bool,
}

impl Engines<'_> {
    /// DepthNet on every frame: the core (reference and optimized kernels)
    /// and tract against Burn, and the per-layer probe.
    fn compare_depth(
        &self,
        frames: &[Vec<u8>],
        dn: &mut DepthNet<'_>,
        tract_depth: &TractNet,
        depth_probe: &mut LayerProbe,
        tract_worst: &mut TractWorst,
    ) -> CliResult<DepthComparison> {
        let (w, h, nets, device) = (self.w, self.h, self.nets, self.device);
        let hw = w * h;
        let mut bit_exact = true;
        let mut rel = Vec::with_capacity(frames.len() * hw);
        let mut ulps = vec![0usize; ULP_BUCKETS.len()];
        let mut depth_range = (f32::INFINITY, f32::NEG_INFINITY);
        for (i, px) in frames.iter().enumerate() {
            let burn = to_vec(nets.depth.forward_images(frame_tensor(px, w, h, &device)));
            depth_range = burn.iter().fold(depth_range, |(lo, hi), &d| (lo.min(d), hi.max(d)));
            let tract = tract_depth.run(&frame_chw(px, w, h)).map_err(|e| CliError::internal(format!("tract DepthNet: {e:#}")))?;
            tract_worst.note(rel_err_max_abs(&tract[0], &burn), format!("depth map of frame {i}"));
            let mut core_ref = vec![0f32; hw];
            let mut core_opt = vec![0f32; hw];
            dn.set_kernels(Backend::reference());
            dn.run(Frame::Rgb(px), &mut core_ref).map_err(|e| CliError::internal(format!("core DepthNet: {e}")))?;
            depth_probe.add_depth(dn, px).map_err(probe_err)?;
            dn.set_kernels(Backend::fastest());
            dn.run(Frame::Rgb(px), &mut core_opt).map_err(|e| CliError::internal(format!("core DepthNet: {e}")))?;
            bit_exact &= bits_eq(&core_ref, &core_opt);
            rel.extend(core_ref.iter().zip(&burn).map(|(&c, &b)| ((c as f64 - b as f64) / b as f64).abs()));
            for (k, c) in ulp_histogram(&core_ref, &burn).into_iter().enumerate() {
                ulps[k] += c;
            }
        }
        // NaN (a non-finite core depth) sorts last and so shows as the max.
        rel.sort_by(f64::total_cmp);
        Ok(DepthComparison { rel, ulps, range: depth_range, bit_exact })
    }

    /// PoseNet on every snippet `(c − 1, c, c + 1)`: the core (both kernel
    /// sets, with its field) and tract against Burn, and the per-layer probe.
    fn compare_pose(
        &self,
        frames: &[Vec<u8>],
        pn: &mut PoseNet<'_>,
        tract_pose: &TractNet,
        pose_probe: &mut LayerProbe,
        tract_worst: &mut TractWorst,
    ) -> CliResult<PoseComparison> {
        let (w, h, nets, device) = (self.w, self.h, self.nets, self.device);
        let (hw, n) = (w * h, frames.len());
        let with_field = pn.has_field();
        let mut bit_exact = true;
        let (mut rot_max, mut field_max) = (0f64, 0f64);
        let (mut core_t, mut burn_t) = (Vec::new(), Vec::new());
        let mut core_chain = Vec::new();
        let mut burn_chain = Vec::new();
        for c in 1..n - 1 {
            let t = |k: usize| frame_tensor(&frames[k], w, h, &device);
            let o = nets.pose.forward_images(t(c - 1), t(c), t(c + 1), with_field);
            let slot = |s: usize| -> [[f32; 3]; 2] {
                let (r, tr) = (to_vec(o.rot(s)), to_vec(o.trans(s)));
                [[r[0], r[1], r[2]], [tr[0], tr[1], tr[2]]]
            };
            let burn_m = [slot(0), slot(1)];
            let burn_motion: Vec<f32> = burn_m.iter().flat_map(|s| s.iter().flatten().copied()).collect();

            let input: Vec<f32> = [c - 1, c, c + 1].iter().flat_map(|&k| frame_chw(&frames[k], w, h)).collect();
            let tract = tract_pose.run(&input).map_err(|e| CliError::internal(format!("tract PoseNet: {e:#}")))?;
            const PARTS: [&str; 4] = ["r0 prev", "t0 prev", "r0 next", "t0 next"];
            for (q, part) in PARTS.iter().enumerate() {
                let err = rel_err_max_abs(&tract[0][3 * q..3 * q + 3], &burn_motion[3 * q..3 * q + 3]);
                tract_worst.note(err, format!("{part} of snippet {c}"));
            }

            let snippet = [Frame::Rgb(&frames[c - 1]), Frame::Rgb(&frames[c]), Frame::Rgb(&frames[c + 1])];
            let mut field_ref = vec![0f32; 6 * hw];
            let mut field_opt = vec![0f32; 6 * hw];
            pn.set_kernels(Backend::reference());
            pose_probe.add_pose(pn, [&frames[c - 1], &frames[c], &frames[c + 1]]).map_err(probe_err)?;
            let core =
                pn.run(snippet, with_field.then_some(&mut field_ref[..])).map_err(|e| CliError::internal(format!("core PoseNet: {e}")))?;
            pn.set_kernels(Backend::fastest());
            let opt =
                pn.run(snippet, with_field.then_some(&mut field_opt[..])).map_err(|e| CliError::internal(format!("core PoseNet: {e}")))?;
            bit_exact &= motion_bits_eq(&core, &opt) && bits_eq(&field_ref, &field_opt);

            for (s, m) in [core.prev, core.next].iter().enumerate() {
                let [r, tr] = burn_m[s];
                rot_max = rot_max.max(rot_err_deg(m.rotation, r));
                core_t.push(m.translation);
                burn_t.push(tr);
            }
            if with_field {
                let delta = o.delta.clone().ok_or_else(|| CliError::internal("Burn PoseNet gave no residual field"))?;
                let mask = o.mask_logits.clone().ok_or_else(|| CliError::internal("Burn PoseNet gave no mask logits"))?;
                let burn_field = to_vec(Tensor::cat(vec![delta, mask], 1));
                let tf = tract.get(1).ok_or_else(|| CliError::internal("the PoseNet ONNX has no field output"))?;
                for ch in 0..8 {
                    let err = rel_err_max_abs(&tf[ch * hw..(ch + 1) * hw], &burn_field[ch * hw..(ch + 1) * hw]);
                    tract_worst.note(err, format!("field channel {ch} of snippet {c}"));
                }
                for s in 0..2 {
                    let bt = to_vec(o.translation_field(s));
                    field_max = field_max.max(rel_err_max_abs(&field_ref[3 * s * hw..3 * (s + 1) * hw], &bt));
                }
            }
            core_chain.push(core);
            let bm = |s: usize| Motion { rotation: burn_m[s][0], translation: burn_m[s][1] };
            burn_chain.push(PoseOutput { prev: bm(0), next: bm(1) });
        }
        Ok(PoseComparison { rot_max, field_max: with_field.then_some(field_max), core_t, burn_t, core_chain, burn_chain, bit_exact })
    }
}

impl CheckOutcome {
    /// The broken bounds, each as `key value > bound (what)`; empty when all hold.
    pub fn broken_bounds(&self) -> Vec<String> {
        let r = &self.report;
        let mut out = Vec::new();
        let mut bound = |key: &str, v: f64, b: f64, what: &str| {
            if !(v <= b) {
                out.push(format!("{key} {v:.4e} > {b:e} ({what})"));
            }
        };
        bound("depth_rel_err_p99", r.depth_rel_err_p99, DEPTH_P99_BOUND, "depth p99 <= 0.5 %");
        bound("depth_rel_err_max", r.depth_rel_err_max, DEPTH_MAX_BOUND, "depth max <= 2 %");
        bound("pose_rot_err_deg_max", r.pose_rot_err_deg_max, ROT_DEG_BOUND, "rotation <= 0.01 deg");
        bound("pose_trans_rel_err_max", r.pose_trans_rel_err_max, TRANS_REL_BOUND, "translation <= 0.5 %");
        bound("tract_vs_burn_rel_err_max", r.tract_vs_burn_rel_err_max, TRACT_BOUND, "tract vs Burn <= 1e-4");
        if !r.opt_vs_ref_bit_exact {
            out.push("opt_vs_ref_bit_exact false (optimized kernels must be bit-identical to the reference)".to_string());
        }
        out
    }

    /// The human-readable report (several lines).
    pub fn text(&self, flash: &Path, run: &Path) -> String {
        let (r, d) = (&self.report, &self.details);
        let mut t = String::new();
        let _ = writeln!(t, "dpvo check: {} against {} on {} frames ({} snippets)", flash.display(), run.display(), r.frames, d.snippets);
        let _ = writeln!(
            t,
            "  depth, core (reference kernels, f16) vs Burn (f32), {} px: rel. error p50 {:.3e}, p99 {:.3e} (bound {:e}), max {:.3e} (bound {:e})",
            d.depth_pixels, r.depth_rel_err_p50, r.depth_rel_err_p99, DEPTH_P99_BOUND, r.depth_rel_err_max, DEPTH_MAX_BOUND
        );
        let _ = writeln!(t, "  Burn depth range {:.4} .. {:.4} network units", d.depth_range.0, d.depth_range.1);
        let hist: Vec<String> = d.depth_ulp_histogram.iter().map(|(l, c)| format!("{l}: {c}")).collect();
        let _ = writeln!(t, "  depth ULP distance (core f16 vs Burn rounded to f16): {}", hist.join(", "));
        let _ = writeln!(
            t,
            "  pose: rotation max {:.3e} deg (bound {:e}), translation rel. error max {:.3e} (bound {:e}; |t| smallest {:.3e}, median {:.3e})",
            r.pose_rot_err_deg_max,
            ROT_DEG_BOUND,
            r.pose_trans_rel_err_max,
            TRANS_REL_BOUND,
            d.smallest_translation,
            d.median_translation
        );
        if let Some(f) = d.field_rel_err_max {
            let _ = writeln!(t, "  translation field t(x, y): max |core - Burn| / max |Burn| {f:.3e}");
        }
        let _ = writeln!(
            t,
            "  trajectory over {} frames: drift {:.3e} % of the path length ({:.4e} network units)",
            r.frames, r.traj_drift_pct, d.path_length
        );
        let _ = writeln!(
            t,
            "  tract (ONNX, f32) vs Burn (f32): max rel. error {:.3e} (bound {:e}), worst in {}",
            r.tract_vs_burn_rel_err_max, TRACT_BOUND, d.tract_worst
        );
        let _ = writeln!(t, "  optimized kernels vs reference: {}", if r.opt_vs_ref_bit_exact { "bit-identical" } else { "DIFFERENT" });
        let _ = writeln!(t, "  per layer, core (reference, f16) vs tract (f32), error / max |f32| of the layer:");
        let _ = writeln!(t, "    {:<5} {:>3}  {:<28} {:>10} {:>10} {:>10}", "net", "op", "layer", "max", "p99", "max |f32|");
        for l in &d.layers {
            let _ = writeln!(
                t,
                "    {:<5} {:>3}  {:<28} {:>10.3e} {:>10.3e} {:>10.3e}",
                l.net, l.op, l.layer, l.norm_err_max, l.norm_err_p99, l.max_abs
            );
        }
        if let Some(w) = d.layers.iter().max_by(|a, b| a.norm_err_max.total_cmp(&b.norm_err_max)) {
            let _ = write!(t, "  largest per-layer error: {} {} ({:.3e})", w.net, w.layer, w.norm_err_max);
        }
        t
    }
}

/// `dpvo check`.
pub fn run(args: &CheckArgs) -> CliResult {
    let opts = CheckOptions {
        flash: args.flash.clone(),
        run: args.run.clone(),
        data: args.data.clone(),
        sequence: args.sequence.clone(),
        frames: args.frames,
    };
    let outcome = check(&opts)?;
    eprintln!("{}", outcome.text(&args.flash, &args.run));
    if args.json {
        println!("{}", serde_json::to_string(&outcome.report).map_err(CliError::internal)?);
    }
    let broken = outcome.broken_bounds();
    if broken.is_empty() {
        eprintln!("  all bounds hold");
        Ok(())
    } else {
        Err(CliError::internal(format!("bounds broken (docs/design.md §5): {}", broken.join("; "))))
    }
}
