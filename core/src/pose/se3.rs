//! Rigid motions: PoseNet's rotation vector + translation to and from
//! nalgebra isometries (f64, so long chains keep their precision).

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::nets::pose_net::Motion;

/// `exp` of an so(3) rotation vector (axis · angle, radians) as a unit quaternion.
pub fn rotation_from_vector(r: [f64; 3]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(Vector3::new(r[0], r[1], r[2]))
}

/// `T_{target→source}` of a PoseNet motion: `X_s = R · X_t + t`.
pub fn isometry_from_motion(m: &Motion) -> Isometry3<f64> {
    let r = m.rotation.map(|v| v as f64);
    let t = m.translation.map(|v| v as f64);
    Isometry3::from_parts(Translation3::new(t[0], t[1], t[2]), rotation_from_vector(r))
}

/// The motion of an isometry (inverse of [`isometry_from_motion`], rounded to f32).
pub fn motion_from_isometry(iso: &Isometry3<f64>) -> Motion {
    let r = iso.rotation.scaled_axis();
    let t = iso.translation.vector;
    Motion { rotation: [r.x as f32, r.y as f32, r.z as f32], translation: [t.x as f32, t.y as f32, t.z as f32] }
}

/// The 12 numbers of a KITTI pose line: row-major 3×4 `[R | t]`.
pub fn kitti_row(pose: &Isometry3<f64>) -> [f64; 12] {
    let r = pose.rotation.to_rotation_matrix();
    let m = r.matrix();
    let t = pose.translation.vector;
    let mut out = [0.0; 12];
    for row in 0..3 {
        for col in 0..3 {
            out[row * 4 + col] = m[(row, col)];
        }
        out[row * 4 + 3] = t[row];
    }
    out
}

/// The largest deviation of `RᵀR` from the identity: 0 for an exact rotation.
pub fn orthonormality_error(pose: &Isometry3<f64>) -> f64 {
    let r = *pose.rotation.to_rotation_matrix().matrix();
    let e = r.transpose() * r - nalgebra::Matrix3::identity();
    e.iter().fold(0.0f64, |a, v| a.max(v.abs()))
}
