//! `dpvo export`: a briefly trained tiny run becomes a flash image that the
//! core accepts, that is byte-identical when exported again, and whose tensors
//! are the folded Burn weights rounded to f16; on the committed golden run
//! the core's reference kernels agree with the Burn models (f32, inference
//! mode) within the bounds of docs/design.md §5. Bad runs exit 2 naming the file.

mod train_common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use burn::tensor::{Device, Tensor};
use dpvo_core::graph::Net;
use dpvo_core::kernels::Backend;
use dpvo_core::{FlashImage, Frame};
use dpvo_trainer::commands::check::translation_rel_err_max;
use dpvo_trainer::commands::export::{export_run, parse_intrinsics, to_f16, ExportOptions};
use dpvo_trainer::datasets::kitti::Sequence;
use dpvo_trainer::learn::model::folded_tensors;
use dpvo_trainer::learn::train::data::frame_tensor;
use dpvo_trainer::learn::train::load_run;
use nalgebra::{Rotation3, Vector3};

const W: usize = 64;
const H: usize = 32;
const FRAMES: usize = 8;

/// The dataset root, the run (2 training steps) and its exported image.
struct Fixture {
    root: PathBuf,
    run: PathBuf,
    image: Vec<u8>,
    dir: PathBuf,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let (dir, root, run) = train_common::two_step_fixture("export_test", FRAMES);
        let out = dir.join("model.dpvo");
        let report = export_run(&run, &out, &ExportOptions::default()).expect("export");
        eprintln!("{}", report.text());
        let image = std::fs::read(&out).unwrap();
        assert_eq!(image.len(), report.bytes);
        Fixture { root, run, image, dir }
    })
}

/// A copy of `bytes` at a 2-byte aligned address (the core reads f16 in place).
struct Aligned {
    buf: Vec<u8>,
    off: usize,
    len: usize,
}

impl Aligned {
    fn new(bytes: &[u8]) -> Aligned {
        let mut buf = vec![0u8; bytes.len() + 1];
        let off = buf.as_ptr() as usize % 2;
        buf[off..off + bytes.len()].copy_from_slice(bytes);
        Aligned { buf, off, len: bytes.len() }
    }

    fn bytes(&self) -> &[u8] {
        &self.buf[self.off..self.off + self.len]
    }
}

#[test]
fn the_core_accepts_the_image_with_the_runs_spec_and_intrinsics() {
    let f = fixture();
    let a = Aligned::new(&f.image);
    let img = FlashImage::new_checked(a.bytes()).expect("the core accepts the export");
    let (config, _) = load_run(&f.run, &Device::flex()).unwrap();
    assert_eq!(*img.spec(), config.net_spec().unwrap());
    assert_eq!(*img.spec(), train_common::small_spec());
    // Intrinsics: the training sequence's calibration at network resolution,
    // in continuous coordinates (index coordinates + 0.5).
    let k = Sequence::open(&f.root, "00", (W as u32, H as u32)).unwrap().intrinsics();
    let got = img.intrinsics();
    assert_eq!((got.fx, got.fy), (k.fx as f32, k.fy as f32));
    assert_eq!((got.cx, got.cy), ((k.cx + 0.5) as f32, (k.cy + 0.5) as f32));
    assert!((got.cx - W as f32 / 2.0).abs() < 1e-3 && (got.cy - H as f32 / 2.0).abs() < 1e-3, "{got:?}");
}

#[test]
fn exporting_twice_gives_identical_bytes() {
    let f = fixture();
    let again = f.dir.join("again.dpvo");
    export_run(&f.run, &again, &ExportOptions::default()).unwrap();
    assert!(std::fs::read(&again).unwrap() == f.image, "second export differs");
    // No temporary file is left beside the image.
    let stray: Vec<_> =
        std::fs::read_dir(&f.dir).unwrap().filter_map(|e| e.ok()).filter(|e| e.file_name().to_string_lossy().ends_with(".tmp")).collect();
    assert!(stray.is_empty(), "{stray:?}");
}

#[test]
fn image_tensors_are_the_folded_weights_rounded_to_f16() {
    let f = fixture();
    let a = Aligned::new(&f.image);
    let img = FlashImage::new_checked(a.bytes()).unwrap();
    let (_, nets) = load_run(&f.run, &Device::flex()).unwrap();
    let mut n = 0;
    for (net, tensors) in
        [(Net::Depth, folded_tensors(&nets.depth.export_layers())), (Net::Pose, folded_tensors(&nets.pose.export_layers()))]
    {
        for (i, t) in tensors.iter().enumerate() {
            let stored = img.tensor(net, i).unwrap();
            assert_eq!(stored.len(), t.data.len(), "{}", t.name);
            for (k, (s, &v)) in stored.iter().zip(&t.data).enumerate() {
                assert_eq!(s.to_bits(), to_f16(v).to_bits(), "{}[{k}]: {v} stored as {s}", t.name);
                assert_eq!(s.to_bits(), half::f16::from_f32(v).to_bits(), "{}[{k}]", t.name);
            }
            n += 1;
        }
    }
    assert_eq!(n, img.tensor_count());
}

fn rel_errs(core: &[f32], reference: &[f32]) -> Vec<f64> {
    core.iter().zip(reference).map(|(&c, &r)| ((c as f64 - r as f64) / r as f64).abs()).collect()
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let i = ((p * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1;
    sorted[i]
}

fn rot_err_deg(a: [f32; 3], b: [f32; 3]) -> f64 {
    let r = |v: [f32; 3]| Rotation3::from_scaled_axis(Vector3::new(v[0] as f64, v[1] as f64, v[2] as f64));
    (r(a).inverse() * r(b)).angle().to_degrees()
}

fn norm(v: &[f32]) -> f64 {
    v.iter().map(|&x| (x as f64).powi(2)).sum::<f64>().sqrt()
}

/// Core (reference kernels, f16) against Burn (f32, inference mode).
#[derive(Debug)]
struct Agreement {
    depth_px: usize,
    depth_p50: f64,
    depth_p99: f64,
    depth_max: f64,
    rot_max_deg: f64,
    trans_rel_max: f64,
    smallest_t: f64,
    field_rel_max: f64,
}

impl Agreement {
    fn print(&self, what: &str) {
        eprintln!(
            "{what}: core (reference kernels, f16) vs Burn (f32): depth rel err p50 {:.3e} p99 {:.3e} max {:.3e} ({} px); \
             rotation max {:.3e} deg; translation rel max {:.3e} (smallest |t| {:.3e}); translation field max |diff|/max|t| {:.3e}",
            self.depth_p50,
            self.depth_p99,
            self.depth_max,
            self.depth_px,
            self.rot_max_deg,
            self.trans_rel_max,
            self.smallest_t,
            self.field_rel_max
        );
    }

    fn assert_bounds(&self) {
        assert!(self.depth_p99 <= 0.005, "depth rel err p99 {}", self.depth_p99);
        assert!(self.depth_max <= 0.02, "depth rel err max {}", self.depth_max);
        assert!(self.rot_max_deg <= 0.01, "rotation {} deg", self.rot_max_deg);
        assert!(self.trans_rel_max <= 0.005, "translation rel err {}", self.trans_rel_max);
    }
}

/// Runs DepthNet on `depth_frames` and PoseNet on the snippets centred on
/// `pose_centres` of `frames` (RGB8, network size) through the core and Burn.
fn agreement(image: &[u8], run: &Path, frames: &[Vec<u8>], depth_frames: &[usize], pose_centres: &[usize]) -> Agreement {
    let a = Aligned::new(image);
    let img = FlashImage::new_checked(a.bytes()).unwrap();
    let (w, h) = (img.spec().width as usize, img.spec().height as usize);
    let device = Device::flex();
    let (_, nets) = load_run(run, &device).unwrap(); // no autodiff: batch norm in inference form

    let mut arena = vec![0u8; dpvo_core::DepthNet::arena_bytes(&img) + 16];
    let mut dn = dpvo_core::DepthNet::new(&img, &mut arena).unwrap();
    dn.set_kernels(Backend::reference());
    let mut errs = Vec::new();
    for &i in depth_frames {
        let px = &frames[i];
        let mut core = vec![0f32; w * h];
        dn.run(Frame::Rgb(px), &mut core).unwrap();
        let burn: Vec<f32> = nets.depth.forward_images(frame_tensor(px, w, h, &device)).into_data().try_into_vec_as::<f32>().unwrap();
        assert!(core.iter().all(|d| d.is_finite() && *d > 0.0));
        errs.extend(rel_errs(&core, &burn));
    }
    errs.sort_by(f64::total_cmp);

    let mut arena = vec![0u8; dpvo_core::PoseNet::arena_bytes(&img) + 16];
    let mut pn = dpvo_core::PoseNet::new(&img, &mut arena).unwrap();
    pn.set_kernels(Backend::reference());
    let with_field = pn.has_field();
    let (mut rot_max, mut field_max, mut t_norm_min) = (0f64, 0f64, f64::INFINITY);
    let (mut core_t, mut burn_t) = (Vec::new(), Vec::new());
    for &i in pose_centres {
        let mut field = vec![0f32; 6 * w * h];
        let snippet = [Frame::Rgb(&frames[i - 1]), Frame::Rgb(&frames[i]), Frame::Rgb(&frames[i + 1])];
        let core = pn.run(snippet, with_field.then_some(&mut field[..])).unwrap();
        let t = |k: usize| frame_tensor(&frames[k], w, h, &device);
        let o = nets.pose.forward_images(t(i - 1), t(i), t(i + 1), with_field);
        let v = |x: Tensor<2>| -> Vec<f32> { x.into_data().try_into_vec_as::<f32>().unwrap() };
        for (s, m) in [core.prev, core.next].iter().enumerate() {
            let (r, tr) = (v(o.rot(s)), v(o.trans(s)));
            rot_max = rot_max.max(rot_err_deg(m.rotation, [r[0], r[1], r[2]]));
            core_t.push(m.translation);
            burn_t.push([tr[0], tr[1], tr[2]]);
            t_norm_min = t_norm_min.min(norm(&tr));
            if with_field {
                let bf: Vec<f32> = o.translation_field(s).into_data().try_into_vec_as::<f32>().unwrap();
                let cf = &field[3 * s * w * h..3 * (s + 1) * w * h];
                let scale = bf.iter().fold(0f32, |a, x| a.max(x.abs())) as f64;
                let diff = cf.iter().zip(&bf).fold(0f64, |a, (c, b)| a.max((c - b).abs() as f64));
                field_max = field_max.max(diff / scale);
            }
        }
    }
    Agreement {
        depth_px: errs.len(),
        depth_p50: percentile(&errs, 0.5),
        depth_p99: percentile(&errs, 0.99),
        depth_max: *errs.last().unwrap(),
        rot_max_deg: rot_max,
        // `dpvo check`'s figure: against max(|t|, median |t|).
        trans_rel_max: translation_rel_err_max(&core_t, &burn_t),
        smallest_t: t_norm_min,
        field_rel_max: field_max,
    }
}

/// On the committed golden run (fixed weights: a run trained here would be
/// another network on another CPU, `train_common::golden_run`).
#[test]
fn core_reference_kernels_agree_with_burn_within_the_bounds() {
    let f = fixture();
    let run = f.dir.join("golden-run");
    train_common::golden_run(&f.root, &run);
    let out = run.join("model.dpvo");
    export_run(&run, &out, &ExportOptions::default()).expect("export the golden run");
    let seq = Sequence::open(&f.root, "00", (W as u32, H as u32)).unwrap();
    let frames: Vec<Vec<u8>> = (0..FRAMES).map(|i| seq.frame_rgb8(i).unwrap()).collect();
    let a = agreement(&std::fs::read(&out).unwrap(), &run, &frames, &[0, 2, 4, 6], &[1, 3, 5]);
    a.print("golden 3-step run");
    a.assert_bounds();
}

/// The same on a real run: `DPVO_EXPORT_RUN=RUN [DPVO_EXPORT_DATA=DIR]
/// cargo test -p dpvo-trainer --test export -- --ignored` (the run's first
/// training sequence, frames 0..8; DIR replaces the config's data root).
#[test]
#[ignore = "needs DPVO_EXPORT_RUN"]
fn a_given_run_agrees_within_the_bounds() {
    let run = PathBuf::from(std::env::var("DPVO_EXPORT_RUN").expect("DPVO_EXPORT_RUN"));
    let data = std::env::var("DPVO_EXPORT_DATA").ok().map(PathBuf::from);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("model.dpvo");
    let r = export_run(&run, &out, &ExportOptions { data: data.clone(), ..Default::default() }).unwrap();
    eprintln!("{}", r.text());
    let (config, _) = load_run(&run, &Device::flex()).unwrap();
    let spec = config.net_spec().unwrap();
    let seq =
        Sequence::open(data.as_deref().unwrap_or(&config.data), &config.sequences[0], (spec.width as u32, spec.height as u32)).unwrap();
    let frames: Vec<Vec<u8>> = (0..8.min(seq.len())).map(|i| seq.frame_rgb8(i).unwrap()).collect();
    let a = agreement(&std::fs::read(&out).unwrap(), &run, &frames, &[0, 3, 6], &[1, 4, 6]);
    a.print(&run.display().to_string());
    a.assert_bounds();
}

#[test]
fn intrinsics_override() {
    let f = fixture();
    let k = parse_intrinsics("50, 51,32.5,16").unwrap();
    assert!(parse_intrinsics("1,2,3").is_err() && parse_intrinsics("0,2,3,4").is_err() && parse_intrinsics("a,2,3,4").is_err());
    let out = f.dir.join("k.dpvo");
    let r = export_run(&f.run, &out, &ExportOptions { intrinsics: Some(k), ..Default::default() }).unwrap();
    assert_eq!(r.intrinsics.source, "--intrinsics");
    let a = Aligned::new(&std::fs::read(&out).unwrap());
    assert_eq!(FlashImage::new_checked(a.bytes()).unwrap().intrinsics(), k);
    // A wrong dataset root is bad input naming the missing sequence directory;
    // the right one (--data) gives the default export's bytes.
    let wrong = f.dir.join("elsewhere");
    let e = export_run(&f.run, &out, &ExportOptions { data: Some(wrong.clone()), ..Default::default() }).unwrap_err();
    assert_eq!(e.exit_code(), 2);
    assert!(e.to_string().contains(wrong.join("sequences").join("00").to_str().unwrap()), "{e}");
    export_run(&f.run, &out, &ExportOptions { data: Some(f.root.clone()), ..Default::default() }).unwrap();
    assert!(std::fs::read(&out).unwrap() == f.image);
}

fn dpvo(args: &[&str]) -> (i32, String, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_dpvo")).args(args).output().unwrap();
    (o.status.code().unwrap_or(-1), String::from_utf8_lossy(&o.stdout).into_owned(), String::from_utf8_lossy(&o.stderr).into_owned())
}

#[test]
fn cli_json_report_and_same_bytes() {
    let f = fixture();
    let out = f.dir.join("cli.dpvo");
    let (code, stdout, stderr) = dpvo(&["export", "--run", f.run.to_str().unwrap(), "--out", out.to_str().unwrap(), "--json"]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stderr.contains("quantisation to f16"), "{stderr}");
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).expect("one JSON object on stdout");
    assert_eq!(stdout.trim().lines().count(), 1);
    for key in ["bytes", "crc32", "intrinsics", "depth", "pose", "quantisation", "flagged_tensors", "handling"] {
        assert!(v.get(key).is_some(), "key {key} missing: {v}");
    }
    for key in ["overflow", "underflow_to_zero", "underflow_to_subnormal", "lost_precision", "max_rel_err_normal"] {
        assert!(v["quantisation"].get(key).is_some(), "quantisation.{key} missing");
    }
    assert_eq!(v["bytes"].as_u64().unwrap() as usize, f.image.len());
    assert!(std::fs::read(&out).unwrap() == f.image, "the CLI's export differs from the library's");
    // Two Adam steps at lr 2e-3 move a log-scale by at most 4e-3: the learned
    // scales are still within 0.5 % of their start, 0.01.
    for key in ["rotation", "translation"] {
        let s = v["motion_scales"][key].as_f64().unwrap_or_else(|| panic!("motion_scales.{key} missing: {v}"));
        assert!((s / 0.01 - 1.0).abs() < 5e-3, "motion_scales.{key} = {s}");
    }
    assert!(stderr.contains("PoseNet learned output scales"), "{stderr}");
}

#[test]
fn missing_run_or_checkpoint_exits_2_naming_the_path() {
    let f = fixture();
    let out = f.dir.join("never.dpvo");
    // No run directory.
    let missing = f.dir.join("no-such-run");
    let (code, _, stderr) = dpvo(&["export", "--run", missing.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains(missing.to_str().unwrap()), "{stderr}");
    // A run directory with its config but no checkpoint.
    let bare = f.dir.join("bare-run");
    std::fs::create_dir_all(&bare).unwrap();
    std::fs::copy(f.run.join("config.json"), bare.join("config.json")).unwrap();
    let (code, _, stderr) = dpvo(&["export", "--run", bare.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains(bare.join("checkpoint.bin").to_str().unwrap()), "{stderr}");
    // A corrupt checkpoint.
    std::fs::write(bare.join("checkpoint.bin"), b"not a checkpoint").unwrap();
    let (code, _, stderr) = dpvo(&["export", "--run", bare.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains(bare.join("checkpoint.bin").to_str().unwrap()), "{stderr}");
    // A real checkpoint with one bit flipped in its weights, then one cut short:
    // the checksum refuses both.
    let good = std::fs::read(f.run.join("checkpoint.bin")).unwrap();
    let mut flipped = good.clone();
    flipped[good.len() / 2] ^= 0x10;
    for (what, bytes) in [("flipped", &flipped[..]), ("truncated", &good[..good.len() - 100])] {
        std::fs::write(bare.join("checkpoint.bin"), bytes).unwrap();
        let (code, _, stderr) = dpvo(&["export", "--run", bare.to_str().unwrap(), "--out", out.to_str().unwrap()]);
        assert_eq!(code, 2, "{what}: {stderr}");
        assert!(stderr.contains(bare.join("checkpoint.bin").to_str().unwrap()) && stderr.contains("CRC-32"), "{what}: {stderr}");
    }
    // Bad --intrinsics.
    let (code, _, stderr) = dpvo(&["export", "--run", f.run.to_str().unwrap(), "--out", out.to_str().unwrap(), "--intrinsics", "1,2"]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("--intrinsics"), "{stderr}");
    assert!(!out.exists());
}

/// The largest distance between corresponding positions, over the poses.
fn max_position_gap(a: &[nalgebra::Matrix4<f64>], b: &[nalgebra::Matrix4<f64>]) -> f64 {
    a.iter().zip(b).map(|(a, b)| (a.fixed_view::<3, 1>(0, 3) - b.fixed_view::<3, 1>(0, 3)).norm()).fold(0.0, f64::max)
}

/// A run whose config has `pose_mirror_average` exports an image with the
/// flag (nothing else differs), and the core's pipeline on it follows the
/// mirror-averaged trajectory that validation computes in Burn, not the plain
/// one: what was validated is what runs.
#[test]
fn a_mirror_averaged_run_exports_the_flag_and_the_core_follows_its_validation() {
    use dpvo_core::pipeline::VoPipeline;
    use dpvo_trainer::learn::train::data::LoadedSequence;
    use dpvo_trainer::learn::train::validate::{path_length, predict_trajectory};
    let f = fixture();
    let run = f.dir.join("run-mirror");
    std::fs::create_dir_all(&run).unwrap();
    std::fs::copy(f.run.join("checkpoint.bin"), run.join("checkpoint.bin")).unwrap();
    let mut config: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(f.run.join("config.json")).unwrap()).unwrap();
    config["pose_mirror_average"] = serde_json::Value::Bool(true);
    std::fs::write(run.join("config.json"), config.to_string()).unwrap();

    let out = f.dir.join("mirror.dpvo");
    let r = export_run(&run, &out, &ExportOptions::default()).unwrap();
    assert!(r.mirror_average && r.text().contains("mirror-averaged"), "{}", r.text());
    let bytes = std::fs::read(&out).unwrap();
    assert_eq!(bytes.len(), f.image.len());
    let changed: Vec<usize> = (0..bytes.len()).filter(|&i| bytes[i] != f.image[i]).collect();
    assert!(changed.iter().all(|i| (6..8).contains(i) || (16..20).contains(i)), "only flags and CRC differ: {changed:?}");
    let aligned = Aligned::new(&bytes);
    let img = FlashImage::new_checked(aligned.bytes()).unwrap();
    assert!(img.pose_mirror_average());

    let seq = LoadedSequence::load(&f.root, "00", (W as u32, H as u32)).unwrap();
    let mut arena = vec![0u8; VoPipeline::arena_layout(&img).total() + 1];
    let mut vo = VoPipeline::new(&img, &mut arena).unwrap();
    let mut depth = vec![0f32; W * H];
    let mut core = vec![];
    for frame in &seq.frames {
        core.extend(vo.push_frame(Some(frame), &mut depth).unwrap().poses);
    }
    core.extend(vo.finish());
    let core: Vec<_> = core.iter().map(|p| p.pose.to_homogeneous()).collect();

    let device = Device::flex();
    let (_, nets) = load_run(&run, &device).unwrap();
    let averaged = predict_trajectory(&nets, &seq, &device, true);
    let plain = predict_trajectory(&nets, &seq, &device, false);
    let path = path_length(&averaged);
    let to_averaged = max_position_gap(&core, &averaged) / path;
    let to_plain = max_position_gap(&core, &plain) / path;
    eprintln!("core vs Burn, share of the path: mirror-averaged {to_averaged:.2e}, plain {to_plain:.2e}");
    assert!(to_averaged < 5e-3, "the core drifts {to_averaged:e} of the path from Burn's mirror-averaged trajectory");
    assert!(to_plain > 10.0 * to_averaged, "plain and averaged trajectories are too close ({to_plain:e}) for the test to tell them apart");
}
