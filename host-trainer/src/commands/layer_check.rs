//! Per-layer comparison of the fp16 core against the same network in f32
//! through tract (`dpvo check`'s per-layer table, and the bit-accuracy suite).
//!
//! The ONNX export is built with every op's output as a graph output
//! ([`onnx_model_probed`]); the core runs with an observer that copies each
//! op's output buffer right after the op (before the arena reuses it). Both
//! see the same input, so a layer's error is the error accumulated up to and
//! including it — the table shows where it grows.
//!
//! A layer's figures over all its elements and all the inputs seen:
//! `max |core − f32| / max |f32|` and the p99 of `|core − f32| / max |f32|`,
//! normalised by the layer's largest magnitude (per-element relative errors
//! are dominated by elements near zero, which ReLU layers are full of).

use dpvo_core::graph::Net;
use dpvo_core::{DepthNet, Frame, NetSpec, PoseNet};
use serde::Serialize;

use crate::deploy::onnx_export::{frame_chw, onnx_bytes, onnx_model_probed, Probe, TractNet};
use crate::learn::model::FoldedTensor;

/// One layer's error figures.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LayerError {
    /// `depth` or `pose`.
    pub net: &'static str,
    /// Op index in the core's program.
    pub op: usize,
    /// Layer name (`maxpool` / `upsample` for those ops).
    pub layer: String,
    /// `max |core − f32| / max |f32|`.
    pub norm_err_max: f64,
    /// p99 of `|core − f32| / max |f32|`.
    pub norm_err_p99: f64,
    /// `max |f32|` over the inputs seen.
    pub max_abs: f64,
}

/// Accumulates per-layer errors of one network over several inputs.
#[derive(Debug)]
pub struct LayerProbe {
    net: Net,
    spec: NetSpec,
    tract: TractNet,
    probes: Vec<Probe>,
    /// Per probe: every `|core − f32|`, and `max |f32|`.
    diffs: Vec<(Vec<f32>, f32)>,
}

impl LayerProbe {
    /// Builds the probed ONNX of `net` from the folded `tensors` and loads it in tract.
    pub fn new(spec: &NetSpec, net: Net, tensors: &[FoldedTensor]) -> anyhow::Result<LayerProbe> {
        let (model, probes) = onnx_model_probed(spec, net, tensors).map_err(|e| anyhow::anyhow!("probed ONNX export: {e}"))?;
        let channels = match net {
            Net::Depth => 3,
            Net::Pose => 9,
        };
        let tract = TractNet::load(&onnx_bytes(&model), channels, spec.height as usize, spec.width as usize)?;
        let diffs = vec![(Vec::new(), 0f32); probes.len()];
        Ok(LayerProbe { net, spec: *spec, tract, probes, diffs })
    }

    fn add(&mut self, input: &[f32], core: Vec<Vec<f32>>) -> anyhow::Result<()> {
        let outs = self.tract.run(input)?;
        for ((p, (d, m)), c) in self.probes.iter().zip(&mut self.diffs).zip(core) {
            let t = outs.get(p.output).ok_or_else(|| anyhow::anyhow!("tract gave no output for {}", p.layer))?;
            anyhow::ensure!(t.len() == c.len(), "{}: tract {} values, core {}", p.layer, t.len(), c.len());
            *m = t.iter().fold(*m, |a, v| a.max(v.abs()));
            d.extend(t.iter().zip(&c).map(|(a, b)| (a - b).abs()));
        }
        Ok(())
    }

    fn observer(&self) -> (Vec<Vec<f32>>, Vec<(usize, dpvo_core::graph::BufId, usize)>) {
        let want = self.probes.iter().map(|p| (p.op, p.buf, p.dims.iter().product())).collect();
        (vec![Vec::new(); self.probes.len()], want)
    }

    /// Runs DepthNet on `frame` (RGB8, network size) in tract and in `core`.
    pub fn add_depth(&mut self, core: &mut DepthNet<'_>, frame: &[u8]) -> anyhow::Result<()> {
        anyhow::ensure!(self.net == Net::Depth, "not a DepthNet probe");
        let (w, h) = (self.spec.width as usize, self.spec.height as usize);
        let (mut got, want) = self.observer();
        let mut depth = vec![0f32; w * h];
        core.run_observed(Frame::Rgb(frame), &mut depth, |op, arena, plan, _| copy_outputs(op, arena, plan, &want, &mut got))
            .map_err(|e| anyhow::anyhow!("core DepthNet: {e}"))?;
        self.add(&frame_chw(frame, w, h), got)
    }

    /// Runs PoseNet (with its residual field, when it has one) on the snippet
    /// `[prev, target, next]` (RGB8 each) in tract and in `core`.
    pub fn add_pose(&mut self, core: &mut PoseNet<'_>, frames: [&[u8]; 3]) -> anyhow::Result<()> {
        anyhow::ensure!(self.net == Net::Pose, "not a PoseNet probe");
        let (w, h) = (self.spec.width as usize, self.spec.height as usize);
        let (mut got, want) = self.observer();
        let mut field = vec![0f32; 6 * w * h];
        let field_out = core.has_field().then_some(&mut field[..]);
        let snippet = frames.map(Frame::Rgb);
        core.run_observed(snippet, field_out, |op, arena, plan, _| copy_outputs(op, arena, plan, &want, &mut got))
            .map_err(|e| anyhow::anyhow!("core PoseNet: {e}"))?;
        let input: Vec<f32> = frames.iter().flat_map(|f| frame_chw(f, w, h)).collect();
        self.add(&input, got)
    }

    /// The figures so far, one per op in program order.
    pub fn errors(&self) -> Vec<LayerError> {
        let net = match self.net {
            Net::Depth => "depth",
            Net::Pose => "pose",
        };
        self.probes
            .iter()
            .zip(&self.diffs)
            .map(|(p, (d, m))| {
                let scale = if *m > 0.0 { *m as f64 } else { 1.0 };
                let mut sorted: Vec<f32> = d.clone();
                sorted.sort_by(f32::total_cmp);
                let p99 = sorted.get(((sorted.len() as f64 * 0.99) as usize).min(sorted.len().saturating_sub(1))).copied().unwrap_or(0.0);
                LayerError {
                    net,
                    op: p.op,
                    layer: p.layer.clone(),
                    norm_err_max: sorted.last().copied().unwrap_or(0.0) as f64 / scale,
                    norm_err_p99: p99 as f64 / scale,
                    max_abs: *m as f64,
                }
            })
            .collect()
    }
}

/// The observer: after op `op`, copies the buffers the probes of that op name.
fn copy_outputs(
    op: usize,
    arena: &mut [half::f16],
    plan: &dpvo_core::arena::Plan,
    want: &[(usize, dpvo_core::graph::BufId, usize)],
    got: &mut [Vec<f32>],
) {
    for ((o, buf, n), g) in want.iter().zip(got.iter_mut()) {
        if *o == op {
            let r = plan.region(*buf);
            *g = arena[r.start..r.start + (*n).min(r.len)].iter().map(|v| v.to_f32()).collect();
        }
    }
}
