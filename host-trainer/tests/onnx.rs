//! `dpvo export --onnx`: a briefly trained tiny run as two ONNX files that
//! tract (tract-onnx) loads and runs, agreeing with the Burn models (f32,
//! inference mode) within 1e-4 (max |tract − burn| / max |burn| per output
//! quantity); deterministic bytes; f32 weights equal to the folded ones.

mod train_common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use burn::tensor::{Device, Tensor};
use dpvo_core::graph::Net;
use dpvo_core::spec::UpsampleMode;
use dpvo_trainer::commands::check::rel_err_max_abs;
use dpvo_trainer::datasets::kitti::Sequence;
use dpvo_trainer::deploy::onnx_export::{frame_chw, names, onnx_bytes, onnx_model, onnx_paths, TractNet, OPSET};
use dpvo_trainer::learn::model::{folded_tensors, DepthNet, PoseNet};
use dpvo_trainer::learn::train::data::frame_tensor;
use dpvo_trainer::learn::train::load_run;
use prost::Message;
use tract_onnx::pb::ModelProto;

const W: usize = 64;
const H: usize = 32;
const FRAMES: usize = 6;

struct Fixture {
    root: PathBuf,
    run: PathBuf,
    dir: PathBuf,
    depth_onnx: Vec<u8>,
    pose_onnx: Vec<u8>,
}

fn dpvo(args: &[&str]) -> (i32, String, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_dpvo")).args(args).output().unwrap();
    (o.status.code().unwrap_or(-1), String::from_utf8_lossy(&o.stdout).into_owned(), String::from_utf8_lossy(&o.stderr).into_owned())
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let (dir, root, run) = train_common::two_step_fixture("onnx_test", FRAMES);
        let out = dir.join("model.dpvo");
        let onnx = dir.join("model.onnx");
        let (code, stdout, stderr) =
            dpvo(&["export", "--run", run.to_str().unwrap(), "--out", out.to_str().unwrap(), "--onnx", onnx.to_str().unwrap(), "--json"]);
        assert_eq!(code, 0, "{stderr}");
        eprintln!("{stderr}");
        let v: serde_json::Value = serde_json::from_str(stdout.trim()).expect("one JSON object");
        let (dp, pp) = onnx_paths(&onnx);
        assert_eq!(v["onnx"]["depth"].as_str().unwrap(), dp.to_str().unwrap());
        assert_eq!(v["onnx"]["pose"].as_str().unwrap(), pp.to_str().unwrap());
        assert!(!onnx.exists(), "the given name itself is not written");
        Fixture { root, run, dir, depth_onnx: std::fs::read(dp).unwrap(), pose_onnx: std::fs::read(pp).unwrap() }
    })
}

#[test]
fn files_are_named_beside_the_given_path() {
    assert_eq!(onnx_paths(Path::new("out/model.onnx")), (PathBuf::from("out/model.depth.onnx"), PathBuf::from("out/model.pose.onnx")));
    assert_eq!(onnx_paths(Path::new("model")), (PathBuf::from("model.depth.onnx"), PathBuf::from("model.pose.onnx")));
}

#[test]
fn exporting_twice_gives_identical_bytes_equal_to_the_in_memory_model() {
    let f = fixture();
    let onnx = f.dir.join("again.onnx");
    let out = f.dir.join("again.dpvo");
    let (code, _, stderr) =
        dpvo(&["export", "--run", f.run.to_str().unwrap(), "--out", out.to_str().unwrap(), "--onnx", onnx.to_str().unwrap()]);
    assert_eq!(code, 0, "{stderr}");
    let (dp, pp) = onnx_paths(&onnx);
    assert!(std::fs::read(dp).unwrap() == f.depth_onnx, "DepthNet ONNX differs between exports");
    assert!(std::fs::read(pp).unwrap() == f.pose_onnx, "PoseNet ONNX differs between exports");
    let (config, nets) = load_run(&f.run, &Device::flex()).unwrap();
    let (d, p) = dpvo_trainer::deploy::onnx_export::run_onnx_bytes(&config.net_spec().unwrap(), &nets).unwrap();
    assert!(d == f.depth_onnx && p == f.pose_onnx);
}

#[test]
fn models_declare_opset_io_and_hold_the_folded_f32_weights() {
    let f = fixture();
    let (_, nets) = load_run(&f.run, &Device::flex()).unwrap();
    for (bytes, net, input, outputs) in [
        (&f.depth_onnx, Net::Depth, names::DEPTH_INPUT, vec![names::DEPTH_OUTPUT]),
        (&f.pose_onnx, Net::Pose, names::POSE_INPUT, vec![names::POSE_MOTION, names::POSE_FIELD]),
    ] {
        let m = ModelProto::decode(&bytes[..]).expect("valid protobuf");
        assert!(m.opset_import.iter().any(|o| o.domain.is_empty() && o.version >= 13 && o.version == OPSET));
        let g = m.graph.as_ref().unwrap();
        assert_eq!(g.input.iter().map(|i| i.name.as_str()).collect::<Vec<_>>(), vec![input]);
        assert_eq!(g.output.iter().map(|o| o.name.as_str()).collect::<Vec<_>>(), outputs);
        let folded = match net {
            Net::Depth => folded_tensors(&nets.depth.export_layers()),
            Net::Pose => folded_tensors(&nets.pose.export_layers()),
        };
        for t in &folded {
            let init = g.initializer.iter().find(|i| i.name == t.name).unwrap_or_else(|| panic!("{} missing", t.name));
            assert_eq!(init.data_type, 1, "{} is not FLOAT", t.name);
            assert_eq!(init.dims, t.dims.iter().map(|&d| d as i64).collect::<Vec<_>>(), "{}", t.name);
            let vals: Vec<f32> = init.raw_data.chunks_exact(4).map(|b| f32::from_le_bytes(b.try_into().unwrap())).collect();
            assert!(vals.iter().zip(&t.data).all(|(a, b)| a.to_bits() == b.to_bits()), "{}: not the folded f32 values", t.name);
        }
    }
}

fn frames(f: &Fixture) -> Vec<Vec<u8>> {
    let seq = Sequence::open(&f.root, "00", (W as u32, H as u32)).unwrap();
    (0..FRAMES).map(|i| seq.frame_rgb8(i).unwrap()).collect()
}

fn v<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_into_vec_as::<f32>().unwrap()
}

/// tract on the ONNX bytes vs the Burn models on `frames`: the max over output
/// quantities of `max |tract − burn| / max |burn|`.
fn tract_vs_burn(depth_onnx: &[u8], pose_onnx: &[u8], depth: &DepthNet, pose: &PoseNet, frames: &[Vec<u8>], w: usize, h: usize) -> f64 {
    let device = Device::flex();
    let td = TractNet::load(depth_onnx, 3, h, w).expect("tract loads the DepthNet ONNX");
    let tp = TractNet::load(pose_onnx, 9, h, w).expect("tract loads the PoseNet ONNX");
    let with_field = pose.field.is_some();
    let mut worst = 0f64;
    for px in frames {
        let burn = v(depth.forward_images(frame_tensor(px, w, h, &device)));
        let out = td.run(&frame_chw(px, w, h)).unwrap();
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].len(), w * h);
        assert!(burn.iter().all(|d| *d > 0.0));
        worst = worst.max(rel_err_max_abs(&out[0], &burn));
    }
    let hw = w * h;
    for c in 1..frames.len() - 1 {
        let t = |k: usize| frame_tensor(&frames[k], w, h, &device);
        let o = pose.forward_images(t(c - 1), t(c), t(c + 1), with_field);
        let motion = [v(o.rot(0)), v(o.trans(0)), v(o.rot(1)), v(o.trans(1))].concat();
        let input: Vec<f32> = [c - 1, c, c + 1].iter().flat_map(|&k| frame_chw(&frames[k], w, h)).collect();
        let out = tp.run(&input).unwrap();
        assert_eq!(out.len(), 1 + with_field as usize);
        assert_eq!(out[0].len(), 12);
        for q in 0..4 {
            worst = worst.max(rel_err_max_abs(&out[0][3 * q..3 * q + 3], &motion[3 * q..3 * q + 3]));
        }
        if with_field {
            let field = v(Tensor::cat(vec![o.delta.unwrap(), o.mask_logits.unwrap()], 1));
            assert_eq!(out[1].len(), 8 * hw);
            for ch in 0..8 {
                worst = worst.max(rel_err_max_abs(&out[1][ch * hw..(ch + 1) * hw], &field[ch * hw..(ch + 1) * hw]));
            }
        }
    }
    worst
}

#[test]
fn tract_loads_both_files_and_agrees_with_burn() {
    let f = fixture();
    let (_, nets) = load_run(&f.run, &Device::flex()).unwrap(); // inference mode
    let err = tract_vs_burn(&f.depth_onnx, &f.pose_onnx, &nets.depth, &nets.pose, &frames(f), W, H);
    eprintln!("2-step run: tract vs Burn max rel. error {err:.3e}");
    assert!(err <= 1e-4, "tract vs Burn {err}");
}

#[test]
fn bilinear_upsampling_and_no_residual_field_export_too() {
    let f = fixture();
    let mut spec = train_common::small_spec();
    spec.upsample = UpsampleMode::Bilinear;
    spec.residual_field = false;
    let device = Device::flex();
    let (depth, pose) = (DepthNet::new(&spec, &device), PoseNet::new(&spec, &device));
    let d = onnx_bytes(&onnx_model(&spec, Net::Depth, &folded_tensors(&depth.export_layers())).unwrap());
    let p = onnx_bytes(&onnx_model(&spec, Net::Pose, &folded_tensors(&pose.export_layers())).unwrap());
    let err = tract_vs_burn(&d, &p, &depth, &pose, &frames(f)[..3], W, H);
    eprintln!("random bilinear net: tract vs Burn max rel. error {err:.3e}");
    assert!(err <= 1e-4, "tract vs Burn {err}");
}
