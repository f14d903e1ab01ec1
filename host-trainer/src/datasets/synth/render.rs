//! The ray-casting renderer shared by the synthetic scenes, and the sensor model.
//!
//! One primary ray per pixel, through the pixel centre (`IndexIntrinsics::ray(u, v)`, i.e.
//! continuous coordinates `(u + 0.5, v + 0.5)`), so the depth written for a pixel is
//! exactly the depth of the surface whose colour the pixel shows. Rows are rendered in
//! parallel with rayon; every pixel is a pure function of (scene, frame, pixel), so the
//! output does not depend on the thread count.

use nalgebra::Vector3;
use rayon::prelude::*;

use super::rng::{hash, normal};
use super::texture::{linear_to_srgb, Rgb};
use crate::datasets::camera::{IndexIntrinsics, Pose};

/// What one ray sees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RaySample {
    /// Depth along the camera's optical axis, metres; 0 when nothing is hit (sky).
    pub depth: f64,
    /// Radiance reaching the camera, linear light (before exposure).
    pub radiance: Rgb,
}

/// The camera sensor for one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sensor {
    /// Multiplier from radiance to linear sensor value (exposure time × gain).
    pub exposure: f64,
    /// Read noise: standard deviation in sRGB-encoded units (`[0, 1]` full scale).
    pub read_noise: f64,
    /// Shot-noise coefficient: adds `shot · sqrt(value)` to the standard deviation.
    pub shot_noise: f64,
    /// Seed of the per-pixel noise.
    pub seed: u64,
}

/// A synthetic scene that can be rendered frame by frame.
pub trait SceneModel: Sync {
    /// Per-frame state (moving objects placed, geometry culled near the camera).
    type View<'a>: Sync
    where
        Self: 'a;

    /// Prepares frame `frame` seen from `cam` (camera-to-map pose, metres) through a
    /// camera with intrinsics `k`.
    fn view<'a>(&'a self, frame: usize, cam: &Pose, k: &IndexIntrinsics) -> Self::View<'a>;

    /// Traces the ray `origin + t·dir` (map frame; `dir` scaled so that `t` is the depth
    /// along the optical axis). `pixel_angle` is the angle one pixel subtends (radians),
    /// for texture filtering.
    fn trace(&self, view: &Self::View<'_>, origin: &Vector3<f64>, dir: &Vector3<f64>, pixel_angle: f64) -> RaySample;

    /// The sensor settings of frame `frame`.
    fn sensor(&self, frame: usize) -> Sensor;
}

/// A rendered frame at the camera's resolution.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderedFrame {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// 8-bit sRGB, row-major, 3 bytes per pixel (HWC).
    pub rgb: Vec<u8>,
    /// Depth along the optical axis, metres, row-major; 0 where nothing was hit.
    pub depth: Vec<f32>,
}

/// Renders frame `frame` of `scene` from camera pose `cam` (camera-to-map) with
/// intrinsics `k`.
pub fn render<S: SceneModel>(scene: &S, frame: usize, cam: &Pose, k: &IndexIntrinsics) -> RenderedFrame {
    let (w, h) = (k.width as usize, k.height as usize);
    let view = scene.view(frame, cam, k);
    let sensor = scene.sensor(frame);
    let rot = cam.rotation.to_rotation_matrix();
    let origin = cam.translation.vector;
    let pixel_angle = 1.0 / k.fx.max(k.fy);
    let mut rgb = vec![0u8; w * h * 3];
    let mut depth = vec![0f32; w * h];
    rgb.par_chunks_mut(w * 3).zip(depth.par_chunks_mut(w)).enumerate().for_each(|(v, (row_rgb, row_depth))| {
        for u in 0..w {
            let dir = rot * k.ray(u as f64, v as f64);
            let s = scene.trace(&view, &origin, &dir, pixel_angle);
            row_depth[u] = s.depth as f32;
            let pix = (v * w + u) as u64;
            for c in 0..3 {
                let value = linear_to_srgb(s.radiance[c] * sensor.exposure);
                let sigma = sensor.read_noise + sensor.shot_noise * value.sqrt();
                let n = normal(hash(&[sensor.seed, frame as u64, pix, c as u64]));
                let noisy = (value + sigma * n).clamp(0.0, 1.0);
                row_rgb[u * 3 + c] = (noisy * 255.0).round() as u8;
            }
        }
    });
    RenderedFrame { width: k.width, height: k.height, rgb, depth }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A wall at z = 5 in front of the camera (map frame = camera frame).
    struct Wall;

    impl SceneModel for Wall {
        type View<'a> = ();
        fn view<'a>(&'a self, _: usize, _: &Pose, _: &IndexIntrinsics) -> Self::View<'a> {}
        fn trace(&self, _: &(), o: &Vector3<f64>, d: &Vector3<f64>, _: f64) -> RaySample {
            let t = (5.0 - o.z) / d.z;
            RaySample { depth: t, radiance: [0.2, 0.2, 0.2] }
        }
        fn sensor(&self, _: usize) -> Sensor {
            Sensor { exposure: 1.0, read_noise: 0.0, shot_noise: 0.0, seed: 0 }
        }
    }

    #[test]
    fn depth_is_along_the_optical_axis() {
        let k = IndexIntrinsics::kitti_like(32, 16);
        let f = render(&Wall, 0, &Pose::identity(), &k);
        assert!(f.depth.iter().all(|&d| (d - 5.0).abs() < 1e-6));
        assert!(f.rgb.iter().all(|&c| c == f.rgb[0]));
        assert_eq!(f.rgb.len(), 32 * 16 * 3);
    }
}
