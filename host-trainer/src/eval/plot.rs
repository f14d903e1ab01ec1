//! PNG figures: trajectory top view, segment error against length, the
//! scale along the path, and a colour-mapped depth preview.
//!
//! Charts are drawn with plotters into memory and written atomically. Text
//! needs a system font (plotters' `ttf` feature); when none can be loaded the
//! chart is drawn again without any text (lines, markers and frame only), so a
//! machine without fonts still gets its figures.

use std::path::Path;

use anyhow::{anyhow, Context};
use image::codecs::png::PngEncoder;
use image::{ImageBuffer, Rgb};
use plotters::coord::Shift;
use plotters::prelude::*;

use super::odometry::{LengthErrors, OdometryReport};
use super::scale_drift::ScaleDrift;
use crate::atomic_write::write_atomic;

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
type DrawResult = Result<(), Box<dyn std::error::Error + 'static>>;

/// Ground-truth line colour.
const GT_COLOUR: RGBColor = RGBColor(20, 20, 20);
/// Estimate line colour.
const EST_COLOUR: RGBColor = RGBColor(214, 39, 40);
/// Rotation-error colour.
const ROT_COLOUR: RGBColor = RGBColor(31, 119, 180);

/// Encodes packed RGB8 pixels as PNG and writes them atomically to `path`.
fn write_rgb_png(path: &Path, rgb: Vec<u8>, w: u32, h: u32) -> anyhow::Result<()> {
    let img: ImageBuffer<Rgb<u8>, Vec<u8>> = ImageBuffer::from_raw(w, h, rgb).ok_or_else(|| anyhow!("pixel buffer is not {w}×{h}"))?;
    let mut bytes = Vec::new();
    img.write_with_encoder(PngEncoder::new(&mut bytes)).context("encoding PNG")?;
    write_atomic(path, &bytes)
}

/// Renders `draw(area, with_text)` into a `w × h` RGB buffer, retrying without
/// text if the first attempt fails (no usable font), and writes it to `path`.
fn render<F>(path: &Path, (w, h): (u32, u32), draw: F) -> anyhow::Result<()>
where
    F: Fn(&Area<'_>, bool) -> DrawResult,
{
    let mut last_err = None;
    for with_text in [true, false] {
        let mut buf = vec![255u8; (w * h * 3) as usize];
        let result = {
            let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
            draw(&root, with_text).and_then(|()| root.present().map_err(|e| e.into()))
        };
        match result {
            Ok(()) => return write_rgb_png(path, buf, w, h),
            Err(e) => last_err = Some(e.to_string()),
        }
    }
    Err(anyhow!("drawing {}: {}", path.display(), last_err.unwrap_or_default()))
}

/// `[lo, hi]` of `v`, widened by `pad` of its span (or ±1 when flat or empty).
fn span(v: impl Iterator<Item = f64>, pad: f64) -> (f64, f64) {
    let (lo, hi) = v.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x), b.max(x)));
    if !(lo.is_finite() && hi.is_finite()) {
        return (-1.0, 1.0);
    }
    let d = (hi - lo).max(1e-9);
    if hi - lo < 1e-9 {
        return (lo - 1.0, hi + 1.0);
    }
    (lo - pad * d, hi + pad * d)
}

/// Top view (x right, z up; metres) of `gt` and `est` camera centres, both in
/// the same world frame, with equal scale on both axes. `gt` may be empty.
pub fn plot_trajectory(path: &Path, gt_xz: &[(f64, f64)], est_xz: &[(f64, f64)], title: &str) -> anyhow::Result<()> {
    let (w, h) = (900u32, 900u32);
    let all = || gt_xz.iter().chain(est_xz);
    let (mut x0, mut x1) = span(all().map(|p| p.0), 0.05);
    let (mut z0, mut z1) = span(all().map(|p| p.1), 0.05);
    // Equal aspect: the plotting area is about (w − 110) × (h − 120) pixels.
    let (pw, ph) = (f64::from(w) - 110.0, f64::from(h) - 120.0);
    let per_px = ((x1 - x0) / pw).max((z1 - z0) / ph);
    let (cx, cz) = (0.5 * (x0 + x1), 0.5 * (z0 + z1));
    (x0, x1) = (cx - 0.5 * per_px * pw, cx + 0.5 * per_px * pw);
    (z0, z1) = (cz - 0.5 * per_px * ph, cz + 0.5 * per_px * ph);
    render(path, (w, h), |root, text| {
        root.fill(&WHITE)?;
        let mut b = ChartBuilder::on(root);
        b.margin(20);
        if text {
            b.caption(title, ("sans-serif", 24)).x_label_area_size(45).y_label_area_size(70);
        }
        let mut chart = b.build_cartesian_2d(x0..x1, z0..z1)?;
        if text {
            chart.configure_mesh().x_desc("x (m)").y_desc("z (m)").label_style(("sans-serif", 16)).draw()?;
        } else {
            chart.plotting_area().draw(&Rectangle::new([(x0, z0), (x1, z1)], BLACK.stroke_width(1)))?;
        }
        if !gt_xz.is_empty() {
            let s = chart.draw_series(LineSeries::new(gt_xz.iter().copied(), GT_COLOUR.stroke_width(2)))?;
            if text {
                s.label("ground truth").legend(|(x, y)| PathElement::new([(x, y), (x + 24, y)], GT_COLOUR.stroke_width(2)));
            }
        }
        let s = chart.draw_series(LineSeries::new(est_xz.iter().copied(), EST_COLOUR.stroke_width(2)))?;
        if text {
            s.label("estimate").legend(|(x, y)| PathElement::new([(x, y), (x + 24, y)], EST_COLOUR.stroke_width(2)));
        }
        let start = gt_xz.first().or(est_xz.first()).copied();
        chart.draw_series(start.map(|p| Circle::new(p, 6, BLACK.filled())))?;
        if text {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .label_font(("sans-serif", 18))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()?;
        }
        Ok(())
    })
}

/// `plot_trajectory` for an odometry report: the rebased ground truth and the
/// aligned estimate at the estimated frames, titled with the headline figures.
pub fn plot_trajectory_report(path: &Path, r: &OdometryReport) -> anyhow::Result<()> {
    let xz = |t: &super::Trajectory| t.poses().iter().map(|p| (p[(0, 3)], p[(2, 3)])).collect::<Vec<_>>();
    let title = format!(
        "align {}: t_err {:.3} %, r_err {:.3} °/100m, ATE {:.3} m",
        r.align.name(),
        r.t_err_pct,
        r.r_err_deg_per_100m,
        r.ate_rmse_m
    );
    plot_trajectory(path, &xz(&r.gt_rebased), &xz(&r.est_aligned), &title)
}

/// Two panels against segment length (m): translation error (%) and rotation
/// error (°/100 m). Lengths without segments are left out.
pub fn plot_segment_errors(path: &Path, per_length: &[LengthErrors]) -> anyhow::Result<()> {
    let t: Vec<(f64, f64)> = per_length.iter().filter_map(|l| Some((l.length_m, l.t_err_pct?))).collect();
    let r: Vec<(f64, f64)> = per_length.iter().filter_map(|l| Some((l.length_m, l.r_err_deg_per_100m?))).collect();
    let (lx0, lx1) = span(per_length.iter().map(|l| l.length_m), 0.08);
    render(path, (1200, 500), |root, text| {
        root.fill(&WHITE)?;
        let panels = root.split_evenly((1, 2));
        let series = [(&t, "Translation error (%)", EST_COLOUR), (&r, "Rotation error (deg/100m)", ROT_COLOUR)];
        for (area, (pts, name, colour)) in panels.iter().zip(series) {
            let ymax = pts.iter().map(|p| p.1).fold(0.0, f64::max);
            let ymax = if ymax > 0.0 { ymax * 1.15 } else { 1.0 };
            let mut b = ChartBuilder::on(area);
            b.margin(20);
            if text {
                b.caption(name, ("sans-serif", 20)).x_label_area_size(45).y_label_area_size(60);
            }
            let mut chart = b.build_cartesian_2d(lx0..lx1, 0.0..ymax)?;
            if text {
                chart.configure_mesh().x_desc("Path length (m)").y_desc(name).label_style(("sans-serif", 15)).draw()?;
            } else {
                chart.plotting_area().draw(&Rectangle::new([(lx0, 0.0), (lx1, ymax)], BLACK.stroke_width(1)))?;
            }
            chart.draw_series(LineSeries::new(pts.iter().copied(), colour.stroke_width(2)))?;
            chart.draw_series(pts.iter().map(|&p| EmptyElement::at(p) + Rectangle::new([(-5, -5), (5, 5)], colour.filled())))?;
        }
        Ok(())
    })
}

/// The estimate's scale of each window against the distance travelled (m),
/// with the fitted trend ([`super::scale_drift::ScaleFit`]) as a line. A report without windows draws an
/// empty frame.
pub fn plot_scale_drift(path: &Path, drift: &ScaleDrift) -> anyhow::Result<()> {
    let pts: Vec<(f64, f64)> = drift.windows.iter().map(|w| (w.distance_m, w.scale)).collect();
    let (x0, x1) = span(pts.iter().map(|p| p.0), 0.05);
    let (y0, y1) = span(pts.iter().map(|p| p.1).chain([0.0]), 0.1);
    let trend = trend_line(drift, x0, x1);
    render(path, (900, 500), |root, text| {
        root.fill(&WHITE)?;
        let mut b = ChartBuilder::on(root);
        b.margin(20);
        if text {
            let title = format!("Scale drift {:.2} %/100 m, spread {:.2} %", drift.drift_pct_per_100m, drift.spread_pct);
            b.caption(title, ("sans-serif", 20)).x_label_area_size(45).y_label_area_size(60);
        }
        let mut chart = b.build_cartesian_2d(x0..x1, y0..y1)?;
        if text {
            chart
                .configure_mesh()
                .x_desc("Distance travelled (m)")
                .y_desc("Scale (estimate / truth)")
                .label_style(("sans-serif", 15))
                .draw()?;
        } else {
            chart.plotting_area().draw(&Rectangle::new([(x0, y0), (x1, y1)], BLACK.stroke_width(1)))?;
        }
        chart.draw_series(pts.iter().map(|&p| Circle::new(p, 4, EST_COLOUR.filled())))?;
        chart.draw_series(LineSeries::new(trend.iter().copied(), GT_COLOUR.stroke_width(2)))?;
        Ok(())
    })
}

/// The fitted trend at 50 points over `[x0, x1]` (none without a fit).
fn trend_line(drift: &ScaleDrift, x0: f64, x1: f64) -> Vec<(f64, f64)> {
    let Some(fit) = drift.fit else { return Vec::new() };
    (0..50).map(|i| x0 + (x1 - x0) * i as f64 / 49.0).map(|d| (d, fit.scale_at(d))).collect()
}

/// Matplotlib's "magma" at nine evenly spaced points.
const MAGMA: [[f32; 3]; 9] = [
    [0.0, 0.0, 4.0],
    [28.0, 16.0, 68.0],
    [79.0, 18.0, 123.0],
    [129.0, 37.0, 129.0],
    [181.0, 54.0, 122.0],
    [229.0, 80.0, 100.0],
    [251.0, 135.0, 97.0],
    [254.0, 194.0, 135.0],
    [252.0, 253.0, 191.0],
];

fn magma(t: f32) -> [u8; 3] {
    let x = t.clamp(0.0, 1.0) * 8.0;
    let i = (x.floor() as usize).min(7);
    let f = x - i as f32;
    let (a, b) = (MAGMA[i], MAGMA[i + 1]);
    [0, 1, 2].map(|c| (a[c] + (b[c] - a[c]) * f).round() as u8)
}

/// Colour-mapped RGB8 pixels (row-major, `w × h × 3`) of a depth map in metres:
/// inverse depth through "magma", from the smallest inverse depth (far, dark) to
/// its 95th percentile (near, bright; nearer saturates), as monodepth2 shows
/// disparities. Pixels without depth (≤ 0 or not finite) are black.
pub fn depth_preview_rgb(depth: &[f32], w: usize, h: usize) -> Vec<u8> {
    assert_eq!(depth.len(), w * h, "depth is not {w}×{h}");
    let valid = |d: f32| d.is_finite() && d > 0.0;
    let mut inv: Vec<f32> = depth.iter().filter(|&&d| valid(d)).map(|&d| 1.0 / d).collect();
    let (lo, hi) = if inv.is_empty() {
        (0.0, 1.0)
    } else {
        let lo = inv.iter().copied().fold(f32::INFINITY, f32::min);
        let k = ((inv.len() - 1) as f32 * 0.95).round() as usize;
        let (_, hi, _) = inv.select_nth_unstable_by(k, f32::total_cmp);
        (lo, *hi)
    };
    let range = if hi > lo { hi - lo } else { 1.0 };
    let mut out = Vec::with_capacity(w * h * 3);
    for &d in depth {
        out.extend_from_slice(&if valid(d) { magma((1.0 / d - lo) / range) } else { [0, 0, 0] });
    }
    out
}

/// Writes the colour-mapped preview of a depth map (metres, row-major `w × h`,
/// 0 = no value) as an RGB PNG, atomically. See [`depth_preview_rgb`].
pub fn write_depth_preview(path: &Path, depth: &[f32], w: usize, h: usize) -> anyhow::Result<()> {
    anyhow::ensure!(depth.len() == w * h, "{} depth values for a {w}×{h} image", depth.len());
    write_rgb_png(path, depth_preview_rgb(depth, w, h), w as u32, h as u32)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn png_size(path: &Path) -> (u32, u32) {
        image::image_dimensions(path).unwrap()
    }

    #[test]
    fn trajectory_and_error_plots_are_written() {
        let dir = tempfile::tempdir().unwrap();
        let gt: Vec<(f64, f64)> = (0..200).map(|i| ((i as f64 * 0.05).sin() * 50.0, i as f64)).collect();
        let est: Vec<(f64, f64)> = gt.iter().map(|&(x, z)| (x * 1.1, z * 0.95)).collect();
        let p = dir.path().join("t.png");
        plot_trajectory(&p, &gt, &est, "test").unwrap();
        assert_eq!(png_size(&p), (900, 900));
        plot_trajectory(&p, &[], &est[..1], "one pose").unwrap();
        let l = |m: f64, t: Option<f64>| LengthErrors {
            length_m: m,
            segments: usize::from(t.is_some()),
            t_err_pct: t,
            r_err_deg_per_100m: t.map(|v| v / 10.0),
        };
        let e = dir.path().join("e.png");
        plot_segment_errors(&e, &[l(100.0, Some(2.0)), l(200.0, Some(1.5)), l(300.0, None)]).unwrap();
        assert_eq!(png_size(&e), (1200, 500));
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2, "temporary file left");
    }

    #[test]
    fn drawing_without_text_works() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("plain.png");
        render(&p, (100, 80), |root, text| {
            root.fill(&WHITE)?;
            if text {
                return Err("pretend the font is missing".into());
            }
            let mut chart = ChartBuilder::on(root).margin(5).build_cartesian_2d(0.0..1.0, 0.0..1.0)?;
            chart.draw_series(LineSeries::new([(0.0, 0.0), (1.0, 1.0)], &RED))?;
            Ok(())
        })
        .unwrap();
        assert_eq!(png_size(&p), (100, 80));
    }

    #[test]
    fn depth_preview_colours() {
        let depth = [0.0, 1.0, 2.0, 100.0, f32::NAN, 1.5];
        let rgb = depth_preview_rgb(&depth, 3, 2);
        assert_eq!(&rgb[0..3], &[0, 0, 0]);
        assert_eq!(&rgb[12..15], &[0, 0, 0]);
        assert_eq!(&rgb[3..6], &[252, 253, 191], "nearest is brightest");
        assert_eq!(&rgb[9..12], &[0, 0, 4], "farthest is darkest");
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d.png");
        write_depth_preview(&p, &depth, 3, 2).unwrap();
        assert_eq!(png_size(&p), (3, 2));
        assert!(write_depth_preview(&p, &depth, 4, 2).is_err());
    }
}
