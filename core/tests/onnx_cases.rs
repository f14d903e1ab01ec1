//! Every kernel on the ONNX project's own conformance cases of its operator
//! (`shared/data/onnx-node-cases`), within fp16 rounding: our operators mean
//! what ONNX Runtime, tract and TensorRT mean, which the ONNX export relies on.
//!
//! Inputs are rounded to f16 before the kernel runs; the expected outputs are
//! the suite's f32 results. Bound per element: `|y − e| ≤ 2⁻⁹ · (|e| + m)`,
//! where `m` is the magnitude the output is built from (Σ|w|·max|x| for a
//! conv, max|x| for pooling, resizing and element-wise ops): four f16
//! roundings' worth (inputs, weights, output), which no wrong operator passes.
//!
//! Cases outside the operators' use here are skipped by rule, and the test
//! asserts how many cases of each operator ran: ConvTranspose (the decoders
//! upsample then convolve), Resize by sizes, cubic, antialiased, cropping or
//! axes-restricted resizes, reductions over empty tensors, and Add, Mul and
//! Concat, which the core has no kernels for (a convolution adds its
//! residual and reads its two inputs in place).

mod common;

use std::collections::BTreeMap;

use dpvo_core::kernels::{self, pool_out_size, Activation, Conv2d, Pool2d, PoolKind, ResizeMode, Upsample};
use half::f16;
use serde_json::Value;

struct Tensor {
    shape: Vec<usize>,
    data: Vec<f32>,
}

fn tensor(v: &Value) -> Option<Tensor> {
    if v.get("absent").is_some() {
        return None;
    }
    let shape = v["shape"].as_array()?.iter().map(|d| d.as_u64().unwrap() as usize).collect();
    let data = v["data"].as_array()?.iter().map(|d| d.as_f64().unwrap_or(f64::NAN) as f32).collect();
    Some(Tensor { shape, data })
}

fn f16s(d: &[f32]) -> Vec<f16> {
    d.iter().map(|&v| f16::from_f32(v)).collect()
}

fn ints(attrs: &Value, key: &str) -> Option<Vec<i64>> {
    attrs.get(key).map(|a| a.as_array().unwrap().iter().map(|v| v.as_i64().unwrap()).collect())
}

fn check(name: &str, got: &[f16], want: &Tensor, mag: f32) {
    assert_eq!(got.len(), want.data.len(), "{name}: output length");
    for (i, (g, &e)) in got.iter().zip(&want.data).enumerate() {
        let tol = (e.abs() + mag) / 512.0 + 1e-7;
        assert!((g.to_f32() - e).abs() <= tol, "{name}[{i}]: got {} want {e} (tol {tol})", g.to_f32());
    }
}

fn max_abs(d: &[f32]) -> f32 {
    d.iter().fold(0.0f32, |a, v| a.max(v.abs()))
}

/// Pads (begin, end) per spatial axis from ONNX attributes, for input `n`.
fn pads_for(attrs: &Value, axis: usize, rank: usize, n: usize, k: usize, s: usize, d: usize) -> (usize, usize) {
    match attrs.get("auto_pad").and_then(|v| v.as_str()) {
        Some(mode @ ("SAME_UPPER" | "SAME_LOWER")) => {
            let out = n.div_ceil(s);
            let total = ((out - 1) * s + (k - 1) * d + 1).saturating_sub(n);
            let small = total / 2;
            if mode == "SAME_UPPER" {
                (small, total - small)
            } else {
                (total - small, small)
            }
        }
        _ => match ints(attrs, "pads") {
            Some(p) => (p[axis] as usize, p[axis + rank] as usize),
            None => (0, 0),
        },
    }
}

/// Spatial shape (h, w) of an NCHW or NCW tensor, and its batch·channel count.
fn spatial(shape: &[usize]) -> (usize, usize, usize) {
    match shape.len() {
        3 => (shape[0] * shape[1], 1, shape[2]),
        4 => (shape[0] * shape[1], shape[2], shape[3]),
        _ => panic!("unsupported rank {shape:?}"),
    }
}

fn run_conv(name: &str, attrs: &Value, x: &Tensor, w: &Tensor, want: &Tensor) {
    let (c, h, wd) = spatial(&x.shape);
    let (cout, kh, kw) = (w.shape[0], w.shape[2], w.shape[3]);
    let s = ints(attrs, "strides").unwrap_or(vec![1, 1]);
    let (pt, pb) = pads_for(attrs, 0, 2, h, kh, s[0] as usize, 1);
    let (pl, pr) = pads_for(attrs, 1, 2, wd, kw, s[1] as usize, 1);
    let out_h = (h + pt + pb - kh) / s[0] as usize + 1;
    let out_w = (wd + pl + pr - kw) / s[1] as usize + 1;
    let p = Conv2d {
        cin: [c as u16, 0],
        cout: cout as u16,
        in_h: h as u16,
        in_w: wd as u16,
        out_h: out_h as u16,
        out_w: out_w as u16,
        kh: kh as u8,
        kw: kw as u8,
        sh: s[0] as u8,
        sw: s[1] as u8,
        pad_top: pt as u8,
        pad_left: pl as u8,
        act: Activation::None,
    };
    let mut y = vec![f16::ZERO; p.out_len()];
    let b = vec![f16::ZERO; cout];
    kernels::conv2d(&p, &f16s(&x.data), &[], &f16s(&w.data), &b, None, &mut y).unwrap();
    let mag = w.data.iter().map(|v| v.abs()).sum::<f32>() * max_abs(&x.data);
    check(name, &y, want, mag);
}

fn run_pool(name: &str, op: &str, attrs: &Value, x: &Tensor, want: &Tensor) {
    let (c, h, w) = spatial(&x.shape);
    let one_d = x.shape.len() == 3;
    let k = ints(attrs, "kernel_shape").unwrap();
    let (kh, kw) = if one_d { (1, k[0] as usize) } else { (k[0] as usize, k[1] as usize) };
    let get2 = |key: &str| -> (usize, usize) {
        match ints(attrs, key) {
            Some(v) if one_d => (1, v[0] as usize),
            Some(v) => (v[0] as usize, v[1] as usize),
            None => (1, 1),
        }
    };
    let (sh, sw) = get2("strides");
    let (dh, dw) = get2("dilations");
    let ceil = attrs.get("ceil_mode").and_then(|v| v.as_i64()) == Some(1);
    let (pt, pb, pl, pr) = if one_d {
        let (a, b) = pads_for(attrs, 0, 1, w, kw, sw, dw);
        (0, 0, a, b)
    } else {
        let (a, b) = pads_for(attrs, 0, 2, h, kh, sh, dh);
        let (l, r) = pads_for(attrs, 1, 2, w, kw, sw, dw);
        (a, b, l, r)
    };
    let kind = if op == "MaxPool" {
        PoolKind::Max
    } else {
        PoolKind::Avg { count_include_pad: attrs.get("count_include_pad").and_then(|v| v.as_i64()) == Some(1) }
    };
    let out_h = pool_out_size(h as u16, kh as u8, sh as u8, dh as u8, pt as u8, pb as u8, ceil);
    let out_w = pool_out_size(w as u16, kw as u8, sw as u8, dw as u8, pl as u8, pr as u8, ceil);
    let p = Pool2d {
        kind,
        c: c as u16,
        in_h: h as u16,
        in_w: w as u16,
        out_h,
        out_w,
        kh: kh as u8,
        kw: kw as u8,
        sh: sh as u8,
        sw: sw as u8,
        dh: dh as u8,
        dw: dw as u8,
        pads: [pt as u8, pl as u8, pb as u8, pr as u8],
    };
    let mut y = vec![f16::ZERO; c * out_h as usize * out_w as usize];
    kernels::pool2d(&p, &f16s(&x.data), &mut y).unwrap();
    check(name, &y, want, max_abs(&x.data));
}

/// Returns false when the resize case is outside what the nets use.
fn run_resize(name: &str, attrs: &Value, inputs: &[Option<Tensor>], want: &Tensor) -> bool {
    let x = inputs[0].as_ref().unwrap();
    let scales = match inputs.iter().skip(1).flatten().find(|t| t.shape == [4]) {
        Some(s) if inputs.len() <= 3 || inputs.get(3).map_or(true, |t| t.is_none()) => s.data.clone(),
        _ => return false,
    };
    if attrs.get("axes").is_some() || attrs.get("antialias").is_some() || scales[0] != 1.0 || scales[1] != 1.0 {
        return false;
    }
    if scales[2].fract() != 0.0 || scales[3].fract() != 0.0 || scales[2] < 1.0 || scales[3] < 1.0 {
        return false;
    }
    let mode = attrs.get("mode").and_then(|v| v.as_str()).unwrap_or("nearest");
    let ctm = attrs.get("coordinate_transformation_mode").and_then(|v| v.as_str()).unwrap_or("half_pixel");
    let nearest_mode = attrs.get("nearest_mode").and_then(|v| v.as_str()).unwrap_or("round_prefer_floor");
    let rmode = match (mode, ctm) {
        // With integer factors, half_pixel + round_prefer_floor and asymmetric + floor both pick floor(o / f).
        ("nearest", "half_pixel") if nearest_mode == "round_prefer_floor" => ResizeMode::Nearest,
        ("nearest", "asymmetric") if nearest_mode == "floor" => ResizeMode::Nearest,
        ("linear", "half_pixel") => ResizeMode::BilinearHalfPixel,
        ("linear", "align_corners") => ResizeMode::BilinearAlignCorners,
        _ => return false,
    };
    let (c, h, w) = spatial(&x.shape);
    let p = Upsample { mode: rmode, c: c as u16, in_h: h as u16, in_w: w as u16, fy: scales[2] as u8, fx: scales[3] as u8 };
    let mut y = vec![f16::ZERO; c * p.out_h() as usize * p.out_w() as usize];
    kernels::upsample(&p, &f16s(&x.data), &mut y).unwrap();
    check(name, &y, want, max_abs(&x.data));
    true
}

fn run_reduce(name: &str, op: &str, attrs: &Value, inputs: &[Option<Tensor>], want: &Tensor) -> bool {
    let x = inputs[0].as_ref().unwrap();
    if x.data.is_empty() {
        return false;
    }
    let rank = x.shape.len();
    let mut axes: Vec<usize> = match inputs.get(1).and_then(|t| t.as_ref()) {
        Some(a) => a.data.iter().map(|&v| (v as i64).rem_euclid(rank as i64) as usize).collect(),
        None => ints(attrs, "axes").map(|v| v.iter().map(|&a| a.rem_euclid(rank as i64) as usize).collect()).unwrap_or_default(),
    };
    if axes.is_empty() {
        axes = (0..rank).collect();
    }
    axes.sort();
    // Contiguous axes only: [outer, reduced, inner] → channel_mean_max on each outer block.
    assert!(axes.windows(2).all(|w| w[1] == w[0] + 1), "{name}: non-contiguous axes");
    let outer: usize = x.shape[..axes[0]].iter().product();
    let c: usize = axes.iter().map(|&a| x.shape[a]).product();
    let inner: usize = x.shape[axes[axes.len() - 1] + 1..].iter().product();
    let xs = f16s(&x.data);
    let mut y = vec![];
    for o in 0..outer {
        let (mut mean, mut max) = (vec![f16::ZERO; inner], vec![f16::ZERO; inner]);
        kernels::channel_mean_max(c, inner, &xs[o * c * inner..(o + 1) * c * inner], &mut mean, &mut max).unwrap();
        y.extend(if op == "ReduceMean" { mean } else { max });
    }
    check(name, &y, want, max_abs(&x.data));
    true
}

#[test]
fn kernels_pass_the_onnx_conformance_cases_of_their_operators() {
    let dir = common::shared_data("onnx-node-cases");
    let mut ran: BTreeMap<String, usize> = BTreeMap::new();
    let mut skipped = vec![];
    let mut entries: Vec<_> =
        std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())).map(|e| e.unwrap().path()).collect();
    entries.sort();
    for path in entries {
        // Python writes ±inf as bare `Infinity` (not JSON); only the skipped empty-set case has it.
        let text = std::fs::read_to_string(&path).unwrap().replace("-Infinity", "null").replace("Infinity", "null");
        let case: Value = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let name = case["name"].as_str().unwrap().to_string();
        let op = case["op"].as_str().unwrap().to_string();
        let attrs = &case["attributes"];
        let inputs: Vec<Option<Tensor>> = case["inputs"].as_array().unwrap().iter().map(tensor).collect();
        let want = tensor(&case["outputs"][0]).unwrap();
        let x = inputs[0].as_ref().unwrap();
        let done = match op.as_str() {
            "Conv" => {
                run_conv(&name, attrs, x, inputs[1].as_ref().unwrap(), &want);
                true
            }
            "MaxPool" | "AveragePool" => {
                run_pool(&name, &op, attrs, x, &want);
                true
            }
            "GlobalAveragePool" | "GlobalMaxPool" => {
                let (c, h, w) = spatial(&x.shape);
                let (mut avg, mut max) = (vec![f16::ZERO; c], vec![f16::ZERO; c]);
                kernels::global_avg_max_pool(c, h * w, &f16s(&x.data), &mut avg, &mut max).unwrap();
                check(&name, if op == "GlobalMaxPool" { &max } else { &avg }, &want, max_abs(&x.data));
                true
            }
            "Relu" | "Elu" | "Sigmoid" | "Softplus" => {
                let act = match op.as_str() {
                    "Relu" => Activation::Relu,
                    "Elu" => Activation::Elu(attrs.get("alpha").and_then(|v| v.as_f64()).unwrap_or(1.0) as f32),
                    "Sigmoid" => Activation::Sigmoid,
                    _ => Activation::Softplus { scale: 1.0, offset: 0.0 },
                };
                // The activation every convolution ends in, on f16 inputs, rounded.
                let y: Vec<f16> = f16s(&x.data).iter().map(|v| f16::from_f32(act.apply(v.to_f32()))).collect();
                check(&name, &y, &want, 0.0);
                true
            }
            "Resize" | "Upsample" => run_resize(&name, attrs, &inputs, &want),
            "ReduceMean" | "ReduceMax" => run_reduce(&name, &op, attrs, &inputs, &want),
            _ => false,
        };
        if done {
            *ran.entry(op).or_default() += 1;
        } else {
            skipped.push(name);
        }
    }
    eprintln!("ran {ran:?}\nskipped {} cases: {skipped:?}", skipped.len());
    let expect = [
        ("Conv", 6),
        ("MaxPool", 14),
        ("AveragePool", 14),
        ("GlobalAveragePool", 2),
        ("GlobalMaxPool", 2),
        ("Relu", 1),
        ("Elu", 3),
        ("Sigmoid", 2),
        ("Softplus", 2),
        ("Resize", 3),
        ("Upsample", 1),
        ("ReduceMean", 8),
        ("ReduceMax", 8),
    ];
    for (op, n) in expect {
        assert_eq!(ran.get(op).copied().unwrap_or(0), n, "cases of {op} run");
    }
}
