//! PoseNet (the motion net): three stacked frames `[prev, target, next]` (9
//! channels) → the target's rigid motion to each source frame and a residual
//! translation field (mirrors `dpvo_core::graph::Builder::pose_net` and
//! `dpvo_core::nets::pose_net`).
//!
//! - Encoder: FlowNet-style convs `pose.enc.conv1` (7×7/2), `conv2` (5×5/2),
//!   `conv3`, `conv3_1`, `conv4`, `conv4_1`, `conv5`, `conv5_1` (3×3, /2 then /1).
//! - Head `pose.head`: 1×1 conv to 12 channels, mean over space; channels
//!   `[0..3]` r0 prev, `[3..6]` t0 prev, `[6..9]` r0 next, `[9..12]` t0 next.
//!   Rotations are so(3) vectors; each motion is `T_{target→source}`
//!   (`X_s = R·X_t + t`). r0 and t0 are multiplied by learned scales
//!   `exp(rot_log_scale)` and `exp(trans_log_scale)` (start: `ModelInit::motion_scale`,
//!   0.01 as SfMLearner's fixed 0.01), which export folds into the head's weights.
//! - Residual decoder `pose.dec.up{4..0}.{0,1}` (ELU, skips from the encoder)
//!   and `pose.dec.field`: 8 channels at full resolution, δt prev (3), δt next
//!   (3), mask logits prev, next. δt is multiplied by `exp(field_log_scale)`
//!   (folded by export into the first 6 output channels). The translation
//!   field is `t(x, y) = t0 + σ(m(x, y))·δt(x, y)`: the mask `m` is a learned
//!   soft mask (sigmoid of its logit channel); the sparsity prior on `σ(m)·δt`
//!   (see `crate::learn::loss::residual_prior`) keeps it near zero where the scene is
//!   rigid.

use burn::module::{Module, Param};
use burn::tensor::activation::sigmoid;
use burn::tensor::{Device, Tensor};
use dpvo_core::NetSpec;

use super::{layer_name, normalise, upsample2x, Act, Conv, ConvBn, ExportKind, ExportLayer, Init, ModelInit};

/// One residual-decoder level (`pose.dec.up{i}.0`, `.1`).
#[derive(Module, Debug)]
pub struct PoseUp {
    /// 3×3 ELU at the coarse resolution.
    pub conv0: ConvBn,
    /// 3×3 ELU over `[upsampled ; skip]`.
    pub conv1: ConvBn,
}

/// PoseNet (training form).
#[derive(Module, Debug)]
pub struct PoseNet {
    /// `pose.enc.conv1` … `conv5_1` in order (8 layers).
    pub enc: Vec<ConvBn>,
    /// `pose.head`: 1×1 → 12 (no batch norm).
    pub head: Conv,
    /// ln of the rotation scale.
    pub rot_log_scale: Param<Tensor<1>>,
    /// ln of the translation scale.
    pub trans_log_scale: Param<Tensor<1>>,
    /// Residual decoder levels, coarsest first (empty without the field).
    pub up: Vec<PoseUp>,
    /// `pose.dec.field`: 3×3 → 8 (no batch norm).
    pub field: Option<Conv>,
    /// ln of the δt scale.
    pub field_log_scale: Param<Tensor<1>>,
    /// The spec it was built from.
    #[module(skip)]
    pub spec: NetSpec,
}

/// PoseNet's outputs for a batch of snippets.
#[derive(Debug, Clone)]
pub struct PoseTensors {
    /// so(3) rotations `[B, 2, 3]`: slot 0 target→prev, slot 1 target→next.
    pub rotation: Tensor<3>,
    /// Translations t0 `[B, 2, 3]`, same slots.
    pub translation: Tensor<3>,
    /// Scaled residual δt `[B, 6, H, W]` (prev xyz, next xyz), when computed.
    pub delta: Option<Tensor<4>>,
    /// Mask logits `[B, 2, H, W]` (prev, next), when computed.
    pub mask_logits: Option<Tensor<4>>,
}

impl PoseTensors {
    /// Rotation of slot `s` (0 prev, 1 next): `[B, 3]`.
    pub fn rot(&self, s: usize) -> Tensor<2> {
        let [b, _, _] = self.rotation.dims();
        self.rotation.clone().narrow(1, s, 1).reshape([b, 3])
    }

    /// Global translation t0 of slot `s`: `[B, 3]`.
    pub fn trans(&self, s: usize) -> Tensor<2> {
        let [b, _, _] = self.translation.dims();
        self.translation.clone().narrow(1, s, 1).reshape([b, 3])
    }

    /// The residual `σ(m)·δt` of slot `s` (`[B, 3, H, W]`), when computed.
    pub fn residual(&self, s: usize) -> Option<Tensor<4>> {
        let (d, m) = (self.delta.as_ref()?, self.mask_logits.as_ref()?);
        Some(d.clone().narrow(1, 3 * s, 3) * sigmoid(m.clone().narrow(1, s, 1)))
    }

    /// The translation field `t(x, y) = t0 + σ(m)·δt` of slot `s` (`[B, 3, H, W]`),
    /// or t0 as `[B, 3, 1, 1]` without the residual decoder.
    pub fn translation_field(&self, s: usize) -> Tensor<4> {
        let t0 = self.trans(s);
        let [b, _] = t0.dims();
        let t0 = t0.reshape([b, 3, 1, 1]);
        match self.residual(s) {
            Some(r) => r + t0,
            None => t0,
        }
    }
}

const ENC: [(&str, usize, usize); 8] = [
    ("pose.enc.conv1", 7, 2),
    ("pose.enc.conv2", 5, 2),
    ("pose.enc.conv3", 3, 2),
    ("pose.enc.conv3_1", 3, 1),
    ("pose.enc.conv4", 3, 2),
    ("pose.enc.conv4_1", 3, 1),
    ("pose.enc.conv5", 3, 2),
    ("pose.enc.conv5_1", 3, 1),
];

impl PoseNet {
    /// Builds PoseNet for `spec` with the default [`ModelInit`].
    pub fn new(spec: &NetSpec, device: &Device) -> PoseNet {
        PoseNet::with_init(spec, &ModelInit::default(), device)
    }

    /// Builds PoseNet for `spec`, its heads started as `init` says.
    pub fn with_init(spec: &NetSpec, init: &ModelInit, device: &Device) -> PoseNet {
        let q: Vec<usize> = spec.pose_widths.iter().map(|&c| c as usize).collect();
        let widths = [q[0], q[1], q[2], q[2], q[3], q[3], q[4], q[4]];
        let mut enc = Vec::new();
        let mut c = 9;
        for (&(_, k, s), &w) in ENC.iter().zip(&widths) {
            enc.push(ConvBn::new(c, w, k, s, Act::Relu, device));
            c = w;
        }
        let std = if init.pose_head_std > 0.0 { init.pose_head_std } else { (1.0 / c as f64).sqrt() };
        let head = Conv::new(c, 12, 1, 1, Some(0.0), Init::Normal(std), device);
        let mut up = Vec::new();
        let mut field = None;
        if spec.residual_field {
            let levels = [q[0], q[1], q[2], q[3], q[4]];
            for i in (0..5).rev() {
                let cw = spec.pose_dec_widths[i] as usize;
                let skip = if i > 0 { levels[i - 1] } else { 0 };
                up.push(PoseUp {
                    conv0: ConvBn::new(c, cw, 3, 1, Act::Elu, device),
                    conv1: ConvBn::new(cw + skip, cw, 3, 1, Act::Elu, device),
                });
                c = cw;
            }
            field = Some(Conv::new(c, 8, 3, 1, Some(0.0), Init::Normal(0.01), device));
        }
        let ln = |v: f32| Param::from_tensor(Tensor::<1>::full([1], v.ln(), device));
        PoseNet {
            enc,
            head,
            rot_log_scale: ln(if init.rotation_scale > 0.0 { init.rotation_scale } else { init.motion_scale }),
            trans_log_scale: ln(init.motion_scale),
            up,
            field,
            field_log_scale: ln(init.motion_scale),
            spec: *spec,
        }
    }

    /// The per-output-channel scales of the head (12) and of the field (8).
    fn head_scale(&self) -> Tensor<1> {
        let r = self.rot_log_scale.val().exp();
        let t = self.trans_log_scale.val().exp();
        let r3 = r.expand([3]);
        let t3 = t.expand([3]);
        Tensor::cat(vec![r3.clone(), t3.clone(), r3, t3], 0)
    }

    fn field_scale(&self) -> Tensor<1> {
        let d = self.field_log_scale.val().exp().expand([6]);
        let device = d.device();
        Tensor::cat(vec![d, Tensor::ones([2], &device)], 0)
    }

    /// Runs on normalised `[B, 9, H, W]` input; the residual decoder runs when
    /// `with_field` (and the spec has it).
    pub fn forward(&self, x: Tensor<4>, with_field: bool) -> PoseTensors {
        let mut levels = Vec::with_capacity(5);
        let mut x = x;
        for (k, layer) in self.enc.iter().enumerate() {
            x = layer.forward(x);
            // levels: conv1, conv2, conv3_1, conv4_1, conv5_1
            if k < 2 || k % 2 == 1 {
                levels.push(x.clone());
            }
        }
        let head = self.head.forward(x.clone());
        let [b, _, _, _] = head.dims();
        let m = head.mean_dims(&[2, 3]).reshape([b, 12]) * self.head_scale().unsqueeze_dim(0);
        let m = m.reshape([b, 2, 2, 3]);
        let rotation = m.clone().narrow(2, 0, 1).reshape([b, 2, 3]);
        let translation = m.narrow(2, 1, 1).reshape([b, 2, 3]);
        let (mut delta, mut mask_logits) = (None, None);
        if let (true, Some(field)) = (with_field, &self.field) {
            for (k, blk) in self.up.iter().enumerate() {
                let i = 4 - k;
                x = upsample2x(blk.conv0.forward(x), self.spec.upsample);
                if i > 0 {
                    x = Tensor::cat(vec![x, levels[i - 1].clone()], 1);
                }
                x = blk.conv1.forward(x);
            }
            let f = field.forward(x) * self.field_scale().reshape([1, 8, 1, 1]);
            delta = Some(f.clone().narrow(1, 0, 6));
            mask_logits = Some(f.narrow(1, 6, 2));
        }
        PoseTensors { rotation, translation, delta, mask_logits }
    }

    /// Runs on three image batches in `[0, 1]` (`[B, 3, H, W]` each), stacked
    /// `[prev, target, next]` and normalised as the core does.
    pub fn forward_images(&self, prev: Tensor<4>, target: Tensor<4>, next: Tensor<4>, with_field: bool) -> PoseTensors {
        let x = Tensor::cat(vec![prev, target, next], 1);
        self.forward(normalise(x, self.spec.input_mean, self.spec.input_std), with_field)
    }

    /// Every layer in `Program::build(spec, Net::Pose)` order, with the core's
    /// names; the learned scales are the head's and field's `out_scale`.
    pub fn export_layers(&self) -> Vec<ExportLayer> {
        let mut out: Vec<ExportLayer> = self.enc.iter().zip(ENC.iter()).map(|(l, &(name, _, _))| l.export(name.to_string())).collect();
        let plain = |conv: &Conv, name: &'static str, scale: Tensor<1>| ExportLayer {
            name: layer_name(name, None, None, ""),
            kind: ExportKind::Conv,
            weight: conv.weight.val(),
            bias: conv.bias.as_ref().map(|b| b.val()),
            bn: None,
            out_scale: Some(scale),
        };
        out.push(plain(&self.head, "pose.head", self.head_scale()));
        if let Some(field) = &self.field {
            for (k, blk) in self.up.iter().enumerate() {
                let i = (4 - k) as u8;
                out.push(blk.conv0.export(layer_name("pose.dec.up", Some(i), Some(0), "")));
                out.push(blk.conv1.export(layer_name("pose.dec.up", Some(i), Some(1), "")));
            }
            out.push(plain(field, "pose.dec.field", self.field_scale()));
        }
        out
    }
}
