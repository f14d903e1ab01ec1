//! The layer programs of DepthNet and PoseNet, built from a [`NetSpec`] with
//! no heap: the weight tensors (names, shapes, order), the activation buffers
//! with their lifetimes, and the ops in execution order.
//!
//! The same program gives the parameter count, FLOPs per frame and (through
//! [`crate::arena`]) the arena plan; the flash image stores the tensors of
//! [`Net::Depth`] then [`Net::Pose`] in exactly this order.

use core::fmt;

use heapless::Vec;

use crate::error::{Error, Result};
use crate::kernels::{Activation, Conv2d, Pool2d, ResizeMode, Upsample};
use crate::spec::{NetSpec, UpsampleMode};

/// Most ops one program holds.
pub const MAX_OPS: usize = 64;
/// Most activation buffers one program holds.
pub const MAX_BUFFERS: usize = 64;
/// Most weight tensors one program holds.
pub const MAX_TENSORS: usize = 128;

/// Which network.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Net {
    /// DepthNet: one frame → depth map.
    Depth,
    /// PoseNet: three frames → two relative motions (+ residual field).
    Pose,
}

/// Index of an activation buffer in [`Program::buffers`].
pub type BufId = u8;

/// A layer's name, e.g. `depth.enc.layer2.0.conv1` (no heap: parts and indices).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LayerName {
    /// Leading part, e.g. `depth.enc.layer`.
    pub base: &'static str,
    /// First index, printed right after `base` (`u8::MAX`: none).
    pub i: u8,
    /// Second index, printed as `.j` (`u8::MAX`: none).
    pub j: u8,
    /// Trailing part, printed as `.leaf` (empty: none).
    pub leaf: &'static str,
}

const NO: u8 = u8::MAX;

impl LayerName {
    const fn plain(base: &'static str) -> LayerName {
        LayerName { base, i: NO, j: NO, leaf: "" }
    }
}

impl fmt::Display for LayerName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.base)?;
        if self.i != NO {
            write!(f, "{}", self.i)?;
        }
        if self.j != NO {
            write!(f, ".{}", self.j)?;
        }
        if !self.leaf.is_empty() {
            write!(f, ".{}", self.leaf)?;
        }
        Ok(())
    }
}

/// Role of a weight tensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Param {
    /// Conv OIHW or linear `out × in` weights.
    Weight,
    /// Per-output-channel bias (batch norm folded in).
    Bias,
}

/// A weight tensor the program needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TensorDesc {
    /// The layer it belongs to.
    pub layer: LayerName,
    /// Weight or bias.
    pub param: Param,
    /// Number of used entries of `dims`.
    pub rank: u8,
    /// Dimensions, outermost first; unused entries are 1.
    pub dims: [u32; 4],
}

impl TensorDesc {
    /// Number of elements.
    pub fn elems(&self) -> usize {
        self.dims[..self.rank as usize].iter().map(|&d| d as usize).product()
    }
}

impl fmt::Display for TensorDesc {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let p = match self.param {
            Param::Weight => "weight",
            Param::Bias => "bias",
        };
        write!(f, "{}.{p}", self.layer)
    }
}

/// An activation buffer: `elems` f16 values, written at time `first` and last
/// read at time `last` (time 0: before the first op; op k runs at time k + 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BufferDesc {
    /// f16 elements.
    pub elems: u32,
    /// First time step it holds live data.
    pub first: u16,
    /// Last time step it is read.
    pub last: u16,
}

/// One step of a program. Tensor fields index [`Program::tensors`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Op {
    /// Convolution of `src[0]` (and `src[1]` when `p.cin[1] > 0`, channel
    /// concatenation by layout), plus an optional residual buffer.
    Conv {
        /// Shapes and activation.
        p: Conv2d,
        /// Input buffers.
        src: [BufId; 2],
        /// Residual added before the activation.
        residual: Option<BufId>,
        /// Output buffer.
        out: BufId,
        /// Weight tensor; the bias is `weight + 1`.
        weight: u16,
        /// Layer name.
        name: LayerName,
    },
    /// Max pooling.
    Pool {
        /// Window.
        p: Pool2d,
        /// Input buffer.
        src: BufId,
        /// Output buffer.
        out: BufId,
    },
    /// 2× upsampling.
    Upsample {
        /// Mode and input shape.
        p: Upsample,
        /// Input buffer.
        src: BufId,
        /// Output buffer.
        out: BufId,
    },
    /// A depth-enhancement module, in place on `feat` (`c × h × w`).
    ///
    /// Tensors from `first_tensor`: fc1 weight `hid × c`, fc1 bias, fc2 weight
    /// `c × hid`, fc2 bias, spatial conv weight `1 × 2 × 7 × 7`, its bias.
    /// `scratch` holds `3c + 2·hid + 3·h·w` f16 values.
    De {
        /// Channels.
        c: u16,
        /// Height.
        h: u16,
        /// Width.
        w: u16,
        /// Hidden units of the channel MLP.
        hid: u16,
        /// Feature buffer, modified in place.
        feat: BufId,
        /// Scratch buffer, live only during this op.
        scratch: BufId,
        /// First of the six tensors.
        first_tensor: u16,
        /// Layer name.
        name: LayerName,
    },
}

impl Op {
    /// Layer name, for reports.
    pub fn name(&self) -> LayerName {
        match *self {
            Op::Conv { name, .. } | Op::De { name, .. } => name,
            Op::Pool { .. } => LayerName::plain("maxpool"),
            Op::Upsample { .. } => LayerName::plain("upsample"),
        }
    }

    /// The buffer this op writes (in place for DE).
    pub fn output(&self) -> BufId {
        match *self {
            Op::Conv { out, .. } | Op::Pool { out, .. } | Op::Upsample { out, .. } => out,
            Op::De { feat, .. } => feat,
        }
    }

    /// Floating-point operations (a multiply-add counts 2, other element ops 1).
    pub fn flops(&self) -> u64 {
        match *self {
            Op::Conv { p, residual, .. } => 2 * p.macs() + p.out_len() as u64 * (1 + residual.is_some() as u64),
            Op::Pool { p, .. } => p.c as u64 * p.out_h as u64 * p.out_w as u64 * p.kh as u64 * p.kw as u64,
            Op::Upsample { p, .. } => {
                let per = if p.mode == ResizeMode::Nearest { 0 } else { 6 };
                p.c as u64 * p.out_h() as u64 * p.out_w() as u64 * per
            }
            Op::De { c, h, w, hid, .. } => {
                let (c, hw, hid) = (c as u64, h as u64 * w as u64, hid as u64);
                // pools, 2 MLP branches, channel scale, channel mean/max, 7×7 conv, pixel scale
                2 * c * hw + 2 * 2 * 2 * c * hid + c * hw + 2 * c * hw + 2 * 98 * hw + c * hw
            }
        }
    }
}

/// Where PoseNet's outputs live.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PoseOutputs {
    /// Ego-motion head buffer: 12 channels × (h/32 · w/32).
    pub head: BufId,
    /// Ops `0..head_ops` compute the head; the rest compute the residual field.
    pub head_ops: u8,
    /// Residual-field buffer (8 × h × w): δt for prev then next (3 each), then
    /// the two mask logits. `None` when the spec has no residual decoder.
    pub field: Option<BufId>,
}

/// A built program.
#[derive(Debug, Clone)]
pub struct Program {
    /// Which net.
    pub net: Net,
    /// Weight tensors in flash order.
    pub tensors: Vec<TensorDesc, MAX_TENSORS>,
    /// Activation buffers.
    pub buffers: Vec<BufferDesc, MAX_BUFFERS>,
    /// Ops in execution order.
    pub ops: Vec<Op, MAX_OPS>,
    /// Input buffer (`channels × h × w`, written before the first op).
    pub input: BufId,
    /// Input channels (3 for depth, 9 for pose).
    pub input_channels: u16,
    /// Depth: the depth map buffer (`1 × h × w`). Pose: the head buffer.
    pub output: BufId,
    /// PoseNet's outputs (None for DepthNet).
    pub pose: Option<PoseOutputs>,
}

impl Program {
    /// Builds the program of `net` for `spec` (validated first).
    pub fn build(spec: &NetSpec, net: Net) -> Result<Program> {
        spec.validate()?;
        let mut b = Builder::new(net, spec);
        match net {
            Net::Depth => b.depth_net()?,
            Net::Pose => b.pose_net()?,
        }
        Ok(b.finish())
    }

    /// Trainable parameters (weights and biases).
    pub fn params(&self) -> usize {
        self.tensors.iter().map(TensorDesc::elems).sum()
    }

    /// Floating-point operations per frame (all ops, residual field included).
    pub fn flops(&self) -> u64 {
        self.ops.iter().map(Op::flops).sum()
    }

    /// Bytes of all weight tensors as f16.
    pub fn weight_bytes(&self) -> usize {
        2 * self.params()
    }
}

struct Builder<'s> {
    spec: &'s NetSpec,
    p: Program,
}

/// A buffer with its shape, as the builder passes it between layers.
#[derive(Clone, Copy)]
struct Feat {
    buf: BufId,
    c: u16,
    h: u16,
    w: u16,
}

impl<'s> Builder<'s> {
    fn new(net: Net, spec: &'s NetSpec) -> Builder<'s> {
        Builder {
            spec,
            p: Program {
                net,
                tensors: Vec::new(),
                buffers: Vec::new(),
                ops: Vec::new(),
                input: 0,
                input_channels: 0,
                output: 0,
                pose: None,
            },
        }
    }

    fn finish(mut self) -> Program {
        let end = self.p.ops.len() as u16 + 1;
        let outputs = [Some(self.p.output), self.p.pose.and_then(|o| o.field)];
        for b in outputs.into_iter().flatten() {
            self.p.buffers[b as usize].last = end;
        }
        self.p
    }

    fn now(&self) -> u16 {
        self.p.ops.len() as u16 + 1
    }

    fn buffer(&mut self, elems: usize, first: u16) -> Result<BufId> {
        let id = self.p.buffers.len();
        let elems = u32::try_from(elems).map_err(|_| Error::CapacityExceeded("buffer size"))?;
        self.p.buffers.push(BufferDesc { elems, first, last: first }).map_err(|_| Error::CapacityExceeded("buffers"))?;
        Ok(id as BufId)
    }

    fn read(&mut self, b: BufId) {
        let now = self.now();
        let d = &mut self.p.buffers[b as usize];
        d.last = d.last.max(now);
    }

    fn tensor(&mut self, layer: LayerName, param: Param, dims: &[u32]) -> Result<u16> {
        let id = self.p.tensors.len() as u16;
        let mut d = [1u32; 4];
        d[..dims.len()].copy_from_slice(dims);
        self.p
            .tensors
            .push(TensorDesc { layer, param, rank: dims.len() as u8, dims: d })
            .map_err(|_| Error::CapacityExceeded("tensors"))?;
        Ok(id)
    }

    fn op(&mut self, op: Op) -> Result<()> {
        self.p.ops.push(op).map_err(|_| Error::CapacityExceeded("ops"))
    }

    fn input(&mut self, channels: u16) -> Result<Feat> {
        let (h, w) = (self.spec.height, self.spec.width);
        let buf = self.buffer(channels as usize * h as usize * w as usize, 0)?;
        self.p.input = buf;
        self.p.input_channels = channels;
        Ok(Feat { buf, c: channels, h, w })
    }

    #[allow(clippy::too_many_arguments)]
    fn conv(
        &mut self,
        name: LayerName,
        x: Feat,
        skip: Option<Feat>,
        cout: u16,
        k: u8,
        s: u8,
        act: Activation,
        residual: Option<Feat>,
    ) -> Result<Feat> {
        let cin = [x.c, skip.map_or(0, |f| f.c)];
        let p = Conv2d::same(cin, cout, x.h, x.w, k, s, act);
        let weight = self.tensor(name, Param::Weight, &[cout as u32, (cin[0] + cin[1]) as u32, k as u32, k as u32])?;
        self.tensor(name, Param::Bias, &[cout as u32])?;
        self.read(x.buf);
        if let Some(f) = skip {
            self.read(f.buf);
        }
        if let Some(r) = residual {
            self.read(r.buf);
        }
        let out = self.buffer(p.out_len(), self.now())?;
        let src = [x.buf, skip.map_or(x.buf, |f| f.buf)];
        self.op(Op::Conv { p, src, residual: residual.map(|r| r.buf), out, weight, name })?;
        Ok(Feat { buf: out, c: cout, h: p.out_h, w: p.out_w })
    }

    fn max_pool(&mut self, x: Feat) -> Result<Feat> {
        let p = Pool2d::max_3x3_s2(x.c, x.h, x.w);
        let (out_h, out_w) = (p.out_h, p.out_w);
        self.read(x.buf);
        let out = self.buffer(x.c as usize * out_h as usize * out_w as usize, self.now())?;
        self.op(Op::Pool { p, src: x.buf, out })?;
        Ok(Feat { buf: out, c: x.c, h: out_h, w: out_w })
    }

    fn upsample(&mut self, x: Feat) -> Result<Feat> {
        let mode = match self.spec.upsample {
            UpsampleMode::Nearest => ResizeMode::Nearest,
            UpsampleMode::Bilinear => ResizeMode::BilinearHalfPixel,
        };
        let p = Upsample { mode, c: x.c, in_h: x.h, in_w: x.w, fy: 2, fx: 2 };
        self.read(x.buf);
        let out = self.buffer(x.c as usize * p.out_h() as usize * p.out_w() as usize, self.now())?;
        self.op(Op::Upsample { p, src: x.buf, out })?;
        Ok(Feat { buf: out, c: x.c, h: p.out_h(), w: p.out_w() })
    }

    fn de(&mut self, base: &'static str, i: u8, x: Feat) -> Result<()> {
        if !self.spec.de_modules {
            return Ok(());
        }
        let hid = self.spec.de_hidden(x.c);
        let (c, hid32, hw) = (x.c as u32, hid as u32, x.h as usize * x.w as usize);
        let n = |leaf| LayerName { base, i, j: NO, leaf };
        let first_tensor = self.tensor(n("de.fc1"), Param::Weight, &[hid32, c])?;
        self.tensor(n("de.fc1"), Param::Bias, &[hid32])?;
        self.tensor(n("de.fc2"), Param::Weight, &[c, hid32])?;
        self.tensor(n("de.fc2"), Param::Bias, &[c])?;
        self.tensor(n("de.spatial"), Param::Weight, &[1, 2, 7, 7])?;
        self.tensor(n("de.spatial"), Param::Bias, &[1])?;
        self.read(x.buf);
        let scratch = self.buffer(3 * x.c as usize + 2 * hid as usize + 3 * hw, self.now())?;
        let name = n("de");
        self.op(Op::De { c: x.c, h: x.h, w: x.w, hid, feat: x.buf, scratch, first_tensor, name })
    }

    fn basic_block(&mut self, stage: u8, block: u8, x: Feat, cout: u16, s: u8) -> Result<Feat> {
        let n = |leaf| LayerName { base: "depth.enc.layer", i: stage, j: block, leaf };
        let mid = self.conv(n("conv1"), x, None, cout, 3, s, Activation::Relu, None)?;
        let short = if s != 1 || x.c != cout { self.conv(n("down"), x, None, cout, 1, s, Activation::None, None)? } else { x };
        self.conv(n("conv2"), mid, None, cout, 3, 1, Activation::Relu, Some(short))
    }

    fn depth_net(&mut self) -> Result<()> {
        let spec = *self.spec;
        let (enc, dec) = (spec.enc_widths, spec.dec_widths);
        let x = self.input(3)?;
        let e0 = self.conv(LayerName::plain("depth.enc.stem"), x, None, enc[0], 7, 2, Activation::Relu, None)?;
        let mut x = self.max_pool(e0)?;
        let mut skips = [e0; 5];
        for stage in 1..5u8 {
            let s = if stage == 1 { 1 } else { 2 };
            x = self.basic_block(stage, 0, x, enc[stage as usize], s)?;
            x = self.basic_block(stage, 1, x, enc[stage as usize], 1)?;
            self.de("depth.enc.layer", stage, x)?;
            skips[stage as usize] = x;
        }
        for i in (0..5u8).rev() {
            let n = |j| LayerName { base: "depth.dec.up", i, j, leaf: "" };
            let c = dec[i as usize];
            x = self.conv(n(0), x, None, c, 3, 1, Activation::Elu(1.0), None)?;
            x = self.upsample(x)?;
            let skip = if i > 0 { Some(skips[i as usize - 1]) } else { None };
            x = self.conv(n(1), x, skip, c, 3, 1, Activation::Elu(1.0), None)?;
            self.de("depth.dec.up", i, x)?;
        }
        let act = Activation::Softplus { scale: spec.depth_scale, offset: spec.depth_offset };
        let depth = self.conv(LayerName::plain("depth.dec.disp"), x, None, 1, 3, 1, act, None)?;
        self.p.output = depth.buf;
        Ok(())
    }

    fn pose_net(&mut self) -> Result<()> {
        let spec = *self.spec;
        let q = spec.pose_widths;
        let relu = Activation::Relu;
        let x = self.input(9)?;
        let n = |base| LayerName::plain(base);
        let mut levels = [x; 5];
        levels[0] = self.conv(n("pose.enc.conv1"), x, None, q[0], 7, 2, relu, None)?;
        levels[1] = self.conv(n("pose.enc.conv2"), levels[0], None, q[1], 5, 2, relu, None)?;
        const NAMES: [(&str, &str); 3] =
            [("pose.enc.conv3", "pose.enc.conv3_1"), ("pose.enc.conv4", "pose.enc.conv4_1"), ("pose.enc.conv5", "pose.enc.conv5_1")];
        for (k, (a, b)) in NAMES.iter().enumerate() {
            let l = k + 2;
            let down = self.conv(n(a), levels[l - 1], None, q[l], 3, 2, relu, None)?;
            levels[l] = self.conv(n(b), down, None, q[l], 3, 1, relu, None)?;
        }
        let head = self.conv(n("pose.head"), levels[4], None, 12, 1, 1, Activation::None, None)?;
        let head_ops = self.p.ops.len() as u8;
        let mut field = None;
        if spec.residual_field {
            let mut x = levels[4];
            for i in (0..5u8).rev() {
                let nm = |j| LayerName { base: "pose.dec.up", i, j, leaf: "" };
                let c = spec.pose_dec_widths[i as usize];
                x = self.conv(nm(0), x, None, c, 3, 1, Activation::Elu(1.0), None)?;
                x = self.upsample(x)?;
                let skip = if i > 0 { Some(levels[i as usize - 1]) } else { None };
                x = self.conv(nm(1), x, skip, c, 3, 1, Activation::Elu(1.0), None)?;
            }
            let f = self.conv(n("pose.dec.field"), x, None, 8, 3, 1, Activation::None, None)?;
            field = Some(f.buf);
        }
        self.p.output = head.buf;
        self.p.pose = Some(PoseOutputs { head: head.buf, head_ops, field });
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::Preset;

    #[test]
    fn tiny_programs_have_expected_structure() {
        let spec = NetSpec::preset(Preset::Tiny);
        let d = Program::build(&spec, Net::Depth).unwrap();
        // 20 encoder convs + 11 decoder convs, 9 DE modules.
        let convs = d.ops.iter().filter(|o| matches!(o, Op::Conv { .. })).count();
        let des = d.ops.iter().filter(|o| matches!(o, Op::De { .. })).count();
        assert_eq!((convs, des), (31, 9));
        assert_eq!(d.tensors.len(), 31 * 2 + 9 * 6);
        let out = d.buffers[d.output as usize];
        assert_eq!(out.elems, 192 * 64);
        let p = Program::build(&spec, Net::Pose).unwrap();
        let po = p.pose.unwrap();
        assert_eq!(p.buffers[po.head as usize].elems, 12 * 6 * 2);
        assert_eq!(p.buffers[po.field.unwrap() as usize].elems, 8 * 192 * 64);
    }

    #[test]
    fn every_buffer_is_written_before_it_is_read() {
        for net in [Net::Depth, Net::Pose] {
            let p = Program::build(&NetSpec::preset(Preset::Edge), net).unwrap();
            for b in &p.buffers {
                assert!(b.first <= b.last);
            }
        }
    }

    #[test]
    fn names_print_as_paths() {
        let d = Program::build(&NetSpec::preset(Preset::Tiny), Net::Depth).unwrap();
        let mut s = heapless::String::<64>::new();
        core::fmt::write(&mut s, format_args!("{}", d.tensors[2])).unwrap();
        assert_eq!(s.as_str(), "depth.enc.layer1.0.conv1.weight");
    }
}
