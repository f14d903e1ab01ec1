//! `dpvo export ... --onnx model.onnx`: the folded networks as ONNX, for ONNX
//! Runtime, TensorRT or tract, and the tract f32 reference of `dpvo check`.
//!
//! # Files
//! `--onnx PATH` writes **two** files beside `PATH`: a trailing `.onnx` is
//! removed and `.depth.onnx` / `.pose.onnx` appended (`out/model.onnx` →
//! `out/model.depth.onnx`, `out/model.pose.onnx`; `out/model` → the same).
//! See [`onnx_paths`].
//!
//! # Format
//! - ONNX IR version 8, default domain opset [`OPSET`] (17), encoded with
//!   `prost` from tract-onnx's ONNX protobuf types (`tract_onnx::pb`).
//!   The same run exported twice gives byte-identical files (nothing
//!   time- or address-dependent is written).
//! - **Weights are f32**: the folded values (batch norm and PoseNet's learned
//!   output scales folded in, [`crate::learn::model::ExportLayer::fold`]) *before* the
//!   flash image's f16 rounding. The ONNX model is the full-precision
//!   reference of the trained network (tract on it must agree with Burn to
//!   1e-4, which f16-rounded weights, at ~5e-4 relative each, could not); users
//!   who want f16 let their runtime convert.
//! - The graph is generated from the core's layer program
//!   ([`dpvo_core::graph::Program::build`]) — the ops and the tensor order the
//!   device runs — and not from the Burn modules, so tract on this file is an
//!   independent check of both the Burn mirror and the folding.
//!
//! # Inputs and outputs (batch dimension `N` symbolic)
//! - Inputs are **images in `[0, 1]`**: f32 NCHW, `u8 / 255`; the spec's
//!   normalisation `(x − input_mean) / input_std` is the first two ops (`Sub`,
//!   `Div`), so users feed images directly.
//!   - DepthNet: `image` `[N, 3, H, W]` (RGB).
//!   - PoseNet: `frames` `[N, 9, H, W]`: three RGB frames concatenated in
//!     channel order **previous, target, next** (channels 0–2, 3–5, 6–8), as
//!     the core's `PoseNet::run([prev, target, next])`.
//! - Outputs:
//!   - DepthNet: `depth` `[N, 1, H, W]`, network units:
//!     `softplus(ℓ) · depth_scale + depth_offset`.
//!   - PoseNet: `motion` `[N, 12]`, the spatial mean of the head: `r0` prev
//!     (0–2), `t0` prev (3–5), `r0` next (6–8), `t0` next (9–11); each is
//!     `T_{target→source}` (`X_s = R(r0)·X_t + t0`, `r0` an so(3) rotation
//!     vector in radians), as `dpvo_core::Motion`.
//!   - PoseNet with the residual decoder (`spec.residual_field`): also `field`
//!     `[N, 8, H, W]`: δt prev (0–2), δt next (3–5), mask logits prev (6),
//!     next (7); the translation field is `t(x, y) = t0 + σ(m(x, y))·δt(x, y)`.
//!
//! # Op mapping (core program → ONNX)
//! Conv → `Conv` (OIHW, pads `k/2`, output `ceil(in/s)`; a two-input conv is
//! `Concat([x ; skip], axis 1)` first; the residual is an `Add`), then the
//! activation (`Relu`, `Elu`, `Sigmoid`, or `Softplus` · scale + offset);
//! max pooling → `MaxPool`; 2× upsampling → `Resize` (nearest: `asymmetric`
//! coordinates with `floor`; bilinear: `half_pixel`); a DE module →
//! `GlobalAveragePool`/`GlobalMaxPool` → `Flatten` → shared `Gemm`-`Relu`-`Gemm`
//! MLP → `Add` → `Sigmoid` → `Unsqueeze` → `Mul`, then `ReduceMean`/`ReduceMax`
//! over channels → `Concat` → 7×7 `Conv` → `Sigmoid` → `Mul`. Initializers are
//! named as the core's tensors (`depth.enc.stem.weight`, …).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use burn::tensor::Device;
use dpvo_core::graph::{BufId, Net, Op, Program};
use dpvo_core::kernels::{Activation, PoolKind, ResizeMode};
use dpvo_core::NetSpec;
use prost::Message;
use serde::Serialize;
use tract_onnx::pb::{
    attribute_proto::AttributeType, tensor_proto::DataType, tensor_shape_proto, type_proto, AttributeProto, GraphProto, ModelProto,
    NodeProto, OperatorSetIdProto, StringStringEntryProto, TensorProto, TensorShapeProto, TypeProto, ValueInfoProto,
};

use crate::atomic_write::write_atomic;
use crate::cli_error::{CliError, CliResult};
use crate::learn::model::{check_against_program, folded_tensors, FoldedTensor};
use crate::learn::train::load_run;

/// ONNX IR version written.
pub const IR_VERSION: i64 = 8;
/// Default-domain operator set written (≥ 13: `Resize` with `roi`/`scales`
/// inputs, `Unsqueeze` with an axes input; < 18: reductions take `axes` as an
/// attribute).
pub const OPSET: i64 = 17;

/// Graph input / output names.
pub mod names {
    /// DepthNet input `[N, 3, H, W]`, images in `[0, 1]`.
    pub const DEPTH_INPUT: &str = "image";
    /// DepthNet output `[N, 1, H, W]`.
    pub const DEPTH_OUTPUT: &str = "depth";
    /// PoseNet input `[N, 9, H, W]`: prev, target, next in `[0, 1]`.
    pub const POSE_INPUT: &str = "frames";
    /// PoseNet head mean `[N, 12]`.
    pub const POSE_MOTION: &str = "motion";
    /// PoseNet residual field `[N, 8, H, W]`.
    pub const POSE_FIELD: &str = "field";
}

/// `PATH` → (`PATH.depth.onnx`, `PATH.pose.onnx`), a trailing `.onnx` removed.
pub fn onnx_paths(given: &Path) -> (PathBuf, PathBuf) {
    let s = given.as_os_str().to_string_lossy();
    let stem = s.strip_suffix(".onnx").unwrap_or(&s);
    (PathBuf::from(format!("{stem}.depth.onnx")), PathBuf::from(format!("{stem}.pose.onnx")))
}

fn attr_ints(name: &str, v: &[i64]) -> AttributeProto {
    AttributeProto { name: name.into(), r#type: AttributeType::Ints as i32, ints: v.to_vec(), ..Default::default() }
}

fn attr_int(name: &str, v: i64) -> AttributeProto {
    AttributeProto { name: name.into(), r#type: AttributeType::Int as i32, i: v, ..Default::default() }
}

fn attr_float(name: &str, v: f32) -> AttributeProto {
    AttributeProto { name: name.into(), r#type: AttributeType::Float as i32, f: v, ..Default::default() }
}

fn attr_str(name: &str, v: &str) -> AttributeProto {
    AttributeProto { name: name.into(), r#type: AttributeType::String as i32, s: v.as_bytes().to_vec(), ..Default::default() }
}

fn f32_tensor(name: &str, dims: &[usize], data: &[f32]) -> TensorProto {
    TensorProto {
        name: name.into(),
        dims: dims.iter().map(|&d| d as i64).collect(),
        data_type: DataType::Float as i32,
        raw_data: data.iter().flat_map(|v| v.to_le_bytes()).collect(),
        ..Default::default()
    }
}

fn i64_tensor(name: &str, data: &[i64]) -> TensorProto {
    TensorProto {
        name: name.into(),
        dims: vec![data.len() as i64],
        data_type: DataType::Int64 as i32,
        raw_data: data.iter().flat_map(|v| v.to_le_bytes()).collect(),
        ..Default::default()
    }
}

/// A float tensor value `[N, dims…]` with the batch dimension symbolic.
fn value_info(name: &str, dims: &[usize], doc: &str) -> ValueInfoProto {
    let mut dim = vec![tensor_shape_proto::Dimension {
        denotation: String::new(),
        value: Some(tensor_shape_proto::dimension::Value::DimParam("N".into())),
    }];
    dim.extend(dims.iter().map(|&d| tensor_shape_proto::Dimension {
        denotation: String::new(),
        value: Some(tensor_shape_proto::dimension::Value::DimValue(d as i64)),
    }));
    ValueInfoProto {
        name: name.into(),
        r#type: Some(TypeProto {
            denotation: String::new(),
            value: Some(type_proto::Value::TensorType(type_proto::Tensor {
                elem_type: DataType::Float as i32,
                shape: Some(TensorShapeProto { dim }),
            })),
        }),
        doc_string: doc.into(),
    }
}

/// Builds the graph node by node.
struct GraphBuilder {
    nodes: Vec<NodeProto>,
    init: Vec<TensorProto>,
    /// Current value name of each core buffer.
    bufs: HashMap<BufId, String>,
    /// Counter for unique value and node names.
    n: usize,
}

impl GraphBuilder {
    fn node(&mut self, op: &str, name: &str, inputs: &[&str], attrs: Vec<AttributeProto>) -> String {
        self.n += 1;
        let out = format!("{name}/{}_{}", op, self.n);
        self.nodes.push(NodeProto {
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: vec![out.clone()],
            name: out.clone(),
            op_type: op.into(),
            domain: String::new(),
            attribute: attrs,
            doc_string: String::new(),
        });
        out
    }

    fn constant_f32(&mut self, name: &str, v: f32) -> String {
        self.init.push(f32_tensor(name, &[], &[v]));
        name.to_string()
    }

    fn buf(&self, b: BufId) -> Result<String, String> {
        self.bufs.get(&b).cloned().ok_or_else(|| format!("buffer {b} read before it is written"))
    }

    fn activation(&mut self, name: &str, x: String, act: Activation) -> String {
        match act {
            Activation::None => x,
            Activation::Relu => self.node("Relu", name, &[&x], vec![]),
            Activation::Elu(a) => self.node("Elu", name, &[&x], vec![attr_float("alpha", a)]),
            Activation::Sigmoid => self.node("Sigmoid", name, &[&x], vec![]),
            Activation::Softplus { scale, offset } => {
                let s = self.node("Softplus", name, &[&x], vec![]);
                let sc = self.constant_f32(&format!("{name}.softplus_scale"), scale);
                let of = self.constant_f32(&format!("{name}.softplus_offset"), offset);
                let m = self.node("Mul", name, &[&s, &sc], vec![]);
                self.node("Add", name, &[&m, &of], vec![])
            }
        }
    }
}

/// Checks that symmetric padding `pad` gives the core's output size.
fn conv_out(n: u16, k: u8, s: u8, pad: u8) -> u16 {
    ((n as i32 + 2 * pad as i32 - k as i32) / s as i32 + 1) as u16
}

/// The ONNX model of `net` for `spec` with the folded f32 `tensors` (in
/// [`Program`] order, as [`folded_tensors`] lists them).
pub fn onnx_model(spec: &NetSpec, net: Net, tensors: &[FoldedTensor]) -> Result<ModelProto, String> {
    build_model(spec, net, tensors, false).map(|(m, _)| m)
}

/// One op's output exposed as an extra graph output by [`onnx_model_probed`].
#[derive(Debug, Clone, PartialEq)]
pub struct Probe {
    /// Index of the op in the core's [`Program`].
    pub op: usize,
    /// The op's layer name (`maxpool`, `upsample` for those ops).
    pub layer: String,
    /// The core buffer the op writes (read it after op `op` runs).
    pub buf: BufId,
    /// Its shape `[C, H, W]`.
    pub dims: [usize; 3],
    /// Index of the graph output that holds it.
    pub output: usize,
}

/// [`onnx_model`] with every op's output as an extra graph output, after the
/// regular ones and in op order (for per-layer comparisons with the core).
pub fn onnx_model_probed(spec: &NetSpec, net: Net, tensors: &[FoldedTensor]) -> Result<(ModelProto, Vec<Probe>), String> {
    build_model(spec, net, tensors, true)
}

fn build_model(spec: &NetSpec, net: Net, tensors: &[FoldedTensor], probe: bool) -> Result<(ModelProto, Vec<Probe>), String> {
    let program = Program::build(spec, net).map_err(|e| format!("building the core program: {e:?}"))?;
    check_against_program(tensors, &program)?;
    let (h, w) = (spec.height as usize, spec.width as usize);
    let mut g = GraphBuilder { nodes: Vec::new(), init: Vec::new(), bufs: HashMap::new(), n: 0 };
    for t in tensors {
        g.init.push(f32_tensor(&t.name, &t.dims, &t.data));
    }
    let tname = |i: u16| tensors[i as usize].name.clone();

    let (input_name, cin) = match net {
        Net::Depth => (names::DEPTH_INPUT, 3usize),
        Net::Pose => (names::POSE_INPUT, 9usize),
    };
    // Normalisation: (x − mean) / std, as the core's `normalise_into`.
    let mean = g.constant_f32("input_mean", spec.input_mean);
    let std = g.constant_f32("input_std", spec.input_std);
    let x = g.node("Sub", "input", &[input_name, &mean], vec![]);
    let x = g.node("Div", "input", &[&x, &std], vec![]);
    g.bufs.insert(program.input, x);

    let pose = program.pose;
    let mut motion = None;
    let mut probes: Vec<(Probe, String)> = Vec::new();
    for (k, op) in program.ops.iter().enumerate() {
        match *op {
            Op::Conv { p, src, residual, out, weight, name } => {
                let name = name.to_string();
                if p.kh != p.kw || p.sh != p.sw || p.pad_top != p.pad_left {
                    return Err(format!("{name}: only square convs with square padding are exported"));
                }
                if conv_out(p.in_h, p.kh, p.sh, p.pad_top) != p.out_h || conv_out(p.in_w, p.kw, p.sw, p.pad_left) != p.out_w {
                    return Err(format!("{name}: symmetric padding does not give the core's output size"));
                }
                let mut x = g.buf(src[0])?;
                if p.cin[1] > 0 {
                    let skip = g.buf(src[1])?;
                    x = g.node("Concat", &name, &[&x, &skip], vec![attr_int("axis", 1)]);
                }
                let (wn, bn) = (tname(weight), tname(weight + 1));
                let pad = p.pad_top as i64;
                let attrs = vec![
                    attr_ints("kernel_shape", &[p.kh as i64, p.kw as i64]),
                    attr_ints("pads", &[pad, pad, pad, pad]),
                    attr_ints("strides", &[p.sh as i64, p.sw as i64]),
                ];
                let mut y = g.node("Conv", &name, &[&x, &wn, &bn], attrs);
                if let Some(r) = residual {
                    let r = g.buf(r)?;
                    y = g.node("Add", &name, &[&y, &r], vec![]);
                }
                let y = g.activation(&name, y, p.act);
                g.bufs.insert(out, y);
            }
            Op::Pool { p, src, out } => {
                if p.kind != PoolKind::Max {
                    return Err("only max pooling is exported".into());
                }
                let x = g.buf(src)?;
                let [t, l, b, r] = p.pads.map(|v| v as i64);
                let attrs = vec![
                    attr_ints("kernel_shape", &[p.kh as i64, p.kw as i64]),
                    attr_ints("pads", &[t, l, b, r]),
                    attr_ints("strides", &[p.sh as i64, p.sw as i64]),
                    attr_ints("dilations", &[p.dh as i64, p.dw as i64]),
                ];
                let y = g.node("MaxPool", "maxpool", &[&x], attrs);
                g.bufs.insert(out, y);
            }
            Op::Upsample { p, src, out } => {
                let x = g.buf(src)?;
                g.n += 1;
                let scales = format!("upsample.scales_{}", g.n);
                g.init.push(f32_tensor(&scales, &[4], &[1.0, 1.0, p.fy as f32, p.fx as f32]));
                let attrs = match p.mode {
                    ResizeMode::Nearest => vec![
                        attr_str("mode", "nearest"),
                        attr_str("coordinate_transformation_mode", "asymmetric"),
                        attr_str("nearest_mode", "floor"),
                    ],
                    ResizeMode::BilinearHalfPixel => {
                        vec![attr_str("mode", "linear"), attr_str("coordinate_transformation_mode", "half_pixel")]
                    }
                    ResizeMode::BilinearAlignCorners => {
                        vec![attr_str("mode", "linear"), attr_str("coordinate_transformation_mode", "align_corners")]
                    }
                };
                let y = g.node("Resize", "upsample", &[&x, "", &scales], attrs);
                g.bufs.insert(out, y);
            }
            Op::De { feat, first_tensor, name, .. } => {
                let name = name.to_string();
                let f = g.buf(feat)?;
                let t = |i: u16| tname(first_tensor + i);
                let (w1, b1, w2, b2, ws, bs) = (t(0), t(1), t(2), t(3), t(4), t(5));
                let gemm = vec![attr_int("transB", 1)];
                let branch = |g: &mut GraphBuilder, pool: &str| {
                    let v = g.node(pool, &name, &[&f], vec![]);
                    let v = g.node("Flatten", &name, &[&v], vec![attr_int("axis", 1)]);
                    let hdn = g.node("Gemm", &name, &[&v, &w1, &b1], gemm.clone());
                    let hdn = g.node("Relu", &name, &[&hdn], vec![]);
                    g.node("Gemm", &name, &[&hdn, &w2, &b2], gemm.clone())
                };
                let a = branch(&mut g, "GlobalAveragePool");
                let m = branch(&mut g, "GlobalMaxPool");
                let s = g.node("Add", &name, &[&a, &m], vec![]);
                let a_c = g.node("Sigmoid", &name, &[&s], vec![]);
                let axes = format!("{name}.unsqueeze_axes");
                g.init.push(i64_tensor(&axes, &[2, 3]));
                let a_c = g.node("Unsqueeze", &name, &[&a_c, &axes], vec![]);
                let f1 = g.node("Mul", &name, &[&f, &a_c], vec![]);
                let keep = || vec![attr_ints("axes", &[1]), attr_int("keepdims", 1)];
                let mean_c = g.node("ReduceMean", &name, &[&f1], keep());
                let max_c = g.node("ReduceMax", &name, &[&f1], keep());
                let mm = g.node("Concat", &name, &[&mean_c, &max_c], vec![attr_int("axis", 1)]);
                let attrs = vec![attr_ints("kernel_shape", &[7, 7]), attr_ints("pads", &[3, 3, 3, 3]), attr_ints("strides", &[1, 1])];
                let s = g.node("Conv", &name, &[&mm, &ws, &bs], attrs);
                let a_s = g.node("Sigmoid", &name, &[&s], vec![]);
                let y = g.node("Mul", &name, &[&f1, &a_s], vec![]);
                g.bufs.insert(feat, y);
            }
        }
        let (buf, layer, dims) = match *op {
            Op::Conv { p, out, name, .. } => (out, name.to_string(), [p.cout, p.out_h, p.out_w]),
            Op::Pool { p, out, .. } => (out, "maxpool".to_string(), [p.c, p.out_h, p.out_w]),
            Op::Upsample { p, out, .. } => (out, "upsample".to_string(), [p.c, p.out_h(), p.out_w()]),
            Op::De { c, h, w, feat, name, .. } => (feat, name.to_string(), [c, h, w]),
        };
        probes.push((Probe { op: k, layer, buf, dims: dims.map(usize::from), output: 0 }, g.buf(buf)?));
        if let Some(po) = pose {
            if k + 1 == po.head_ops as usize {
                let head = g.buf(po.head)?;
                let m = g.node("GlobalAveragePool", "pose.head", &[&head], vec![]);
                motion = Some(g.node("Flatten", "pose.head", &[&m], vec![attr_int("axis", 1)]));
            }
        }
    }

    // Name the graph outputs.
    let mut outputs: Vec<(String, &str, Vec<usize>, &str)> = Vec::new();
    match net {
        Net::Depth => outputs.push((
            g.buf(program.output)?,
            names::DEPTH_OUTPUT,
            vec![1, h, w],
            "depth, network units: softplus(l) * depth_scale + depth_offset",
        )),
        Net::Pose => {
            let po = pose.ok_or("PoseNet program without pose outputs")?;
            outputs.push((
                motion.ok_or("PoseNet head not found")?,
                names::POSE_MOTION,
                vec![12],
                "mean of the head: r0 prev, t0 prev, r0 next, t0 next (T_target->source, so(3) radians)",
            ));
            if let Some(fb) = po.field {
                outputs.push((
                    g.buf(fb)?,
                    names::POSE_FIELD,
                    vec![8, h, w],
                    "residual field: dt prev xyz, dt next xyz, mask logit prev, next; t = t0 + sigmoid(m) * dt",
                ));
            }
        }
    }
    for (value, out_name, _, _) in &outputs {
        for node in &mut g.nodes {
            for o in node.output.iter_mut().chain(node.input.iter_mut()) {
                if o == value {
                    *o = out_name.to_string();
                }
            }
        }
        for (_, v) in &mut probes {
            if v == value {
                *v = out_name.to_string();
            }
        }
    }
    let mut graph_outputs: Vec<ValueInfoProto> = outputs.iter().map(|(_, n, d, doc)| value_info(n, d, doc)).collect();
    if probe {
        for (p, v) in &mut probes {
            p.output = match graph_outputs.iter().position(|o| &o.name == v) {
                Some(i) => i,
                None => {
                    graph_outputs.push(value_info(v, &p.dims, &p.layer));
                    graph_outputs.len() - 1
                }
            };
        }
    }
    let (input_doc, graph_name) = match net {
        Net::Depth => ("RGB image, f32 in [0, 1] (u8 / 255), NCHW", "dpvo_depth_net"),
        Net::Pose => ("frames prev, target, next (RGB each), f32 in [0, 1] (u8 / 255), NCHW", "dpvo_pose_net"),
    };
    let graph = GraphProto {
        name: graph_name.into(),
        node: g.nodes,
        initializer: g.init,
        input: vec![value_info(input_name, &[cin, h, w], input_doc)],
        output: graph_outputs,
        ..Default::default()
    };
    let meta = |k: &str, v: String| StringStringEntryProto { key: k.into(), value: v };
    let model = ModelProto {
        ir_version: IR_VERSION,
        opset_import: vec![OperatorSetIdProto { domain: String::new(), version: OPSET }],
        producer_name: "dpvo".into(),
        producer_version: env!("CARGO_PKG_VERSION").into(),
        model_version: 1,
        doc_string: "dpvo (Almalioglu et al. 2020) network, batch norm folded, f32 weights; see host-trainer/src/deploy/onnx_export.rs"
            .into(),
        graph: Some(graph),
        metadata_props: vec![
            meta("dpvo.preset", spec.preset.name().into()),
            meta("dpvo.input_mean", spec.input_mean.to_string()),
            meta("dpvo.input_std", spec.input_std.to_string()),
            meta("dpvo.depth_scale", spec.depth_scale.to_string()),
            meta("dpvo.depth_offset", spec.depth_offset.to_string()),
        ],
        ..Default::default()
    };
    Ok((model, if probe { probes.into_iter().map(|(p, _)| p).collect() } else { Vec::new() }))
}

/// The protobuf bytes of `model` (deterministic).
pub fn onnx_bytes(model: &ModelProto) -> Vec<u8> {
    model.encode_to_vec()
}

/// The two ONNX files' bytes of a loaded run: `(depth, pose)`.
pub fn run_onnx_bytes(spec: &NetSpec, nets: &crate::learn::train::step::Nets) -> Result<(Vec<u8>, Vec<u8>), String> {
    let d = onnx_model(spec, Net::Depth, &folded_tensors(&nets.depth.export_layers()))?;
    let p = onnx_model(spec, Net::Pose, &folded_tensors(&nets.pose.export_layers()))?;
    Ok((onnx_bytes(&d), onnx_bytes(&p)))
}

/// What `--onnx` wrote.
#[derive(Debug, Clone, Serialize)]
pub struct OnnxReport {
    /// DepthNet's file.
    pub depth: String,
    /// PoseNet's file.
    pub pose: String,
    /// Bytes of each.
    pub depth_bytes: usize,
    /// Bytes of each.
    pub pose_bytes: usize,
    /// Operator set.
    pub opset: i64,
}

/// Writes `run`'s networks as ONNX beside `given` ([`onnx_paths`]).
pub fn export_onnx(run: &Path, given: &Path) -> CliResult<OnnxReport> {
    let (config, nets) = load_run(run, &Device::flex())?;
    let spec = config.net_spec().map_err(|e| CliError::input(run.join("config.json"), e))?;
    let (d, p) = run_onnx_bytes(&spec, &nets).map_err(|e| CliError::Internal(anyhow::anyhow!("ONNX export: {e}")))?;
    let (dp, pp) = onnx_paths(given);
    for (path, bytes) in [(&dp, &d), (&pp, &p)] {
        write_atomic(path, bytes).map_err(|e| CliError::input(path, format!("cannot write the ONNX file: {e:#}")))?;
    }
    Ok(OnnxReport {
        depth: dp.display().to_string(),
        pose: pp.display().to_string(),
        depth_bytes: d.len(),
        pose_bytes: p.len(),
        opset: OPSET,
    })
}

/// An ONNX network loaded and optimised by tract for batch 1 (f32).
#[derive(Debug)]
pub struct TractNet {
    plan: std::sync::Arc<tract_core::prelude::TypedRunnableModel>,
    input_shape: [usize; 4],
}

impl TractNet {
    /// Loads ONNX `bytes` with an input of `channels × height × width` (batch 1).
    pub fn load(bytes: &[u8], channels: usize, height: usize, width: usize) -> anyhow::Result<TractNet> {
        use tract_onnx::prelude::*;
        let shape = [1, channels, height, width];
        let model = tract_onnx::onnx()
            .model_for_read(&mut &bytes[..])?
            .with_input_fact(0, f32::fact(shape).into())?
            .into_optimized()?
            .into_runnable()?;
        Ok(TractNet { plan: model, input_shape: shape })
    }

    /// Runs on one input (`channels · height · width` f32, CHW); every output flattened.
    pub fn run(&self, input: &[f32]) -> anyhow::Result<Vec<Vec<f32>>> {
        use tract_onnx::prelude::*;
        let t = Tensor::from_shape(&self.input_shape, input)?;
        let out = self.plan.run(tvec!(t.into_tvalue()))?;
        out.iter().map(|o| Ok(o.try_as_plain_ram()?.as_slice::<f32>()?.to_vec())).collect()
    }
}

/// A frame (RGB8 HWC) as CHW f32 in `[0, 1]` (`u8 / 255`), the ONNX input.
pub fn frame_chw(px: &[u8], w: usize, h: usize) -> Vec<f32> {
    let hw = w * h;
    let mut v = vec![0f32; 3 * hw];
    for (i, p) in px.chunks_exact(3).enumerate() {
        for c in 0..3 {
            v[c * hw + i] = p[c] as f32 / 255.0;
        }
    }
    v
}
