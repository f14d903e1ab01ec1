//! Least-squares alignment of corresponding 3-D points (Umeyama 1991), in `f64`.
//!
//! Finds `s, R, t` minimising `Σ |y_i - (s R x_i + t)|²` for source points `x`
//! (the estimate) and target points `y` (the ground truth), as the
//! kitti-odom-eval tool's `umeyama_alignment` does: covariance
//! `Σ_xy = 1/n Σ (y_i - ȳ)(x_i - x̄)ᵀ = U D Vᵀ`, `R = U S Vᵀ` with `S = diag(1, 1, ±1)`
//! keeping `det R = +1`, `s = tr(D S) / σ_x²` with `σ_x² = 1/n Σ |x_i - x̄|²`
//! (or `s = 1` without scale), `t = ȳ - s R x̄`.
//! Also the tool's scale-only fit `s = Σ x·y / Σ x·x` (no centring).

use nalgebra::{Matrix3, Matrix4, Vector3};

/// A similarity transform `y = s R x + t` (metres for `t`; `s` unitless).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Similarity {
    /// Rotation (orthonormal, det +1).
    pub rotation: Matrix3<f64>,
    /// Translation, in target (ground-truth world) coordinates, metres.
    pub translation: Vector3<f64>,
    /// Scale factor applied to the source before rotating.
    pub scale: f64,
}

impl Similarity {
    /// The identity transform.
    pub fn identity() -> Self {
        Similarity { rotation: Matrix3::identity(), translation: Vector3::zeros(), scale: 1.0 }
    }

    /// Maps a point: `s R x + t`.
    pub fn apply(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * x * self.scale + self.translation
    }

    /// The rigid part `[R|t]` as a 4×4 matrix (scale not included).
    pub fn rigid_matrix(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.rotation);
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.translation);
        m
    }
}

/// Why no alignment could be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AlignError {
    /// Source and target differ in length.
    #[error("{0} source points but {1} target points")]
    LengthMismatch(usize, usize),
    /// Fewer than the points the fit needs.
    #[error("alignment needs at least {needed} points, got {got}")]
    TooFewPoints {
        /// Points needed.
        needed: usize,
        /// Points given.
        got: usize,
    },
    /// All source points coincide (at the origin for the scale-only fit), so
    /// no scale can be found.
    #[error("the estimated positions do not spread out, so no scale can be fitted")]
    Degenerate,
}

/// Umeyama alignment of `source` onto `target` (index-wise correspondences),
/// with scale when `with_scale`, else `s = 1` (rigid, 6 DoF).
pub fn umeyama(source: &[Vector3<f64>], target: &[Vector3<f64>], with_scale: bool) -> Result<Similarity, AlignError> {
    if source.len() != target.len() {
        return Err(AlignError::LengthMismatch(source.len(), target.len()));
    }
    let n = source.len();
    if n < 2 {
        return Err(AlignError::TooFewPoints { needed: 2, got: n });
    }
    let nf = n as f64;
    let mean_x = source.iter().sum::<Vector3<f64>>() / nf;
    let mean_y = target.iter().sum::<Vector3<f64>>() / nf;
    let sigma_x = source.iter().map(|x| (x - mean_x).norm_squared()).sum::<f64>() / nf;
    let mut cov = Matrix3::zeros();
    for (x, y) in source.iter().zip(target) {
        cov += (y - mean_y) * (x - mean_x).transpose();
    }
    cov /= nf;
    let svd = cov.svd(true, true);
    let u = svd.u.expect("U requested");
    let v_t = svd.v_t.expect("Vᵀ requested");
    let d = svd.singular_values;
    // S flips the direction of the smallest singular value when U Vᵀ would be a reflection.
    let mut s = Vector3::new(1.0, 1.0, 1.0);
    if u.determinant() * v_t.determinant() < 0.0 {
        s[d.imin()] = -1.0;
    }
    let rotation = u * Matrix3::from_diagonal(&s) * v_t;
    let scale = if with_scale {
        if !sigma_x.is_finite() || sigma_x <= 0.0 {
            return Err(AlignError::Degenerate);
        }
        d.dot(&s) / sigma_x
    } else {
        1.0
    };
    let translation = mean_y - rotation * mean_x * scale;
    Ok(Similarity { rotation, translation, scale })
}

/// The tool's scale-only fit: `s = Σ x_i·y_i / Σ x_i·x_i` over uncentred points
/// (both trajectories start at the origin after rebasing on the first frame).
pub fn scale_only(source: &[Vector3<f64>], target: &[Vector3<f64>]) -> Result<f64, AlignError> {
    if source.len() != target.len() {
        return Err(AlignError::LengthMismatch(source.len(), target.len()));
    }
    let xy: f64 = source.iter().zip(target).map(|(x, y)| x.dot(y)).sum();
    let xx: f64 = source.iter().map(|x| x.norm_squared()).sum();
    if !xx.is_finite() || xx <= 0.0 {
        return Err(AlignError::Degenerate);
    }
    Ok(xy / xx)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    fn cloud() -> Vec<Vector3<f64>> {
        (0..40)
            .map(|i| {
                let f = i as f64;
                Vector3::new(f.sin() * 3.0, (0.3 * f).cos() * 2.0 - 1.0, 0.5 * f)
            })
            .collect()
    }

    #[test]
    fn recovers_a_similarity() {
        let x = cloud();
        let r = *Rotation3::from_euler_angles(0.3, -1.1, 2.5).matrix();
        let truth = Similarity { rotation: r, translation: Vector3::new(4.0, -2.0, 7.5), scale: 2.5 };
        let y: Vec<_> = x.iter().map(|p| truth.apply(p)).collect();
        let s = umeyama(&x, &y, true).unwrap();
        assert!((s.rotation - r).abs().max() < 1e-10);
        assert!((s.translation - truth.translation).norm() < 1e-9);
        assert!((s.scale - 2.5).abs() < 1e-12);
        let rigid = Similarity { scale: 1.0, ..truth };
        let y: Vec<_> = x.iter().map(|p| rigid.apply(p)).collect();
        let s = umeyama(&x, &y, false).unwrap();
        assert_eq!(s.scale, 1.0);
        assert!((s.rotation - r).abs().max() < 1e-10);
        assert!((s.rotation.determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn reflection_is_not_returned() {
        let x = cloud();
        let y: Vec<_> = x.iter().map(|p| Vector3::new(-p.x, p.y, p.z)).collect();
        let s = umeyama(&x, &y, true).unwrap();
        assert!((s.rotation.determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn degenerate_inputs_are_errors() {
        let p = vec![Vector3::new(1.0, 2.0, 3.0); 5];
        assert_eq!(umeyama(&p, &p, true), Err(AlignError::Degenerate));
        assert!(matches!(umeyama(&p[..1], &p[..1], false), Err(AlignError::TooFewPoints { .. })));
        assert!(umeyama(&p, &p[..2], false).is_err());
        assert_eq!(scale_only(&[Vector3::zeros()], &[Vector3::x()]), Err(AlignError::Degenerate));
        let x = cloud();
        let y: Vec<_> = x.iter().map(|p| p * 0.25).collect();
        assert!((scale_only(&x, &y).unwrap() - 0.25).abs() < 1e-15);
    }
}
