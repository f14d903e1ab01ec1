//! DepthNet: ResNet-18 encoder (7×7/2 stem, 3×3/2 max-pool, 4 stages of 2 basic
//! blocks), UNet decoder with skips to full resolution, a DE module after each
//! encoder stage and each decoder block, softplus depth
//! `z = softplus(ℓ)·depth_scale + depth_offset` (mirrors
//! `dpvo_core::graph::Builder::depth_net`).

use burn::module::Module;
use burn::tensor::activation::softplus;
use burn::tensor::module::max_pool2d;
use burn::tensor::ops::MaxPoolOptions;
use burn::tensor::{Device, Tensor};
use dpvo_core::NetSpec;

use super::{layer_name, normalise, resize_bilinear, upsample2x, Act, Conv, ConvBn, DeModule, ExportKind, ExportLayer, Init, ModelInit};

/// A ResNet basic block: conv1 (3×3/s) → conv2 (3×3) + shortcut → ReLU; the
/// shortcut is a 1×1/s conv (`down`) when the shape changes.
#[derive(Module, Debug)]
pub struct BasicBlock {
    /// 3×3, stride s, ReLU.
    pub conv1: ConvBn,
    /// 1×1, stride s, no activation (when the shape changes).
    pub down: Option<ConvBn>,
    /// 3×3, residual added before the ReLU.
    pub conv2: ConvBn,
}

impl BasicBlock {
    fn new(cin: usize, cout: usize, s: usize, device: &Device) -> BasicBlock {
        BasicBlock {
            conv1: ConvBn::new(cin, cout, 3, s, Act::Relu, device),
            down: (s != 1 || cin != cout).then(|| ConvBn::new(cin, cout, 1, s, Act::None, device)),
            conv2: ConvBn::new(cout, cout, 3, 1, Act::Relu, device),
        }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let mid = self.conv1.forward(x.clone());
        let short = match &self.down {
            Some(d) => d.forward(x),
            None => x,
        };
        burn::tensor::activation::relu(self.conv2.forward_linear(mid) + short)
    }
}

/// One decoder level: conv `up{i}.0` at the coarse resolution, 2× upsampling,
/// conv `up{i}.1` on `[upsampled ; skip]`, then a DE module.
#[derive(Module, Debug)]
pub struct UpBlock {
    /// `up{i}.0`, 3×3 ELU.
    pub conv0: ConvBn,
    /// `up{i}.1`, 3×3 ELU over the concatenation with the skip.
    pub conv1: ConvBn,
    /// DE module after the block.
    pub de: Option<DeModule>,
}

/// DepthNet (training form, with batch norm).
#[derive(Module, Debug)]
pub struct DepthNet {
    /// `depth.enc.stem`: 7×7/2, ReLU.
    pub stem: ConvBn,
    /// `depth.enc.layer{1..4}.{0,1}`, 8 blocks, stage-major.
    pub blocks: Vec<BasicBlock>,
    /// DE after each encoder stage (`depth.enc.layer{1..4}.de`).
    pub enc_de: Vec<DeModule>,
    /// Decoder levels, coarsest first (`depth.dec.up4` … `up0`).
    pub up: Vec<UpBlock>,
    /// `depth.dec.disp`: 3×3 → 1 channel, softplus (no batch norm).
    pub disp: Conv,
    /// Training-only depth heads on the decoder levels `up1`, `up2`, …
    /// (½, ¼, … resolution), like `disp` (monodepth2's multi-scale
    /// estimation; see [`DepthNet::with_coarse_heads`]). Not exported: the
    /// core runs `disp` alone. Empty unless the training config asks.
    pub coarse: Vec<Conv>,
    /// The spec it was built from.
    #[module(skip)]
    pub spec: NetSpec,
}

impl DepthNet {
    /// Builds DepthNet for `spec` (its widths, DE setting, upsampling, depth
    /// head) with the default [`ModelInit`].
    pub fn new(spec: &NetSpec, device: &Device) -> DepthNet {
        DepthNet::with_init(spec, &ModelInit::default(), device)
    }

    /// Builds DepthNet for `spec`, its head started as `init` says.
    pub fn with_init(spec: &NetSpec, init: &ModelInit, device: &Device) -> DepthNet {
        let enc: Vec<usize> = spec.enc_widths.iter().map(|&c| c as usize).collect();
        let dec: Vec<usize> = spec.dec_widths.iter().map(|&c| c as usize).collect();
        let stem = ConvBn::new(3, enc[0], 7, 2, Act::Relu, device);
        let mut blocks = Vec::new();
        let mut enc_de = Vec::new();
        let mut c = enc[0];
        for stage in 1..5 {
            let s = if stage == 1 { 1 } else { 2 };
            blocks.push(BasicBlock::new(c, enc[stage], s, device));
            blocks.push(BasicBlock::new(enc[stage], enc[stage], 1, device));
            c = enc[stage];
            if spec.de_modules {
                enc_de.push(DeModule::new(c, spec.de_hidden(c as u16) as usize, device));
            }
        }
        let mut up = Vec::new();
        for i in (0..5).rev() {
            let skip = if i > 0 { enc[i - 1] } else { 0 };
            let conv0 = ConvBn::new(c, dec[i], 3, 1, Act::Elu, device);
            let conv1 = ConvBn::new(dec[i] + skip, dec[i], 3, 1, Act::Elu, device);
            let de = spec.de_modules.then(|| DeModule::new(dec[i], spec.de_hidden(dec[i] as u16) as usize, device));
            up.push(UpBlock { conv0, conv1, de });
            c = dec[i];
        }
        let disp = Conv::new(c, 1, 3, 1, Some(init.depth_bias), Init::Normal(0.01), device);
        DepthNet { stem, blocks, enc_de, up, disp, coarse: Vec::new(), spec: *spec }
    }

    /// Adds depth heads on the `levels` decoder levels below full resolution
    /// (`up1` … `up{levels}`, at most 4), started as `disp` is. Their random
    /// weights are drawn after everything else, so a run without them keeps
    /// its initial weights.
    pub fn with_coarse_heads(mut self, levels: usize, init: &ModelInit, device: &Device) -> DepthNet {
        let dec = self.spec.dec_widths;
        self.coarse =
            (1..=levels.min(4)).map(|i| Conv::new(dec[i] as usize, 1, 3, 1, Some(init.depth_bias), Init::Normal(0.01), device)).collect();
        self
    }

    /// Depth `[B, 1, H, W]` (network units) of normalised input `[B, 3, H, W]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        self.decode(x, false).swap_remove(0)
    }

    /// Depth of images in `[0, 1]` (`[B, 3, H, W]`) from `disp` and from each
    /// coarse head, finest first, each `[B, 1, H, W]` (the coarse ones
    /// bilinearly upsampled from their level). Only `disp` without coarse heads.
    pub fn forward_images_all_levels(&self, images: Tensor<4>) -> Vec<Tensor<4>> {
        self.decode(normalise(images, self.spec.input_mean, self.spec.input_std), true)
    }

    /// `disp`'s depth first, then (with `coarse`) the coarse heads', finest
    /// first, upsampled to the input's resolution.
    fn decode(&self, x: Tensor<4>, coarse: bool) -> Vec<Tensor<4>> {
        let [_, _, h, w] = x.dims();
        let e0 = self.stem.forward(x);
        let pool = MaxPoolOptions::new([3, 3]).with_stride([2, 2]).with_padding([1, 1]);
        let mut x = max_pool2d(e0.clone(), pool);
        let mut skips = vec![e0];
        let mut levels = Vec::new();
        for stage in 0..4 {
            x = self.blocks[2 * stage].forward(x);
            x = self.blocks[2 * stage + 1].forward(x);
            if let Some(de) = self.enc_de.get(stage) {
                x = de.forward(x);
            }
            skips.push(x.clone());
        }
        for (k, blk) in self.up.iter().enumerate() {
            let i = 4 - k;
            x = upsample2x(blk.conv0.forward(x), self.spec.upsample);
            if i > 0 {
                x = Tensor::cat(vec![x, skips[i - 1].clone()], 1);
            }
            x = blk.conv1.forward(x);
            if let Some(de) = &blk.de {
                x = de.forward(x);
            }
            if let Some(head) = i.checked_sub(1).filter(|_| coarse).and_then(|j| self.coarse.get(j)) {
                levels.push(resize_bilinear(self.depth_head(head, x.clone()), [h, w]));
            }
        }
        levels.push(self.depth_head(&self.disp, x));
        levels.reverse();
        levels
    }

    /// `softplus(conv(x))·depth_scale + depth_offset`.
    fn depth_head(&self, conv: &Conv, x: Tensor<4>) -> Tensor<4> {
        softplus(conv.forward(x), 1.0) * self.spec.depth_scale + self.spec.depth_offset
    }

    /// Depth of images in `[0, 1]` (`[B, 3, H, W]`), normalised as the core does.
    pub fn forward_images(&self, images: Tensor<4>) -> Tensor<4> {
        self.forward(normalise(images, self.spec.input_mean, self.spec.input_std))
    }

    /// Every layer in `Program::build(spec, Net::Depth)` order, with the core's names.
    pub fn export_layers(&self) -> Vec<ExportLayer> {
        let mut out = vec![self.stem.export(layer_name("depth.enc.stem", None, None, ""))];
        for stage in 1..5u8 {
            for block in 0..2u8 {
                let b = &self.blocks[2 * (stage as usize - 1) + block as usize];
                let n = |leaf| layer_name("depth.enc.layer", Some(stage), Some(block), leaf);
                out.push(b.conv1.export(n("conv1")));
                if let Some(d) = &b.down {
                    out.push(d.export(n("down")));
                }
                out.push(b.conv2.export(n("conv2")));
            }
            if let Some(de) = self.enc_de.get(stage as usize - 1) {
                out.extend(de.export(&layer_name("depth.enc.layer", Some(stage), None, "")));
            }
        }
        for (k, blk) in self.up.iter().enumerate() {
            let i = (4 - k) as u8;
            out.push(blk.conv0.export(layer_name("depth.dec.up", Some(i), Some(0), "")));
            out.push(blk.conv1.export(layer_name("depth.dec.up", Some(i), Some(1), "")));
            if let Some(de) = &blk.de {
                out.extend(de.export(&layer_name("depth.dec.up", Some(i), None, "")));
            }
        }
        out.push(ExportLayer {
            name: layer_name("depth.dec.disp", None, None, ""),
            kind: ExportKind::Conv,
            weight: self.disp.weight.val(),
            bias: self.disp.bias.as_ref().map(|b| b.val()),
            bn: None,
            out_scale: None,
        });
        out
    }
}
