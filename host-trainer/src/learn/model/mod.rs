//! Burn models mirroring the core's networks (docs/design.md §3): [`DepthNet`] and
//! [`PoseNet`], built from a [`dpvo_core::NetSpec`] with the same layers, in the
//! same order and under the same names as [`dpvo_core::graph::Program::build`].
//!
//! # Numerics shared with the core
//! - Every conv is square `k×k`, stride `s`, zero padding `k/2` on every side,
//!   output `ceil(in/s)`; weights OIHW; a two-input conv sees the channel
//!   concatenation `[x ; skip]` (the upsampled decoder features first).
//! - Max pooling 3×3, stride 2, padding 1 (only after the ReLU stem, so zero and
//!   −∞ padding agree).
//! - Nearest 2× upsampling: output `(y, x)` reads input `(⌊y/2⌋, ⌊x/2⌋)`.
//! - Input pixels: `(u8/255 − input_mean) / input_std`, CHW.
//!
//! # Training-only parts, folded away by the export
//! Every conv except the heads (`depth.dec.disp`, `pose.head`, `pose.dec.field`)
//! and the DE internals runs conv → batch norm → activation; those convs have no
//! bias of their own (batch norm's β takes its role). PoseNet's learned output
//! scales (`exp` of log-scale scalars) multiply output channels of its heads.
//! [`ExportLayer::fold`] turns a layer into exactly the f32 weight and bias the
//! core's tensor table holds, and [`folded_tensors`] lists them in
//! [`Program`](dpvo_core::graph::Program) order.

pub mod depth_net;
pub mod pose_net;

pub use depth_net::DepthNet;
pub use pose_net::{PoseNet, PoseTensors};

use burn::module::{Module, Param};
use burn::nn::{BatchNorm, BatchNormConfig};
use burn::tensor::activation::{relu, sigmoid};
use burn::tensor::module::interpolate;
use burn::tensor::ops::{InterpolateMode, InterpolateOptions};
use burn::tensor::{Device, Distribution, Tensor};
use dpvo_core::graph::{LayerName, Param as CoreParam, Program};
use dpvo_core::spec::UpsampleMode;

/// Activation after a conv (and its batch norm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Act {
    /// Identity.
    None,
    /// `max(x, 0)`.
    Relu,
    /// ELU with α = 1 (the decoders).
    Elu,
}

impl Act {
    /// Applies the activation.
    pub fn apply<const D: usize>(self, x: Tensor<D>) -> Tensor<D> {
        match self {
            Act::None => x,
            Act::Relu => relu(x),
            Act::Elu => burn::tensor::activation::elu(x, 1.0),
        }
    }
}

/// How the heads start (`RUN/config.json` key `init`). The rest of the
/// network is He-initialised.
///
/// Why these defaults: self-supervised depth learns from the parallax that the
/// predicted motion induces, `≈ f·|t|/z` pixels. SC-SfMLearner starts at
/// `|t|/z ≈ 0.05` (Xavier-initialised pose head × 0.01, depth ≈ 0.2). A head at
/// std 0.01 × scale 0.01 and depth 0.7 starts at `|t|/z ≈ 1e-4`, a parallax of
/// 0.03 px at `tiny`: depth gets no gradient, and smoothness flattens it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct ModelInit {
    /// Std of `pose.head`'s weights; 0 means `√(1/c)` (c its input channels).
    pub pose_head_std: f64,
    /// Initial value of the learned r0 / t0 / δt output scales.
    pub motion_scale: f32,
    /// Initial value of the learned r0 scale alone; 0 means `motion_scale`.
    /// Adam moves the log-scale by at most `lr` per step, so a rotation scale
    /// that starts 10× too small needs thousands of steps to grow: measured on
    /// the synthetic turns (4–10°/frame), a run's rotation scale rose close to
    /// that limit (0.0023 → 0.0079 in 1661 steps, as `dpvo export` reports)
    /// while its turns stayed under half their size (`docs/training.md`,
    /// section "Rotation: PoseNet under-turns").
    pub rotation_scale: f32,
    /// Initial bias of `depth.dec.disp`: the initial depth is
    /// `softplus(bias)·depth_scale + depth_offset`.
    pub depth_bias: f32,
}

impl Default for ModelInit {
    fn default() -> Self {
        ModelInit { pose_head_std: 0.0, motion_scale: 0.01, rotation_scale: 0.0, depth_bias: -1.5 }
    }
}

/// Weight initialisation of a conv.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Init {
    /// He et al. normal, `std = sqrt(2 / fan_in)` (convs followed by ReLU/ELU).
    Kaiming,
    /// Normal with the given standard deviation (heads: small initial outputs).
    Normal(f64),
}

/// A square conv with "same" padding `k/2`, stride `s`, OIHW weights, optional bias.
#[derive(Module, Debug)]
pub struct Conv {
    /// `cout × cin × k × k`.
    pub weight: Param<Tensor<4>>,
    /// `cout` (absent when batch norm follows).
    pub bias: Option<Param<Tensor<1>>>,
    /// Kernel size.
    #[module(skip)]
    pub k: usize,
    /// Stride.
    #[module(skip)]
    pub stride: usize,
}

impl Conv {
    /// A new conv; the bias (when present) starts at `bias_init`.
    pub fn new(cin: usize, cout: usize, k: usize, stride: usize, bias: Option<f32>, init: Init, device: &Device) -> Conv {
        let fan_in = (cin * k * k) as f64;
        let std = match init {
            Init::Kaiming => (2.0 / fan_in).sqrt(),
            Init::Normal(s) => s,
        };
        let weight = Tensor::<4>::random([cout, cin, k, k], Distribution::Normal(0.0, std), device);
        let bias = bias.map(|b| Param::from_tensor(Tensor::<1>::full([cout], b, device)));
        Conv { weight: Param::from_tensor(weight), bias, k, stride }
    }

    /// `[B, cin, H, W] → [B, cout, ceil(H/s), ceil(W/s)]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        crate::learn::flex_ops::conv2d(x, self.weight.val(), self.bias.as_ref().map(|b| b.val()), self.stride, self.k / 2)
    }
}

/// Conv → batch norm → activation (training form of a core conv layer).
#[derive(Module, Debug)]
pub struct ConvBn {
    /// The conv (no bias).
    pub conv: Conv,
    /// Its batch norm.
    pub bn: BatchNorm,
    /// Activation.
    #[module(skip)]
    pub act: Act,
}

impl ConvBn {
    /// A conv-BN-activation layer.
    pub fn new(cin: usize, cout: usize, k: usize, stride: usize, act: Act, device: &Device) -> ConvBn {
        ConvBn { conv: Conv::new(cin, cout, k, stride, None, Init::Kaiming, device), bn: BatchNormConfig::new(cout).init(device), act }
    }

    /// Conv and batch norm, without the activation (residual blocks add first).
    pub fn forward_linear(&self, x: Tensor<4>) -> Tensor<4> {
        self.bn.forward(self.conv.forward(x))
    }

    /// The whole layer.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        self.act.apply(self.forward_linear(x))
    }

    /// The layer for export, named `name`.
    pub fn export(&self, name: String) -> ExportLayer {
        ExportLayer {
            name,
            kind: ExportKind::Conv,
            weight: self.conv.weight.val(),
            bias: self.conv.bias.as_ref().map(|b| b.val()),
            bn: Some(BnParams::of(&self.bn)),
            out_scale: None,
        }
    }
}

/// The depth-enhancement (DE) module: channel then spatial attention.
///
/// `A_c = σ(MLP(avgpool F) + MLP(maxpool F))`, `MLP(v) = W2·relu(W1·v + b1) + b2`
/// (shared); `F₁ = A_c ⊙ F`; `A_s = σ(conv7×7([mean_c F₁ ; max_c F₁]) + b)`;
/// `F' = A_s ⊙ F₁`. `W1` is `hid × c`, `W2` is `c × hid` (the core's layout).
#[derive(Module, Debug)]
pub struct DeModule {
    /// `hid × c`.
    pub fc1_weight: Param<Tensor<2>>,
    /// `hid`.
    pub fc1_bias: Param<Tensor<1>>,
    /// `c × hid`.
    pub fc2_weight: Param<Tensor<2>>,
    /// `c`.
    pub fc2_bias: Param<Tensor<1>>,
    /// The 2 → 1 channel 7×7 spatial-attention conv (with bias).
    pub spatial: Conv,
}

impl DeModule {
    /// A DE module on `c` channels with `hid` hidden units.
    pub fn new(c: usize, hid: usize, device: &Device) -> DeModule {
        let n = |shape: [usize; 2], fan_in: usize| {
            Param::from_tensor(Tensor::<2>::random(shape, Distribution::Normal(0.0, (2.0 / fan_in as f64).sqrt()), device))
        };
        DeModule {
            fc1_weight: n([hid, c], c),
            fc1_bias: Param::from_tensor(Tensor::zeros([hid], device)),
            fc2_weight: n([c, hid], hid),
            fc2_bias: Param::from_tensor(Tensor::zeros([c], device)),
            spatial: Conv::new(2, 1, 7, 1, Some(0.0), Init::Normal(0.05), device),
        }
    }

    fn mlp(&self, v: Tensor<2>) -> Tensor<2> {
        let h = relu(v.matmul(self.fc1_weight.val().transpose()) + self.fc1_bias.val().unsqueeze_dim(0));
        h.matmul(self.fc2_weight.val().transpose()) + self.fc2_bias.val().unsqueeze_dim(0)
    }

    /// `[B, C, H, W] → [B, C, H, W]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let [b, c, _, _] = x.dims();
        let avg = x.clone().mean_dims(&[2, 3]).reshape([b, c]);
        let max = x.clone().max_dim(3).max_dim(2).reshape([b, c]);
        let a_c = sigmoid(self.mlp(avg) + self.mlp(max)).reshape([b, c, 1, 1]);
        let f1 = x * a_c;
        let mean_c = f1.clone().mean_dim(1);
        let max_c = f1.clone().max_dim(1);
        let a_s = sigmoid(self.spatial.forward(Tensor::cat(vec![mean_c, max_c], 1)));
        f1 * a_s
    }

    /// The module's three layers for export, under `base` (e.g. `depth.enc.layer1`).
    pub fn export(&self, base: &str) -> Vec<ExportLayer> {
        let lin = |w: &Param<Tensor<2>>, b: &Param<Tensor<1>>, leaf: &str| {
            let [o, i] = w.val().dims();
            ExportLayer {
                name: format!("{base}.{leaf}"),
                kind: ExportKind::Linear,
                weight: w.val().reshape([o, i, 1, 1]),
                bias: Some(b.val()),
                bn: None,
                out_scale: None,
            }
        };
        vec![
            lin(&self.fc1_weight, &self.fc1_bias, "de.fc1"),
            lin(&self.fc2_weight, &self.fc2_bias, "de.fc2"),
            ExportLayer {
                name: format!("{base}.de.spatial"),
                kind: ExportKind::Conv,
                weight: self.spatial.weight.val(),
                bias: self.spatial.bias.as_ref().map(|b| b.val()),
                bn: None,
                out_scale: None,
            },
        ]
    }
}

/// 2× upsampling as the core does it (nearest: `⌊o/2⌋`; bilinear: half-pixel).
pub fn upsample2x(x: Tensor<4>, mode: UpsampleMode) -> Tensor<4> {
    let [b, c, h, w] = x.dims();
    match mode {
        UpsampleMode::Nearest => x.reshape([b, c, h, 1, w, 1]).expand([b, c, h, 2, w, 2]).reshape([b, c, 2 * h, 2 * w]),
        UpsampleMode::Bilinear => resize_bilinear(x, [2 * h, 2 * w]),
    }
}

/// `[B, C, H, W]` → `[B, C, size[0], size[1]]`, bilinear, pixel centres
/// aligned (`align_corners` false).
pub fn resize_bilinear(x: Tensor<4>, size: [usize; 2]) -> Tensor<4> {
    let mut opts = InterpolateOptions::new(InterpolateMode::Bilinear);
    opts.align_corners = false;
    opts.output_size = Some(size);
    interpolate(x, opts)
}

/// The name the core prints for a layer (`LayerName` Display).
pub fn layer_name(base: &'static str, i: Option<u8>, j: Option<u8>, leaf: &'static str) -> String {
    LayerName { base, i: i.unwrap_or(u8::MAX), j: j.unwrap_or(u8::MAX), leaf }.to_string()
}

/// Batch-norm parameters of a layer (running statistics, as export folds them).
#[derive(Debug, Clone)]
pub struct BnParams {
    /// Scale γ.
    pub gamma: Tensor<1>,
    /// Shift β.
    pub beta: Tensor<1>,
    /// Running mean.
    pub mean: Tensor<1>,
    /// Running variance.
    pub var: Tensor<1>,
    /// ε.
    pub eps: f64,
}

impl BnParams {
    /// The parameters of `bn`.
    pub fn of(bn: &BatchNorm) -> BnParams {
        BnParams { gamma: bn.gamma.val(), beta: bn.beta.val(), mean: bn.running_mean.value(), var: bn.running_var.value(), eps: bn.epsilon }
    }
}

/// What kind of core tensor pair a layer becomes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExportKind {
    /// A conv: weight OIHW (rank 4).
    Conv,
    /// A fully connected layer (DE MLP): weight `out × in` (rank 2); the
    /// [`ExportLayer::weight`] holds it as `out × in × 1 × 1`.
    Linear,
}

/// One layer as the exporter sees it: raw training parameters, in the core's
/// layer order and under the core's name.
#[derive(Debug, Clone)]
pub struct ExportLayer {
    /// `LayerName` Display, e.g. `depth.enc.layer2.0.conv1`.
    pub name: String,
    /// Conv or linear.
    pub kind: ExportKind,
    /// OIHW (linear: `out × in × 1 × 1`).
    pub weight: Tensor<4>,
    /// Bias (`None`: zero).
    pub bias: Option<Tensor<1>>,
    /// Batch norm to fold (`None`: none).
    pub bn: Option<BnParams>,
    /// Per-output-channel factor applied after everything else (PoseNet's
    /// learned scales; `None`: 1).
    pub out_scale: Option<Tensor<1>>,
}

/// A layer folded into the core's f32 weight and bias.
#[derive(Debug, Clone, PartialEq)]
pub struct FoldedLayer {
    /// Layer name.
    pub name: String,
    /// Weight dims as the core's tensor table has them (OIHW or `out × in`).
    pub weight_dims: Vec<usize>,
    /// Weight values, row-major.
    pub weight: Vec<f32>,
    /// Bias, `cout` values.
    pub bias: Vec<f32>,
}

fn to_vec(t: Tensor<1>) -> Vec<f32> {
    t.into_data().try_into_vec_as::<f32>().expect("f32 tensor")
}

impl ExportLayer {
    /// Folds batch norm and the output scale:
    /// `w' = w·γ/√(var+ε)·s`, `b' = ((b − mean)·γ/√(var+ε) + β)·s`.
    pub fn fold(&self) -> FoldedLayer {
        let [o, i, kh, kw] = self.weight.dims();
        let mut w = self.weight.clone().into_data().try_into_vec_as::<f32>().expect("f32 tensor");
        let mut b = self.bias.clone().map(to_vec).unwrap_or_else(|| vec![0.0; o]);
        let per = i * kh * kw;
        if let Some(bn) = &self.bn {
            let (g, beta, m, v) = (to_vec(bn.gamma.clone()), to_vec(bn.beta.clone()), to_vec(bn.mean.clone()), to_vec(bn.var.clone()));
            for c in 0..o {
                let f = g[c] / (v[c] + bn.eps as f32).sqrt();
                w[c * per..(c + 1) * per].iter_mut().for_each(|x| *x *= f);
                b[c] = (b[c] - m[c]) * f + beta[c];
            }
        }
        if let Some(s) = &self.out_scale {
            let s = to_vec(s.clone());
            for c in 0..o {
                w[c * per..(c + 1) * per].iter_mut().for_each(|x| *x *= s[c]);
                b[c] *= s[c];
            }
        }
        let weight_dims = match self.kind {
            ExportKind::Conv => vec![o, i, kh, kw],
            ExportKind::Linear => vec![o, i],
        };
        FoldedLayer { name: self.name.clone(), weight_dims, weight: w, bias: b }
    }
}

/// One folded tensor in [`Program`] order: `name` is the core's `TensorDesc`
/// Display (`layer.weight` / `layer.bias`).
#[derive(Debug, Clone, PartialEq)]
pub struct FoldedTensor {
    /// E.g. `depth.enc.stem.weight`.
    pub name: String,
    /// Dims, outermost first.
    pub dims: Vec<usize>,
    /// Values, row-major.
    pub data: Vec<f32>,
}

/// Weight then bias of every layer, in order: the list the flash image holds.
pub fn folded_tensors(layers: &[ExportLayer]) -> Vec<FoldedTensor> {
    let mut out = Vec::with_capacity(2 * layers.len());
    for l in layers {
        let f = l.fold();
        let cout = f.bias.len();
        out.push(FoldedTensor { name: format!("{}.weight", f.name), dims: f.weight_dims, data: f.weight });
        out.push(FoldedTensor { name: format!("{}.bias", f.name), dims: vec![cout], data: f.bias });
    }
    out
}

/// Checks `tensors` against `program.tensors`: names, dims and order.
/// Returns the first mismatch as text.
pub fn check_against_program(tensors: &[FoldedTensor], program: &Program) -> Result<(), String> {
    if tensors.len() != program.tensors.len() {
        return Err(format!("{} tensors, the program has {}", tensors.len(), program.tensors.len()));
    }
    for (k, (t, d)) in tensors.iter().zip(program.tensors.iter()).enumerate() {
        let name = d.to_string();
        let dims: Vec<usize> = d.dims[..d.rank as usize].iter().map(|&x| x as usize).collect();
        let role = match d.param {
            CoreParam::Weight => "weight",
            CoreParam::Bias => "bias",
        };
        if t.name != name || t.dims != dims || !t.name.ends_with(role) {
            return Err(format!("tensor {k}: model has {} {:?}, the program {} {:?}", t.name, t.dims, name, dims));
        }
        if t.data.len() != d.elems() {
            return Err(format!("tensor {k} ({name}): {} values for {} elements", t.data.len(), d.elems()));
        }
    }
    Ok(())
}

/// Normalises images in `[0, 1]` the way the core does: `(x − mean) / std`.
pub fn normalise(x: Tensor<4>, mean: f32, std: f32) -> Tensor<4> {
    (x - mean).div_scalar(std)
}
