//! Pinhole intrinsics and camera poses, with the pixel convention used everywhere in
//! `dpvo` (see the [module docs](super) for the full statement).
//!
//! Camera frame (KITTI): x right, y down, z forward, metres. A pose is camera-to-world,
//! `p_world = R p_cam + t`.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Camera-to-world rigid transform (metres), KITTI camera axes.
pub type Pose = Isometry3<f64>;

/// KITTI odometry's focal length over image width (718.856 px / 1241 px): the
/// synthetic camera keeps KITTI's horizontal field of view (≈ 81°) at any size.
pub const KITTI_FX_PER_WIDTH: f64 = 718.856 / 1241.0;

/// Pinhole intrinsics in pixels, in index coordinates, with the image size
/// (the flash image's `dpvo_core::Intrinsics` put pixel centres at `u + 0.5`).
///
/// `project` maps a camera-frame point to index coordinates `x = fx X/Z + cx`,
/// `y = fy Y/Z + cy`, in which `x = u` is the *centre* of pixel column `u` (the
/// KITTI/OpenCV convention). In continuous image coordinates `ξ = x + 0.5`, pixel `u`
/// covers `[u, u+1)` and its centre is `u + 0.5`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IndexIntrinsics {
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, index coordinates (pixels).
    pub cx: f64,
    /// Principal point y, index coordinates (pixels).
    pub cy: f64,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
}

impl IndexIntrinsics {
    /// KITTI-like intrinsics for a `width × height` image: `fx = fy = 0.5793·width`
    /// (KITTI's horizontal field of view), principal point at the image centre,
    /// `cx = (width − 1)/2`, `cy = (height − 1)/2` (continuous `width/2`, `height/2`).
    pub fn kitti_like(width: u32, height: u32) -> Self {
        let f = KITTI_FX_PER_WIDTH * width as f64;
        IndexIntrinsics { fx: f, fy: f, cx: (width as f64 - 1.0) / 2.0, cy: (height as f64 - 1.0) / 2.0, width, height }
    }

    /// From the first three columns of a 3×4 projection matrix (row-major, as in
    /// KITTI's `calib.txt`): `fx = P[0]`, `cx = P[2]`, `fy = P[5]`, `cy = P[6]`.
    pub fn from_projection(p: &[f64; 12], width: u32, height: u32) -> Self {
        IndexIntrinsics { fx: p[0], fy: p[5], cx: p[2], cy: p[6], width, height }
    }

    /// The same camera resampled to `width × height`: continuous coordinates scale by
    /// `W'/W`, so `fx' = fx·W'/W`, `cx' = (cx + 0.5)·W'/W − 0.5` (and likewise in y).
    pub fn scaled_to(&self, width: u32, height: u32) -> Self {
        let sx = width as f64 / self.width as f64;
        let sy = height as f64 / self.height as f64;
        IndexIntrinsics {
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: (self.cx + 0.5) * sx - 0.5,
            cy: (self.cy + 0.5) * sy - 0.5,
            width,
            height,
        }
    }

    /// Projects a camera-frame point to index coordinates; `None` behind the camera.
    pub fn project(&self, p: &Vector3<f64>) -> Option<(f64, f64)> {
        (p.z > 1e-9).then(|| (self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy))
    }

    /// The ray through index coordinates `(x, y)`, scaled so that its z is 1: a point
    /// at depth `z` (metres along the optical axis) is `z · ray(x, y)`. The centre of
    /// pixel `(u, v)` is `ray(u, v)`.
    pub fn ray(&self, x: f64, y: f64) -> Vector3<f64> {
        Vector3::new((x - self.cx) / self.fx, (y - self.cy) / self.fy, 1.0)
    }

    /// The 3×3 calibration matrix `K`.
    pub fn k_matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// The 12 numbers of `P = K [I | 0]` (row-major), as written after `P2:`.
    pub fn projection_row_major(&self) -> [f64; 12] {
        [self.fx, 0.0, self.cx, 0.0, 0.0, self.fy, self.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    }
}

/// A pose from 12 numbers `[R | t]`, row-major (a KITTI pose line). The rotation
/// part is re-orthonormalised (file values carry ~1e-6 rounding).
pub fn pose_from_row_major(v: &[f64; 12]) -> Pose {
    let c0 = Vector3::new(v[0], v[4], v[8]).normalize();
    let c1 = Vector3::new(v[1], v[5], v[9]);
    let c1 = (c1 - c0 * c0.dot(&c1)).normalize();
    let c2 = c0.cross(&c1);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[c0, c1, c2]));
    Isometry3::from_parts(Translation3::new(v[3], v[7], v[11]), UnitQuaternion::from_rotation_matrix(&r))
}

/// The 12 numbers `[R | t]`, row-major, of a pose.
pub fn pose_to_row_major(p: &Pose) -> [f64; 12] {
    let r = p.rotation.to_rotation_matrix();
    let m = r.matrix();
    let t = &p.translation.vector;
    [m[(0, 0)], m[(0, 1)], m[(0, 2)], t.x, m[(1, 0)], m[(1, 1)], m[(1, 2)], t.y, m[(2, 0)], m[(2, 1)], m[(2, 2)], t.z]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scaling_keeps_continuous_coordinates_proportional() {
        let k =
            IndexIntrinsics::from_projection(&[718.856, 0.0, 607.1928, 0.0, 0.0, 718.856, 185.2157, 0.0, 0.0, 0.0, 1.0, 0.0], 1241, 376);
        let s = k.scaled_to(192, 64);
        let p = Vector3::new(1.3, -0.4, 7.0);
        let (x, y) = k.project(&p).unwrap();
        let (xs, ys) = s.project(&p).unwrap();
        assert!(((xs + 0.5) - (x + 0.5) * 192.0 / 1241.0).abs() < 1e-9);
        assert!(((ys + 0.5) - (y + 0.5) * 64.0 / 376.0).abs() < 1e-9);
        let back = s.ray(xs, ys) * p.z;
        assert!((back - p).norm() < 1e-9);
    }

    #[test]
    fn kitti_like_centre_and_fov() {
        let k = IndexIntrinsics::kitti_like(192, 64);
        assert_eq!((k.cx, k.cy), (95.5, 31.5));
        let half_fov = (96.0 / k.fx).atan().to_degrees();
        assert!((half_fov - 40.8).abs() < 0.2, "{half_fov}");
    }

    #[test]
    fn pose_row_major_round_trip() {
        let p = Isometry3::new(Vector3::new(1.0, -2.0, 3.5), Vector3::new(0.1, -0.2, 0.3));
        let q = pose_from_row_major(&pose_to_row_major(&p));
        assert!((p.to_homogeneous() - q.to_homogeneous()).abs().max() < 1e-12);
    }
}
