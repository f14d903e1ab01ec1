//! `dpvo bench --preset tiny|edge|paper --threads T [--onnx-dir DIR] [--frames N] [--json]`:
//! the core's speed per frame against its own reference kernels, tract, and
//! this CPU's measured FMA peak (docs/design.md §7).
//!
//! # What runs
//! - A flash image of the preset with seeded random weights
//!   ([`dpvo_core::flash_writer::random_weights`], `--seed`, default 1) —
//!   speed does not depend on the values, and no trained run is needed.
//! - **One frame** = DepthNet on one RGB frame + PoseNet on three (the
//!   residual translation field included, as `dpvo run` computes it). The
//!   same three random frames every time.
//! - `core_ms_per_frame`: optimized kernels, each convolution split over
//!   `--threads` OS threads by output channels
//!   ([`crate::commands::run::pool_threads`]); `core_ref_ms_per_frame`: the scalar
//!   reference kernels with the same split. Pooling, upsampling and the DE
//!   modules run serially in both (the core's design).
//! - `tract_ms_per_frame`: the same network in f32 through tract
//!   (tract-onnx 0.23 on the ONNX export of the same weights — the flash
//!   image's f16 values widened to f32 — optimised for batch 1).
//!   **tract runs single-threaded**: its thread pool exists only with
//!   tract-linalg's `multithread-mm` feature, which this build does not
//!   enable, so `tract_threads` is always 1 (reported in the JSON).
//! - `peak_gflops`: this CPU's measured f32 FMA peak on `--threads` threads
//!   with 256-bit AVX2 + FMA, the ISA of the optimized kernels
//!   ([`peak`]; scalar fallback elsewhere). Where the CPU has AVX-512F its
//!   512-bit peak is reported too (`peak_gflops_avx512`).
//! - Each of the three is run once to warm up, then timed on `--frames`
//!   frames (default 5 at `tiny`, 2 otherwise); the median counts.
//!
//! # JSON (`--json`: exactly one object on stdout)
//! Required keys: `core_ms_per_frame`, `core_ref_ms_per_frame`,
//! `tract_ms_per_frame`, `gflop_per_frame` (`Program::flops` of both nets,
//! a multiply-add counting 2), `core_gflops` (`gflop_per_frame` /
//! `core_ms_per_frame`), `peak_gflops`. Extra keys: `preset`, `size`,
//! `threads`, `frames`, per-net milliseconds and GFLOP, `core_pct_of_peak`,
//! `core_ref_gflops`, `tract_gflops`, `tract_threads`, `peak_isa`,
//! `peak_gflops_avx512`, `opt_vs_ref_bit_exact` (the optimized and reference
//! outputs of the last frame compared bit for bit),
//! `tract_vs_core_depth_rel_err_max` (a check that tract ran the same
//! network: f16 activations against f32 ones differ by ~1e-3), `onnx` (the
//! files written) and `layers`: per op of both nets, the median optimized
//! time, GFLOP, GFLOP/s and % of `peak_gflops`.
//!
//! # ONNX Runtime
//! `--onnx-dir DIR` writes `DIR/depth.onnx` and `DIR/pose.onnx`;
//! `bench/onnxruntime_bench.py` times them and `bench/compare.sh` prints the
//! side-by-side table (bench/README.md).
//!
//! Exit codes: 2 for a bad preset, `--threads` outside 1..=16, `--frames 0`,
//! a bad `--size` or an unwritable `--onnx-dir`; 1 for an internal failure.

pub mod peak;
pub mod train_step;

use std::path::{Path, PathBuf};
use std::time::Instant;

use dpvo_core::flash_writer::{image_len, random_weights, write_image, SplitMix64};
use dpvo_core::graph::{Net, Op, Program};
use dpvo_core::kernels::Backend;
use dpvo_core::nets::parallel::{Parallelism, MAX_PARTS};
use dpvo_core::{DepthNet, FlashImage, Frame, Intrinsics, NetSpec, PoseNet, Preset};
use serde_json::json;

use crate::atomic_write::write_atomic;
use crate::cli_error::{CliError, CliResult};
use crate::commands::run::pool_threads;
use crate::deploy::onnx_export::{frame_chw, onnx_bytes, onnx_model, TractNet};
use crate::learn::model::FoldedTensor;

/// `dpvo bench` arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct BenchArgs {
    /// Network preset: tiny, edge or paper.
    #[arg(long, default_value = "tiny")]
    pub preset: String,
    /// Threads each convolution is split across (1 to 16; tract stays single-threaded).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Write `depth.onnx` and `pose.onnx` of the benchmarked network here (for ONNX Runtime).
    #[arg(long)]
    pub onnx_dir: Option<PathBuf>,
    /// Timed frames per measurement (median; default 5 at tiny, 2 otherwise).
    #[arg(long)]
    pub frames: Option<usize>,
    /// Seed of the random weights and frames.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print the figures as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Input size WIDTHxHEIGHT instead of the preset's (multiples of 32; for tests).
    #[arg(long, hide = true, value_parser = crate::commands::synth::parse_size)]
    pub size: Option<(u32, u32)>,
}

/// Per-op figures of the optimized core.
#[derive(Debug, Clone)]
struct LayerTime {
    net: &'static str,
    name: String,
    kind: &'static str,
    shape: String,
    flop: u64,
    ms: f64,
}

/// Median of `v` (not empty).
fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn op_kind_shape(op: &Op) -> (&'static str, String) {
    match *op {
        Op::Conv { p, residual, .. } => {
            let cin = if p.cin[1] > 0 { format!("{}+{}", p.cin[0], p.cin[1]) } else { p.cin[0].to_string() };
            let res = if residual.is_some() { " +res" } else { "" };
            ("conv", format!("{}x{}/{} {}->{} @{}x{}{res}", p.kh, p.kw, p.sh, cin, p.cout, p.out_w, p.out_h))
        }
        Op::Pool { p, .. } => ("pool", format!("{}x{}/{} {} @{}x{}", p.kh, p.kw, p.sh, p.c, p.out_w, p.out_h)),
        Op::Upsample { p, .. } => ("upsample", format!("x{} {} @{}x{}", p.fx, p.c, p.out_w(), p.out_h())),
        Op::De { c, h, w, hid, .. } => ("de", format!("{c} ch, {hid} hidden @{w}x{h}")),
    }
}

/// The flash image's f16 tensors of `net` widened to f32, named and shaped as the program.
fn folded_from_image(img: &FlashImage<'_>, program: &Program, net: Net) -> Result<Vec<FoldedTensor>, String> {
    program
        .tensors
        .iter()
        .enumerate()
        .map(|(i, d)| {
            let t = img.tensor(net, i).ok_or_else(|| format!("tensor {i} of {net:?} missing from the image"))?;
            Ok(FoldedTensor {
                name: d.to_string(),
                dims: d.dims[..d.rank as usize].iter().map(|&x| x as usize).collect(),
                data: t.iter().map(|v| v.to_f32()).collect(),
            })
        })
        .collect()
}

/// Timings of one kernel set: medians of depth, pose, frame (ms), per-op medians, last outputs.
struct CoreTimes {
    depth_ms: f64,
    pose_ms: f64,
    frame_ms: f64,
    /// Median ms per op: DepthNet's ops then PoseNet's.
    op_ms: (Vec<f64>, Vec<f64>),
    depth: Vec<f32>,
    field: Vec<f32>,
    motion: [f32; 12],
}

fn time_core(img: &FlashImage<'_>, set: &'static Backend, par: Parallelism, frames: &[Vec<u8>; 3], n: usize) -> anyhow::Result<CoreTimes> {
    let spec = *img.spec();
    let hw = spec.width as usize * spec.height as usize;
    let mut darena = vec![0u8; DepthNet::arena_bytes(img)];
    let mut depth_net = DepthNet::new(img, &mut darena).map_err(|e| anyhow::anyhow!("DepthNet: {e}"))?;
    depth_net.set_kernels(set);
    depth_net.set_parallelism(par);
    let mut parena = vec![0u8; PoseNet::arena_bytes(img)];
    let mut pose_net = PoseNet::new(img, &mut parena).map_err(|e| anyhow::anyhow!("PoseNet: {e}"))?;
    pose_net.set_kernels(set);
    pose_net.set_parallelism(par);
    let with_field = pose_net.has_field();
    let (d_ops, p_ops) = (depth_net.program().ops.len(), pose_net.program().ops.len());

    let mut depth = vec![0f32; hw];
    let mut field = vec![0f32; if with_field { 6 * hw } else { 0 }];
    let snippet = [Frame::Rgb(&frames[0]), Frame::Rgb(&frames[1]), Frame::Rgb(&frames[2])];
    let mut motion = [0f32; 12];
    let (mut dms, mut pms, mut fms) = (Vec::new(), Vec::new(), Vec::new());
    let (mut d_op_ms, mut p_op_ms) = (vec![Vec::new(); d_ops], vec![Vec::new(); p_ops]);
    // Run 0 warms up (caches, page faults, thread start-up) and is not counted.
    for run in 0..=n {
        let mut d_op = vec![0f64; d_ops];
        let t = Instant::now();
        let mut last = t;
        depth_net.run_observed(Frame::Rgb(&frames[1]), &mut depth, |k, _, _, _| {
            let now = Instant::now();
            d_op[k] += (now - last).as_secs_f64() * 1e3;
            last = now;
        })?;
        let d = t.elapsed().as_secs_f64() * 1e3;
        let mut p_op = vec![0f64; p_ops];
        let t = Instant::now();
        let mut last = t;
        let out = pose_net.run_observed(snippet, with_field.then_some(&mut field[..]), |k, _, _, _| {
            let now = Instant::now();
            p_op[k] += (now - last).as_secs_f64() * 1e3;
            last = now;
        })?;
        let p = t.elapsed().as_secs_f64() * 1e3;
        for (i, m) in [out.prev, out.next].iter().enumerate() {
            motion[6 * i..6 * i + 3].copy_from_slice(&m.rotation);
            motion[6 * i + 3..6 * i + 6].copy_from_slice(&m.translation);
        }
        if run > 0 {
            dms.push(d);
            pms.push(p);
            fms.push(d + p);
            for (acc, v) in d_op_ms.iter_mut().zip(d_op) {
                acc.push(v);
            }
            for (acc, v) in p_op_ms.iter_mut().zip(p_op) {
                acc.push(v);
            }
        }
    }
    let meds = |v: Vec<Vec<f64>>| v.into_iter().map(|mut x| median(&mut x)).collect::<Vec<_>>();
    Ok(CoreTimes {
        depth_ms: median(&mut dms),
        pose_ms: median(&mut pms),
        frame_ms: median(&mut fms),
        op_ms: (meds(d_op_ms), meds(p_op_ms)),
        depth,
        field,
        motion,
    })
}

/// tract medians (depth ms, pose ms, frame ms) and the last depth map.
fn time_tract(
    depth_onnx: &[u8],
    pose_onnx: &[u8],
    spec: &NetSpec,
    frames: &[Vec<u8>; 3],
    n: usize,
) -> anyhow::Result<(f64, f64, f64, Vec<f32>)> {
    let (w, h) = (spec.width as usize, spec.height as usize);
    let td = TractNet::load(depth_onnx, 3, h, w)?;
    let tp = TractNet::load(pose_onnx, 9, h, w)?;
    let depth_in = frame_chw(&frames[1], w, h);
    let pose_in: Vec<f32> = frames.iter().flat_map(|f| frame_chw(f, w, h)).collect();
    let (mut dms, mut pms, mut fms) = (Vec::new(), Vec::new(), Vec::new());
    let mut depth = Vec::new();
    for run in 0..=n {
        let t = Instant::now();
        let mut out = td.run(&depth_in)?;
        let d = t.elapsed().as_secs_f64() * 1e3;
        let t = Instant::now();
        std::hint::black_box(tp.run(&pose_in)?);
        let p = t.elapsed().as_secs_f64() * 1e3;
        if run > 0 {
            dms.push(d);
            pms.push(p);
            fms.push(d + p);
        }
        depth = out.swap_remove(0);
    }
    Ok((median(&mut dms), median(&mut pms), median(&mut fms), depth))
}

fn bits(v: &[f32]) -> impl Iterator<Item = u32> + '_ {
    v.iter().map(|x| x.to_bits())
}

/// The preset, the network spec (`--size` applied) and the timed frames of
/// `args`, each checked.
fn bench_spec(args: &BenchArgs) -> CliResult<(Preset, NetSpec, usize)> {
    let preset = match args.preset.as_str() {
        "tiny" => Preset::Tiny,
        "edge" => Preset::Edge,
        "paper" => Preset::Paper,
        other => return Err(CliError::usage(format!("--preset {other:?}: expected tiny, edge or paper"))),
    };
    if !(1..=MAX_PARTS).contains(&args.threads) {
        return Err(CliError::usage(format!("--threads {}: must be 1 to {MAX_PARTS}", args.threads)));
    }
    let n = args.frames.unwrap_or(if preset == Preset::Tiny { 5 } else { 2 });
    if n == 0 {
        return Err(CliError::usage("--frames must be at least 1"));
    }
    let mut spec = NetSpec::preset(preset);
    if let Some((w, h)) = args.size {
        let (w, h) = (u16::try_from(w), u16::try_from(h));
        let (Ok(w), Ok(h)) = (w, h) else { return Err(CliError::usage("--size: at most 4096x4096")) };
        spec = spec.with_size(w, h);
    }
    Ok((preset, spec, n))
}

/// Writes `DIR/depth.onnx` and `DIR/pose.onnx`; their paths as JSON.
fn write_onnx(dir: &Path, depth: &[u8], pose: &[u8]) -> CliResult<serde_json::Value> {
    std::fs::create_dir_all(dir).map_err(|e| CliError::input(dir, format!("cannot create the ONNX directory: {e}")))?;
    let (dp, pp) = (dir.join("depth.onnx"), dir.join("pose.onnx"));
    for (p, b) in [(&dp, depth), (&pp, pose)] {
        write_atomic(p, b).map_err(|e| CliError::input(p, format!("cannot write the ONNX file: {e:#}")))?;
    }
    Ok(json!({ "depth": dp.display().to_string(), "pose": pp.display().to_string() }))
}

/// max |core − tract| / max(|tract|, 1e-6) over the depth map; NaN where
/// either is not finite (`f64::max` would hide a NaN).
fn max_rel_err(core: &[f32], tract: &[f32]) -> f64 {
    core.iter().zip(tract).fold(0.0f64, |m, (&c, &t)| {
        let e = ((c - t).abs() / t.abs().max(1e-6)) as f64;
        if e.is_nan() || m.is_nan() {
            f64::NAN
        } else {
            m.max(e)
        }
    })
}

/// Runs `dpvo bench`.
pub fn run(args: &BenchArgs) -> CliResult {
    let (preset, spec, n) = bench_spec(args)?;
    let (dprog, pprog) = match (Program::build(&spec, Net::Depth), Program::build(&spec, Net::Pose)) {
        (Ok(d), Ok(p)) => (d, p),
        (Err(e), _) | (_, Err(e)) => return Err(CliError::usage(format!("--size {}x{}: {e}", spec.width, spec.height))),
    };
    let (w, h) = (spec.width as usize, spec.height as usize);
    let par = if args.threads == 1 {
        Parallelism::SERIAL
    } else {
        Parallelism::new(args.threads, pool_threads).map_err(|e| CliError::usage(format!("--threads {}: {e}", args.threads)))?
    };

    // The flash image (8-byte aligned storage: the core reads f16 in place).
    let len = image_len(&spec).map_err(|e| CliError::internal(format!("image length: {e}")))?;
    let mut words = vec![0u64; len.div_ceil(8)];
    let bytes = &mut bytemuck::cast_slice_mut::<u64, u8>(&mut words)[..len];
    let k = Intrinsics { fx: w as f32 * 0.58, fy: w as f32 * 0.58, cx: w as f32 / 2.0, cy: h as f32 / 2.0 };
    write_image(&spec, k, random_weights(args.seed), bytes).map_err(|e| CliError::internal(format!("writing the image: {e}")))?;
    let img = FlashImage::new_checked(bytes).map_err(|e| CliError::internal(format!("the image fails its checks: {e}")))?;

    let mut rng = SplitMix64(args.seed ^ 0x00F4_A3E5);
    let mut frame = || (0..w * h * 3).map(|_| (rng.next_u64() >> 56) as u8).collect::<Vec<u8>>();
    let frames = [frame(), frame(), frame()];

    // ONNX of the same weights.
    let to_onnx = |prog: &Program, net: Net| -> CliResult<Vec<u8>> {
        let t = folded_from_image(&img, prog, net).map_err(CliError::internal)?;
        Ok(onnx_bytes(&onnx_model(&spec, net, &t).map_err(|e| CliError::internal(format!("ONNX export of {net:?}: {e}")))?))
    };
    let (depth_onnx, pose_onnx) = (to_onnx(&dprog, Net::Depth)?, to_onnx(&pprog, Net::Pose)?);
    let onnx_files = match &args.onnx_dir {
        Some(dir) => write_onnx(dir, &depth_onnx, &pose_onnx)?,
        None => serde_json::Value::Null,
    };

    let gflop_d = dprog.flops() as f64 / 1e9;
    let gflop_p = pprog.flops() as f64 / 1e9;
    let gflop = gflop_d + gflop_p;
    eprintln!(
        "dpvo bench: {} {}x{}, {:.3} GFLOP/frame (depth {:.3} + pose {:.3}), {} thread(s), {n} timed frame(s) after one warm-up",
        preset.name(),
        w,
        h,
        gflop,
        gflop_d,
        gflop_p,
        args.threads
    );

    eprintln!("dpvo bench: core, optimized kernels ({}) ...", Backend::fastest().name());
    let opt = time_core(&img, Backend::fastest(), par, &frames, n)?;
    eprintln!("dpvo bench: core, reference kernels ...");
    let reference = time_core(&img, Backend::reference(), par, &frames, n)?;
    eprintln!("dpvo bench: tract (f32, single-threaded) ...");
    let (tract_d, tract_p, tract_ms, tract_depth) = time_tract(&depth_onnx, &pose_onnx, &spec, &frames, n)?;
    eprintln!("dpvo bench: FMA peak on {} thread(s) ...", args.threads);
    let peak = peak::peak_gflops(args.threads);
    let peak512 = peak::peak_gflops_avx512(args.threads);

    let bit_exact = bits(&opt.depth).eq(bits(&reference.depth))
        && bits(&opt.field).eq(bits(&reference.field))
        && bits(&opt.motion).eq(bits(&reference.motion));
    if tract_depth.len() != opt.depth.len() {
        return Err(CliError::internal(format!("tract's depth has {} values, the core's {}", tract_depth.len(), opt.depth.len())));
    }
    let tract_err = max_rel_err(&opt.depth, &tract_depth);
    let nonfinite = |v: &[f32]| v.iter().filter(|x| !x.is_finite()).count();
    let (depth_min, depth_max) = opt.depth.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &d| (lo.min(d), hi.max(d)));

    let layers: Vec<LayerTime> = [("depth", &dprog, &opt.op_ms.0), ("pose", &pprog, &opt.op_ms.1)]
        .into_iter()
        .flat_map(|(net, prog, ms)| {
            prog.ops.iter().zip(ms.iter()).map(move |(op, &ms)| {
                let (kind, shape) = op_kind_shape(op);
                LayerTime { net, name: op.name().to_string(), kind, shape, flop: op.flops(), ms }
            })
        })
        .collect();
    let gf = |gflop: f64, ms: f64| gflop / (ms / 1e3);
    let conv_flop: f64 = layers.iter().filter(|l| l.kind == "conv").map(|l| l.flop as f64 / 1e9).sum();
    let conv_ms: f64 = layers.iter().filter(|l| l.kind == "conv").map(|l| l.ms).sum();
    let layer_json: Vec<serde_json::Value> = layers
        .iter()
        .map(|l| {
            let g = gf(l.flop as f64 / 1e9, l.ms);
            json!({
                "net": l.net, "name": l.name, "kind": l.kind, "shape": l.shape,
                "gflop": l.flop as f64 / 1e9, "ms": l.ms, "gflops": g, "pct_of_peak": 100.0 * g / peak.gflops,
            })
        })
        .collect();

    let core_gflops = gf(gflop, opt.frame_ms);
    let report = json!({
        "preset": preset.name(),
        "size": format!("{w}x{h}"),
        "threads": args.threads,
        "frames": n,
        "seed": args.seed,
        "gflop_per_frame": gflop,
        "gflop_depth": gflop_d,
        "gflop_pose": gflop_p,
        "core_ms_per_frame": opt.frame_ms,
        "core_depth_ms": opt.depth_ms,
        "core_pose_ms": opt.pose_ms,
        "core_gflops": core_gflops,
        "core_pct_of_peak": 100.0 * core_gflops / peak.gflops,
        "core_conv_gflops": gf(conv_flop, conv_ms),
        "core_ref_ms_per_frame": reference.frame_ms,
        "core_ref_depth_ms": reference.depth_ms,
        "core_ref_pose_ms": reference.pose_ms,
        "core_ref_gflops": gf(gflop, reference.frame_ms),
        "tract_ms_per_frame": tract_ms,
        "tract_depth_ms": tract_d,
        "tract_pose_ms": tract_p,
        "tract_gflops": gf(gflop, tract_ms),
        "tract_threads": 1,
        "peak_gflops": peak.gflops,
        "peak_isa": peak.isa.name(),
        "peak_gflops_avx512": peak512.map(|p| p.gflops),
        "opt_vs_ref_bit_exact": bit_exact,
        "tract_vs_core_depth_rel_err_max": tract_err,
        "core_depth_min": depth_min,
        "core_depth_max": depth_max,
        "core_depth_nonfinite": nonfinite(&opt.depth),
        "tract_depth_nonfinite": nonfinite(&tract_depth),
        "onnx": onnx_files,
        "layers": layer_json,
    });

    if args.json {
        println!("{}", serde_json::to_string_pretty(&report).map_err(|e| CliError::internal(format!("report JSON: {e}")))?);
    } else {
        print_human(&report, &layers, peak.gflops);
    }
    if !bit_exact {
        return Err(CliError::internal("the optimized kernels' outputs differ from the reference's"));
    }
    Ok(())
}

fn print_human(r: &serde_json::Value, layers: &[LayerTime], peak: f64) {
    let f = |k: &str| r[k].as_f64().unwrap_or(f64::NAN);
    println!(
        "dpvo bench: {} {} on {} thread(s), {:.3} GFLOP/frame, FMA peak {:.1} GFLOP/s ({})",
        r["preset"].as_str().unwrap_or(""),
        r["size"].as_str().unwrap_or(""),
        r["threads"],
        f("gflop_per_frame"),
        peak,
        r["peak_isa"].as_str().unwrap_or("")
    );
    println!();
    println!("| engine | ms/frame | depth ms | pose ms | GFLOP/s | % of peak | × core |");
    println!("|---|---:|---:|---:|---:|---:|---:|");
    let core = f("core_ms_per_frame");
    for (name, key, d, p) in [
        ("core (optimized)", "core_ms_per_frame", "core_depth_ms", "core_pose_ms"),
        ("core (reference)", "core_ref_ms_per_frame", "core_ref_depth_ms", "core_ref_pose_ms"),
        ("tract f32 (1 thread)", "tract_ms_per_frame", "tract_depth_ms", "tract_pose_ms"),
    ] {
        let ms = f(key);
        let g = f("gflop_per_frame") / (ms / 1e3);
        println!("| {name} | {ms:.2} | {:.2} | {:.2} | {g:.1} | {:.1} | {:.2} |", f(d), f(p), 100.0 * g / peak, ms / core);
    }
    println!();
    println!(
        "optimized vs reference bit-exact: {}; tract vs core depth max rel. err {:.2e}",
        r["opt_vs_ref_bit_exact"],
        f("tract_vs_core_depth_rel_err_max")
    );
    println!();
    println!("| net | op | kind | shape | MFLOP | ms | GFLOP/s | % of peak |");
    println!("|---|---|---|---|---:|---:|---:|---:|");
    for l in layers {
        let g = l.flop as f64 / 1e9 / (l.ms / 1e3);
        println!(
            "| {} | {} | {} | {} | {:.1} | {:.3} | {:.1} | {:.1} |",
            l.net,
            l.name,
            l.kind,
            l.shape,
            l.flop as f64 / 1e6,
            l.ms,
            g,
            100.0 * g / peak
        );
    }
}
