//! Scale drift: how the estimate's scale against the ground truth changes
//! along the path — the persistence that a monocular method's single scale
//! should have and frame-by-frame scale errors destroy.
//!
//! The ground-truth path at the estimated frames is cut into consecutive
//! windows of `window_m` metres of travel: window `k` runs from the first
//! frame whose travelled distance reaches `k·w` to the first that reaches
//! `(k + 1)·w`. Its local scale is the ratio of the chords,
//! `s_k = |p̂_b − p̂_a| / |p_b − p_a|` (estimate over ground truth). A chord
//! is unchanged by a rotation and a translation, so `s_k` carries only the
//! alignment's global scale, which sets the level of the `s_k` and not their
//! trend. A least-squares line through `(d_k, ln s_k)`, with `d_k` the
//! window's mid-point distance, has slope `β` per metre:
//!
//! - drift = `100·(e^{100·β} − 1)` % per 100 m, the relative change of scale
//!   over 100 m of travel (0 for a scale that holds);
//! - spread = `100·σ` %, with `σ` the standard deviation of `ln s_k` about
//!   the line (`n − 2` degrees of freedom): how far the scale wanders from
//!   window to window beyond the trend.
//!
//! A window whose ground-truth chord is under 1 % of `window_m` (a turn on
//! the spot) or whose estimate does not move is left out. The drift needs
//! two windows and the spread three; with fewer they are NaN.

use nalgebra::Vector3;
use serde::Serialize;

use super::odometry::trajectory_distances;
use super::{PoseMatrix, Trajectory};

/// Default window length, metres of ground-truth travel.
pub const DEFAULT_WINDOW_M: f64 = 10.0;

/// One window's scale.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ScaleWindow {
    /// First frame index.
    pub first_frame: usize,
    /// Last frame index.
    pub last_frame: usize,
    /// Ground-truth distance travelled at the window's middle, metres.
    pub distance_m: f64,
    /// Estimated chord over ground-truth chord.
    pub scale: f64,
}

/// The least-squares line `ln s(d) = mean_ln_scale + slope_per_m · (d − mean_distance_m)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ScaleFit {
    /// Mean of the windows' mid-point distances, metres.
    pub mean_distance_m: f64,
    /// Mean of the windows' `ln s`.
    pub mean_ln_scale: f64,
    /// Slope `β` of `ln s` per metre.
    pub slope_per_m: f64,
}

impl ScaleFit {
    /// The fitted scale at distance `d` (metres).
    pub fn scale_at(&self, d: f64) -> f64 {
        (self.mean_ln_scale + self.slope_per_m * (d - self.mean_distance_m)).exp()
    }
}

/// The scale along the path and its trend (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScaleDrift {
    /// Window length, metres of ground-truth travel.
    pub window_m: f64,
    /// The windows that count, in path order.
    pub windows: Vec<ScaleWindow>,
    /// Relative change of scale per 100 m of travel, % (NaN with under two windows).
    pub drift_pct_per_100m: f64,
    /// Spread of the scale about its trend, % (NaN with under three windows).
    pub spread_pct: f64,
    /// The fitted line (none with under two windows).
    pub fit: Option<ScaleFit>,
}

fn centre(p: &PoseMatrix) -> Vector3<f64> {
    p.fixed_view::<3, 1>(0, 3).into_owned()
}

/// The scale drift of `est` against `gt`, which hold the same frames in the
/// same order (the aligned estimate and the ground truth at its frames),
/// over windows of `window_m` metres (positive).
pub fn scale_drift(gt: &Trajectory, est: &Trajectory, window_m: f64) -> ScaleDrift {
    debug_assert_eq!(gt.frames(), est.frames());
    let dist = trajectory_distances(gt.poses());
    let mut cuts = vec![0usize];
    for (i, &d) in dist.iter().enumerate() {
        // A relative 1e-9 short of the mark: a path sampled at exact
        // fractions of the window cuts where it should, whatever its sums round to.
        if d >= window_m * (cuts.len() as f64 - 1e-9) {
            cuts.push(i);
        }
    }
    let windows: Vec<ScaleWindow> = cuts
        .windows(2)
        .filter_map(|c| {
            let (a, b) = (c[0], c[1]);
            let chord = |t: &Trajectory| (centre(&t.poses()[b]) - centre(&t.poses()[a])).norm();
            let (truth, estimate) = (chord(gt), chord(est));
            (truth >= 0.01 * window_m && estimate > 0.0 && estimate.is_finite()).then(|| ScaleWindow {
                first_frame: gt.frames()[a],
                last_frame: gt.frames()[b],
                distance_m: 0.5 * (dist[a] + dist[b]),
                scale: estimate / truth,
            })
        })
        .collect();
    let fit = fit(&windows);
    let drift_pct_per_100m = fit.map_or(f64::NAN, |f| 100.0 * ((100.0 * f.slope_per_m).exp() - 1.0));
    let spread_pct = fit.map_or(f64::NAN, |f| spread(&windows, f));
    ScaleDrift { window_m, windows, drift_pct_per_100m, spread_pct, fit }
}

/// The least-squares line through the windows' `(d, ln s)`; none with under two.
fn fit(windows: &[ScaleWindow]) -> Option<ScaleFit> {
    let n = windows.len();
    if n < 2 {
        return None;
    }
    let xs: Vec<f64> = windows.iter().map(|w| w.distance_m).collect();
    let ys: Vec<f64> = windows.iter().map(|w| w.scale.ln()).collect();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / n as f64;
    let (mx, my) = (mean(&xs), mean(&ys));
    let sxx: f64 = xs.iter().map(|x| (x - mx).powi(2)).sum();
    let sxy: f64 = xs.iter().zip(&ys).map(|(x, y)| (x - mx) * (y - my)).sum();
    Some(ScaleFit { mean_distance_m: mx, mean_ln_scale: my, slope_per_m: sxy / sxx })
}

/// `100·σ` of the windows' `ln s` about `fit` (`n − 2` degrees of freedom);
/// NaN with under three windows.
fn spread(windows: &[ScaleWindow], fit: ScaleFit) -> f64 {
    let n = windows.len();
    if n < 3 {
        return f64::NAN;
    }
    let rss: f64 = windows.iter().map(|w| (w.scale.ln() - fit.scale_at(w.distance_m).ln()).powi(2)).sum();
    100.0 * (rss / (n - 2) as f64).sqrt()
}

#[cfg(test)]
mod tests {
    use nalgebra::Matrix4;

    use super::*;

    /// A planar path of `n` frames, 0.5 m apart, turning gently, with the
    /// step from frame `i` to `i + 1` multiplied by `step_scale(i)`.
    fn path(n: usize, step_scale: impl Fn(usize) -> f64) -> Trajectory {
        let mut p = Vector3::zeros();
        let mut poses = Vec::with_capacity(n);
        for i in 0..n {
            let mut m = Matrix4::identity();
            m.fixed_view_mut::<3, 1>(0, 3).copy_from(&p);
            poses.push(m);
            let heading = 0.004 * i as f64;
            p += 0.5 * step_scale(i) * Vector3::new(heading.sin(), 0.0, heading.cos());
        }
        Trajectory::from_poses(poses)
    }

    /// A ground-truth path whose estimate's scale grows by a known ramp
    /// (`ln s` rising 0.05 per 100 m of travel, a global scale of 2.5 on
    /// top) gives that ramp back, 100·(e^0.05 − 1) = 5.127 % per 100 m, with
    /// no spread; the same path at a constant scale gives no drift.
    #[test]
    fn a_known_scale_ramp_comes_back() {
        let gt = path(801, |_| 1.0);
        let ramp = |i: usize| 2.5 * (0.05 * (0.5 * i as f64 + 0.25) / 100.0).exp();
        let r = scale_drift(&gt, &path(801, ramp), 10.0);
        assert_eq!(r.windows.len(), 40);
        let want = 100.0 * (0.05f64.exp() - 1.0);
        assert!((r.drift_pct_per_100m - want).abs() < 0.01, "{} vs {want}", r.drift_pct_per_100m);
        assert!(r.spread_pct < 0.01, "{}", r.spread_pct);
        assert!(r.windows.iter().all(|w| (w.scale / ramp((2.0 * w.distance_m).round() as usize) - 1.0).abs() < 2e-3));
        let flat = scale_drift(&gt, &path(801, |_| 0.7), 10.0);
        assert!(flat.drift_pct_per_100m.abs() < 1e-9 && flat.spread_pct < 1e-9, "{flat:?}");
    }

    /// Windows alternating between scales 0.9 and 1.1, in a pattern
    /// symmetric about the path's middle, have no trend and a spread of
    /// about 10 %.
    #[test]
    fn a_wandering_scale_is_spread_not_drift() {
        let gt = path(401, |_| 1.0);
        let est = path(401, |i| if ((i / 20) % 2 == 0) != (i / 20 >= 10) { 0.9 } else { 1.1 });
        let r = scale_drift(&gt, &est, 10.0);
        assert_eq!(r.windows.len(), 20);
        assert!(r.drift_pct_per_100m.abs() < 0.1, "{}", r.drift_pct_per_100m);
        assert!((r.spread_pct - 10.0).abs() < 1.0, "{}", r.spread_pct);
    }

    /// Too short a path for two windows gives NaN, not a number.
    #[test]
    fn short_paths_have_no_trend() {
        let gt = path(30, |_| 1.0);
        let r = scale_drift(&gt, &gt.clone(), 10.0);
        assert_eq!(r.windows.len(), 1);
        assert!(r.drift_pct_per_100m.is_nan() && r.spread_pct.is_nan());
    }
}
