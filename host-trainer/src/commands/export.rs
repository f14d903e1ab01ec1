//! `dpvo export --run RUN --out model.dpvo [--onnx model.onnx]`: a trained run
//! as a flash image (docs/design.md §4) for the edge core and, with `--onnx`, as two
//! ONNX files beside the given name, `model.depth.onnx` and `model.pose.onnx`
//! (f32 folded weights, opset 17; see [`crate::deploy::onnx_export`]).
//!
//! # What it does
//! 1. Loads `RUN/config.json` and the last checkpoint `RUN/checkpoint.bin`
//!    ([`crate::learn::train::load_run`]) on the CPU, without autodiff (batch norm in
//!    inference form: running statistics).
//! 2. Folds batch norm and PoseNet's learned output scales into each conv's
//!    weight and bias ([`crate::learn::model::ExportLayer::fold`]) and checks the
//!    tensors against the core's [`Program`]s (names, shapes, order).
//! 3. Quantises every value to IEEE binary16 with round-to-nearest-even
//!    (`half::f16::from_f32`), counting per tensor:
//!    - **overflow**: `|w| > 65504` (the largest finite f16). Handling: the value
//!      is *saturated* to `±65504` (never ±∞, which would poison every
//!      activation downstream);
//!    - **underflow**: nonzero values that become `±0` or an f16 subnormal
//!      (`|w| < 2⁻¹⁴ ≈ 6.1e-5`). Handling: kept as round-to-nearest-even gives
//!      them (the core's kernels read subnormals exactly);
//!    - **lost precision**: nonzero values whose relative rounding error
//!      `|q − w| / |w|` exceeds [`REL_PRECISION`] (1e-3). In f16's normal range
//!      the error is at most 2⁻¹¹ ≈ 4.9e-4, so only overflowed and underflowed
//!      values can exceed it; the count says how many of those actually matter.
//!    Non-finite values (a diverged run) are refused: exit 2 naming the checkpoint.
//! 4. Writes the image ([`dpvo_core::flash_writer::write_image`]: the spec,
//!    the intrinsics, each net's arena size, the tensors, the CRC), checks it
//!    with [`FlashImage::new_checked`] and that every tensor reads back as
//!    quantised, and writes it atomically (temporary file, then rename). The
//!    writer zeroes all padding and everything here is deterministic, so the
//!    same run exported twice gives byte-identical files.
//!
//! # Intrinsics
//! The image holds the camera at network resolution in *continuous* pixel
//! coordinates (the centre of the top-left pixel is `(0.5, 0.5)`, see
//! [`dpvo_core::Intrinsics`]). By default they come from the calibration of the
//! run's first training sequence (`config.data` / `sequences[0]`, its
//! `calib.txt` read by [`crate::datasets::kitti::Sequence`] and scaled to the
//! network size with [`crate::datasets::IndexIntrinsics::scaled_to`]), converted from the
//! reader's index coordinates by adding 0.5 to `cx`, `cy`
//! ([`crate::learn::warp::Camera::from_index_intrinsics`], the same camera training
//! used). `--intrinsics fx,fy,cx,cy` overrides them (network resolution,
//! continuous coordinates, i.e. the numbers the image stores), e.g. when the
//! training data is not on this machine or the deployed camera differs;
//! `--data DIR` reads the same sequence under another dataset root (the
//! config records `data` as `dpvo train` was given it, possibly relative).
//!
//! The human-readable report goes to stderr; `--json` also prints the
//! [`ExportReport`] as one JSON object on stdout.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use burn::tensor::Device;
use dpvo_core::flash_image::{FLAG_POSE_MIRROR_AVERAGE, FLAG_POSE_PHOTOMETRIC_REFINE};
use dpvo_core::flash_writer::{image_len, set_flags, write_image};
use dpvo_core::graph::{Net, Program};
use dpvo_core::{FlashImage, Intrinsics, NetSpec};
use half::f16;
use serde::Serialize;

use crate::atomic_write::write_atomic;
use crate::cli_error::{CliError, CliResult};
pub use crate::deploy::quantize::{quantise, to_f16, QuantStats, F16_MAX, REL_PRECISION};
use crate::learn::model::{check_against_program, folded_tensors, FoldedTensor};
use crate::learn::train::load_run;

/// `dpvo export` arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct ExportArgs {
    /// Run directory of `dpvo train` (config.json, checkpoint.bin).
    #[arg(long)]
    pub run: PathBuf,
    /// The flash image to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Camera intrinsics at network resolution, continuous pixel coordinates
    /// (top-left pixel centre at 0.5, 0.5): fx,fy,cx,cy. Default: the run's
    /// first training sequence's calibration, scaled to the network size.
    #[arg(long, value_name = "FX,FY,CX,CY")]
    pub intrinsics: Option<String>,
    /// Dataset root to read the training sequence's calibration from, instead
    /// of the `data` path recorded in the run's config.json (which is relative
    /// to where `dpvo train` ran when it was given relative).
    #[arg(long, value_name = "DIR")]
    pub data: Option<PathBuf>,
    /// Also write the folded networks (f32) as ONNX: `PATH` with a trailing
    /// `.onnx` removed, plus `.depth.onnx` and `.pose.onnx` (e.g. `model.onnx`
    /// → `model.depth.onnx`, `model.pose.onnx`); see `onnx_export`.
    #[arg(long, value_name = "PATH")]
    pub onnx: Option<PathBuf>,
    /// Set the image's mirror-average flag: the core then runs PoseNet on each
    /// snippet and on its left-right mirror image and averages the two motions,
    /// which removes any yaw, roll or sideways bias the weights have on
    /// symmetric scenes, at twice PoseNet's time. Set anyway when the run's
    /// config has `pose_mirror_average`. The ONNX files are the bare networks
    /// either way.
    #[arg(long)]
    pub mirror_average: bool,
    /// Set the image's photometric-refinement flag: the core refines each
    /// frame-to-frame motion by direct alignment on DepthNet's depth, with the
    /// image's intrinsics (see `dpvo configure` to change them later).
    #[arg(long)]
    pub photometric_refine: bool,
    /// Print the report as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Options of [`export_run`].
#[derive(Debug, Clone, Default)]
pub struct ExportOptions {
    /// Intrinsics to store instead of the training data's (network resolution,
    /// continuous coordinates).
    pub intrinsics: Option<Intrinsics>,
    /// Dataset root replacing the run config's `data` when reading the calibration.
    pub data: Option<PathBuf>,
    /// Set [`dpvo_core::flash_image::FLAG_POSE_MIRROR_AVERAGE`] even if the
    /// run's config (`pose_mirror_average`) does not ask for it.
    pub mirror_average: bool,
    /// Set [`dpvo_core::flash_image::FLAG_POSE_PHOTOMETRIC_REFINE`].
    pub photometric_refine: bool,
}

/// One tensor's line in the report.
#[derive(Debug, Clone, Serialize)]
pub struct TensorReport {
    /// `DepthNet` or `PoseNet`.
    pub net: &'static str,
    /// The core's tensor name, e.g. `depth.enc.stem.weight`.
    pub name: String,
    /// Dims.
    pub dims: Vec<usize>,
    /// Its quantisation.
    pub stats: QuantStats,
}

/// One network's part of the image.
#[derive(Debug, Clone, Serialize)]
pub struct NetReport {
    /// Tensors.
    pub tensors: usize,
    /// Parameters (values).
    pub params: usize,
    /// Arena bytes the core needs to run it (as in the image header).
    pub arena_bytes: usize,
    /// Quantisation over all its tensors.
    pub quantisation: QuantStats,
}

/// Where the stored intrinsics came from and what they are.
#[derive(Debug, Clone, Serialize)]
pub struct IntrinsicsReport {
    /// fx, network pixels.
    pub fx: f32,
    /// fy, network pixels.
    pub fy: f32,
    /// cx, continuous coordinates.
    pub cx: f32,
    /// cy, continuous coordinates.
    pub cy: f32,
    /// `--intrinsics`, or the sequence directory whose calibration was scaled.
    pub source: String,
}

/// What `dpvo export` did.
#[derive(Debug, Clone, Serialize)]
pub struct ExportReport {
    /// The run directory.
    pub run: String,
    /// The image written.
    pub out: String,
    /// Image bytes.
    pub bytes: usize,
    /// The header's CRC-32, `0x…`.
    pub crc32: String,
    /// Preset name of the spec.
    pub preset: String,
    /// Network input width.
    pub width: u16,
    /// Network input height.
    pub height: u16,
    /// The stored intrinsics.
    pub intrinsics: IntrinsicsReport,
    /// Whether the image's mirror-average flag is set.
    pub mirror_average: bool,
    /// Whether the image's photometric-refinement flag is set.
    pub photometric_refine: bool,
    /// DepthNet's tensors.
    pub depth: NetReport,
    /// PoseNet's tensors.
    pub pose: NetReport,
    /// Quantisation over every tensor.
    pub quantisation: QuantStats,
    /// The threshold of `lost_precision`.
    pub rel_precision_threshold: f64,
    /// How each case is handled.
    pub handling: Handling,
    /// Tensors with overflowed, underflowed or imprecise values (all of them).
    pub flagged_tensors: Vec<TensorReport>,
    /// The tensor with the largest relative rounding error (normal range).
    pub worst_tensor: Option<String>,
    /// PoseNet's learned output scales as trained (folded into `pose.head`
    /// and `pose.dec.field`).
    pub motion_scales: MotionScales,
    /// The ONNX files, with `--onnx`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub onnx: Option<crate::deploy::onnx_export::OnnxReport>,
}

/// PoseNet's learned output scales (`exp` of its log-scale parameters; they
/// start at `ModelInit::motion_scale` / `rotation_scale`).
#[derive(Debug, Clone, Serialize)]
pub struct MotionScales {
    /// r0's scale.
    pub rotation: f32,
    /// t0's scale.
    pub translation: f32,
    /// δt's scale (`None` without the residual field).
    pub field: Option<f32>,
}

/// How quantisation problems are handled (fixed; stated in the report).
#[derive(Debug, Clone, Serialize)]
pub struct Handling {
    /// Overflow.
    pub overflow: &'static str,
    /// Underflow.
    pub underflow: &'static str,
    /// Lost precision.
    pub lost_precision: &'static str,
}

const HANDLING: Handling = Handling {
    overflow: "saturated to +-65504",
    underflow: "rounded to nearest even (kept as f16 subnormal or zero)",
    lost_precision: "rounded to nearest even (reported only)",
};

/// Parses `--intrinsics fx,fy,cx,cy`.
pub fn parse_intrinsics(s: &str) -> CliResult<Intrinsics> {
    let bad = |why: &str| CliError::usage(format!("--intrinsics {s:?}: {why} (expected fx,fy,cx,cy in network pixels)"));
    let v: Vec<f32> = s.split(',').map(|p| p.trim().parse::<f32>()).collect::<Result<_, _>>().map_err(|_| bad("not four numbers"))?;
    if v.len() != 4 {
        return Err(bad("not four numbers"));
    }
    if v.iter().any(|x| !x.is_finite()) || v[0] <= 0.0 || v[1] <= 0.0 {
        return Err(bad("focal lengths must be positive and all values finite"));
    }
    Ok(Intrinsics { fx: v[0], fy: v[1], cx: v[2], cy: v[3] })
}

/// The training data's intrinsics at network resolution (continuous coordinates).
fn data_intrinsics(config: &crate::learn::train::TrainConfig, data: Option<&Path>, spec: &NetSpec) -> CliResult<IntrinsicsReport> {
    let seq = config
        .sequences
        .first()
        .ok_or_else(|| CliError::usage("the run's config.json names no training sequence; pass --intrinsics fx,fy,cx,cy"))?;
    let root = data.unwrap_or(&config.data);
    sequence_intrinsics(root, seq, spec).map_err(|e| {
        CliError::Input(format!(
            "{e} (the intrinsics come from the run's first training sequence; if its data is elsewhere pass --data DIR, or --intrinsics fx,fy,cx,cy)"
        ))
    })
}

/// The calibration of the KITTI-layout sequence `root/sequences/seq`, scaled
/// to `spec`'s network size as the reader resizes its frames, in the flash
/// image's continuous coordinates.
pub fn sequence_intrinsics(root: &Path, seq: &str, spec: &NetSpec) -> CliResult<IntrinsicsReport> {
    let size = (spec.width as u32, spec.height as u32);
    let s = crate::datasets::kitti::Sequence::open(root, seq, size).map_err(|e| CliError::Input(e.to_string()))?;
    let k = s.intrinsics();
    debug_assert_eq!((k.width, k.height), size);
    let c = crate::learn::warp::Camera::from_index_intrinsics(&k);
    Ok(IntrinsicsReport {
        fx: c.fx,
        fy: c.fy,
        cx: c.cx,
        cy: c.cy,
        source: format!("{} (calibration scaled to {}x{})", s.dir().display(), size.0, size.1),
    })
}

/// One net's folded, checked and quantised tensors.
struct NetTensors {
    folded: Vec<FoldedTensor>,
    quantised: Vec<Vec<f16>>,
    stats: Vec<QuantStats>,
}

fn prepare(net: Net, tensors: Vec<FoldedTensor>, spec: &NetSpec, ckpt: &Path) -> CliResult<NetTensors> {
    let program = Program::build(spec, net).map_err(|e| CliError::internal(format!("building the core program: {e:?}")))?;
    check_against_program(&tensors, &program)
        .map_err(|e| CliError::internal(format!("the model does not match the core's program: {e}")))?;
    let mut quantised = Vec::with_capacity(tensors.len());
    let mut stats = Vec::with_capacity(tensors.len());
    for t in &tensors {
        let (q, s) = quantise(&t.data).map_err(|n| {
            CliError::input(ckpt, format!("tensor {} holds {n} non-finite values (the run diverged); nothing exported", t.name))
        })?;
        quantised.push(q);
        stats.push(s);
    }
    Ok(NetTensors { folded: tensors, quantised, stats })
}

/// Exports `run` as a flash image to `out` (see the module docs).
pub fn export_run(run: &Path, out: &Path, opts: &ExportOptions) -> CliResult<ExportReport> {
    if !run.is_dir() {
        return Err(CliError::input(run, "no such run directory"));
    }
    let ckpt = run.join("checkpoint.bin");
    if !ckpt.is_file() {
        return Err(CliError::input(&ckpt, "no checkpoint in the run directory (has `dpvo train` saved one?)"));
    }
    let device = Device::flex();
    let (config, nets) = load_run(run, &device)?;
    let spec = config.net_spec().map_err(|e| CliError::input(run.join("config.json"), e))?;
    let intrinsics = match opts.intrinsics {
        Some(k) => IntrinsicsReport { fx: k.fx, fy: k.fy, cx: k.cx, cy: k.cy, source: "--intrinsics".to_string() },
        None => data_intrinsics(&config, opts.data.as_deref(), &spec)?,
    };
    let k = Intrinsics { fx: intrinsics.fx, fy: intrinsics.fy, cx: intrinsics.cx, cy: intrinsics.cy };

    let depth = prepare(Net::Depth, folded_tensors(&nets.depth.export_layers()), &spec, &ckpt)?;
    let pose = prepare(Net::Pose, folded_tensors(&nets.pose.export_layers()), &spec, &ckpt)?;

    let len = image_len(&spec).map_err(|e| CliError::internal(format!("image length: {e:?}")))?;
    // The writer wants a 2-byte aligned start: over-allocate one byte and skip to it.
    let mut buf = vec![0u8; len + 1];
    let off = buf.as_ptr() as usize % 2;
    let bytes = &mut buf[off..off + len];
    let fill = |net: Net, i: usize, _desc: &dpvo_core::graph::TensorDesc, dst: &mut [f16]| {
        let src = match net {
            Net::Depth => &depth.quantised[i],
            Net::Pose => &pose.quantised[i],
        };
        // Lengths were checked against the program by `check_against_program`.
        dst.copy_from_slice(src);
    };
    let written = write_image(&spec, k, fill, bytes).map_err(|e| CliError::internal(format!("writing the image: {e:?}")))?;
    let bytes = &mut bytes[..written];
    let mirror_average = opts.mirror_average || config.pose_mirror_average;
    let flags =
        if mirror_average { FLAG_POSE_MIRROR_AVERAGE } else { 0 } | if opts.photometric_refine { FLAG_POSE_PHOTOMETRIC_REFINE } else { 0 };
    set_flags(bytes, flags).map_err(|e| CliError::internal(format!("setting the flags: {e:?}")))?;
    let bytes = &*bytes;

    // Read it back the way the device does.
    let img =
        FlashImage::new_checked(bytes).map_err(|e| CliError::internal(format!("the written image fails the core's checks: {e:?}")))?;
    if img.spec() != &spec {
        return Err(CliError::internal("the written image's spec differs from the run's"));
    }
    for (net, t) in [(Net::Depth, &depth), (Net::Pose, &pose)] {
        for (i, q) in t.quantised.iter().enumerate() {
            let back = img.tensor(net, i).ok_or_else(|| CliError::internal(format!("tensor {i} missing from the image")))?;
            if back.iter().map(|v| v.to_bits()).ne(q.iter().map(|v| v.to_bits())) {
                return Err(CliError::internal(format!("tensor {} reads back differently", t.folded[i].name)));
            }
        }
    }
    let crc = u32::from_le_bytes(bytes[dpvo_core::flash_image::CRC_RANGE].try_into().expect("4 bytes"));
    write_atomic(out, bytes).map_err(|e| CliError::input(out, format!("cannot write the flash image: {e:#}")))?;

    let net_report = |t: &NetTensors, net: Net| {
        let mut q = QuantStats::default();
        t.stats.iter().for_each(|s| q.merge(s));
        NetReport {
            tensors: t.folded.len(),
            params: t.folded.iter().map(|f| f.data.len()).sum(),
            arena_bytes: img.arena_bytes(net),
            quantisation: q,
        }
    };
    let depth_r = net_report(&depth, Net::Depth);
    let pose_r = net_report(&pose, Net::Pose);
    let mut total = depth_r.quantisation.clone();
    total.merge(&pose_r.quantisation);
    let all = || {
        [("DepthNet", &depth), ("PoseNet", &pose)].into_iter().flat_map(|(n, t)| t.folded.iter().zip(&t.stats).map(move |(f, s)| (n, f, s)))
    };
    let flagged_tensors = all()
        .filter(|(_, _, s)| s.flagged())
        .map(|(net, f, s)| TensorReport { net, name: f.name.clone(), dims: f.dims.clone(), stats: s.clone() })
        .collect();
    let worst_tensor = all()
        .filter(|(_, _, s)| s.nonzero > 0)
        .max_by(|a, b| a.2.max_rel_err_normal.total_cmp(&b.2.max_rel_err_normal))
        .map(|(_, f, _)| f.name.clone());
    Ok(ExportReport {
        run: run.display().to_string(),
        out: out.display().to_string(),
        bytes: written,
        crc32: format!("0x{crc:08x}"),
        preset: spec.preset.name().to_string(),
        width: spec.width,
        height: spec.height,
        intrinsics,
        mirror_average,
        photometric_refine: opts.photometric_refine,
        depth: depth_r,
        pose: pose_r,
        quantisation: total,
        rel_precision_threshold: REL_PRECISION,
        handling: HANDLING,
        flagged_tensors,
        worst_tensor,
        motion_scales: motion_scales(&nets.pose),
        onnx: None,
    })
}

fn motion_scales(pose: &crate::learn::model::PoseNet) -> MotionScales {
    let scale = |p: &burn::module::Param<burn::tensor::Tensor<1>>| -> f32 { p.val().exp().into_scalar() };
    MotionScales {
        rotation: scale(&pose.rot_log_scale),
        translation: scale(&pose.trans_log_scale),
        field: pose.field.is_some().then(|| scale(&pose.field_log_scale)),
    }
}

fn stats_line(s: &QuantStats) -> String {
    format!(
        "overflow {} (saturated), underflow {} to zero + {} to subnormal, rel. error > {:e}: {}; max |w| {:.4e}, rel. error max {:.3e} (normal range {:.3e}), mean {:.3e}",
        s.overflow,
        s.underflow_to_zero,
        s.underflow_to_subnormal,
        REL_PRECISION,
        s.lost_precision,
        s.max_abs,
        s.max_rel_err,
        s.max_rel_err_normal,
        s.mean_rel_err
    )
}

impl ExportReport {
    /// The human-readable report (several lines).
    pub fn text(&self) -> String {
        let mut t = String::new();
        let _ = writeln!(t, "dpvo export: {} -> {}", self.run, self.out);
        let _ = writeln!(t, "  network: {} {}x{}", self.preset, self.width, self.height);
        if self.mirror_average {
            let _ = writeln!(t, "  pose: mirror-averaged (PoseNet runs on each snippet and on its mirror image)");
        }
        if self.photometric_refine {
            let _ = writeln!(t, "  pose: refined by photometric alignment on DepthNet's depth");
        }
        let k = &self.intrinsics;
        let _ = writeln!(
            t,
            "  intrinsics (network pixels, continuous coordinates): fx {} fy {} cx {} cy {}, from {}",
            k.fx, k.fy, k.cx, k.cy, k.source
        );
        for (name, n) in [("DepthNet", &self.depth), ("PoseNet", &self.pose)] {
            let _ = writeln!(t, "  {name}: {} tensors, {} parameters, arena {} bytes", n.tensors, n.params, n.arena_bytes);
            let _ = writeln!(t, "    f16: {}", stats_line(&n.quantisation));
        }
        let m = &self.motion_scales;
        let field = m.field.map_or(String::from("no residual field"), |f| format!("field {f:.5}"));
        let _ = writeln!(t, "  PoseNet learned output scales: rotation {:.5}, translation {:.5}, {field}", m.rotation, m.translation);
        let q = &self.quantisation;
        let _ =
            writeln!(t, "  quantisation to f16 (round to nearest even) of {} values ({} nonzero): {}", q.values, q.nonzero, stats_line(q));
        let _ = writeln!(
            t,
            "  handling: overflow {}; underflow {}; lost precision {}",
            self.handling.overflow, self.handling.underflow, self.handling.lost_precision
        );
        if self.flagged_tensors.is_empty() {
            let _ = writeln!(t, "  no tensor has overflowed, underflowed or imprecise values");
        } else {
            let _ = writeln!(t, "  tensors with flagged values: {}", self.flagged_tensors.len());
            const SHOWN: usize = 12;
            for f in self.flagged_tensors.iter().take(SHOWN) {
                let s = &f.stats;
                let _ = writeln!(
                    t,
                    "    {} {:?}: overflow {}, underflow {}+{}, imprecise {} of {}",
                    f.name, f.dims, s.overflow, s.underflow_to_zero, s.underflow_to_subnormal, s.lost_precision, s.values
                );
            }
            if self.flagged_tensors.len() > SHOWN {
                let _ = writeln!(t, "    ... {} more (all in --json)", self.flagged_tensors.len() - SHOWN);
            }
        }
        if let Some(w) = &self.worst_tensor {
            let _ = writeln!(t, "  largest normal-range rounding error in {w}");
        }
        let _ = write!(t, "  wrote {} bytes, CRC-32 {}", self.bytes, self.crc32);
        if let Some(o) = &self.onnx {
            let _ = write!(
                t,
                "\n  ONNX (opset {}, f32 folded weights): {} ({} bytes), {} ({} bytes)",
                o.opset, o.depth, o.depth_bytes, o.pose, o.pose_bytes
            );
        }
        t
    }
}

/// `dpvo export`.
pub fn run(args: &ExportArgs) -> CliResult {
    let opts = ExportOptions {
        intrinsics: args.intrinsics.as_deref().map(parse_intrinsics).transpose()?,
        data: args.data.clone(),
        mirror_average: args.mirror_average,
        photometric_refine: args.photometric_refine,
    };
    let mut report = export_run(&args.run, &args.out, &opts)?;
    if let Some(onnx) = &args.onnx {
        report.onnx = Some(crate::deploy::onnx_export::export_onnx(&args.run, onnx)?);
    }
    eprintln!("{}", report.text());
    if args.json {
        println!("{}", serde_json::to_string(&report).map_err(CliError::internal)?);
    }
    Ok(())
}
