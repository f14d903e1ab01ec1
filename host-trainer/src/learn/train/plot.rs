//! Training curves as PNG: one panel per loss term (raw and a moving average),
//! drawn like `crate::eval::plot` (plotters into memory, retried without text
//! when no font is available, written atomically).

use std::path::Path;

use anyhow::anyhow;
use image::codecs::png::PngEncoder;
use image::{ImageBuffer, Rgb};
use plotters::prelude::*;

use crate::atomic_write::write_atomic;

const RAW: RGBColor = RGBColor(180, 180, 200);
const AVG: RGBColor = RGBColor(214, 39, 40);

/// A named curve over steps.
#[derive(Debug, Clone)]
pub struct Curve {
    /// Panel title.
    pub name: String,
    /// `(step, value)` points.
    pub points: Vec<(f64, f64)>,
}

fn moving_average(p: &[(f64, f64)], k: usize) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(p.len());
    let mut sum = 0.0;
    for i in 0..p.len() {
        sum += p[i].1;
        if i >= k {
            sum -= p[i - k].1;
        }
        let n = (i + 1).min(k) as f64;
        out.push((p[i].0, sum / n));
    }
    out
}

type DrawResult = Result<(), Box<dyn std::error::Error + 'static>>;

fn draw(buf: &mut [u8], size: (u32, u32), curves: &[Curve], with_text: bool) -> DrawResult {
    let root = BitMapBackend::with_buffer(buf, size).into_drawing_area();
    root.fill(&WHITE)?;
    let cols = 3usize;
    let rows = curves.len().div_ceil(cols).max(1);
    let areas = root.split_evenly((rows, cols));
    for (c, area) in curves.iter().zip(areas.iter()) {
        let finite: Vec<(f64, f64)> = c.points.iter().copied().filter(|p| p.1.is_finite()).collect();
        if finite.is_empty() {
            continue;
        }
        let (x0, x1) = (finite[0].0, finite[finite.len() - 1].0.max(finite[0].0 + 1.0));
        let (mut lo, mut hi) = finite.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.1), b.max(p.1)));
        if hi - lo < 1e-12 {
            lo -= 1.0;
            hi += 1.0;
        }
        let pad = 0.05 * (hi - lo);
        let mut b = ChartBuilder::on(area);
        b.margin(8).x_label_area_size(if with_text { 22 } else { 4 }).y_label_area_size(if with_text { 52 } else { 4 });
        if with_text {
            b.caption(&c.name, ("sans-serif", 15));
        }
        let mut chart = b.build_cartesian_2d(x0..x1, (lo - pad)..(hi + pad))?;
        let mut mesh = chart.configure_mesh();
        mesh.x_labels(4).y_labels(4);
        if !with_text {
            mesh.disable_x_mesh().disable_y_mesh().x_labels(0).y_labels(0);
        }
        mesh.draw()?;
        chart.draw_series(LineSeries::new(finite.iter().copied(), &RAW))?;
        let k = (finite.len() / 50).max(1);
        chart.draw_series(LineSeries::new(moving_average(&finite, k), AVG.stroke_width(2)))?;
    }
    root.present()?;
    Ok(())
}

/// Writes `curves` as a grid of panels to `path`.
pub fn plot_curves(path: &Path, curves: &[Curve]) -> anyhow::Result<()> {
    let rows = curves.len().div_ceil(3).max(1) as u32;
    let (w, h) = (1200u32, 260 * rows);
    let mut last = String::new();
    for with_text in [true, false] {
        let mut buf = vec![255u8; (w * h * 3) as usize];
        match draw(&mut buf, (w, h), curves, with_text) {
            Ok(()) => {
                let img: ImageBuffer<Rgb<u8>, Vec<u8>> = ImageBuffer::from_raw(w, h, buf).ok_or_else(|| anyhow!("bad buffer"))?;
                let mut bytes = Vec::new();
                img.write_with_encoder(PngEncoder::new(&mut bytes))?;
                return write_atomic(path, &bytes);
            }
            Err(e) => last = e.to_string(),
        }
    }
    Err(anyhow!("drawing {}: {last}", path.display()))
}
