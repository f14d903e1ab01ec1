//! Datasets: the synthetic sequence generator ([`synth`], `dpvo synth`) and the
//! KITTI-layout reader ([`kitti`]).
//!
//! # Conventions
//! - **Pixels.** Pixel `(u, v)` covers `[u, u+1) × [v, v+1)` in continuous image
//!   coordinates and its centre is at `(u + 0.5, v + 0.5)`. Intrinsics (as in KITTI's
//!   `calib.txt` and OpenCV) project a camera point to index coordinates
//!   `x = fx·X/Z + cx`, `y = fy·Y/Z + cy`, which are the continuous coordinates minus
//!   0.5: `x = u` is the centre of pixel `u`. Resizing `W×H → W'×H'` scales continuous
//!   coordinates, so `fx' = fx·W'/W`, `fy' = fy·H'/H`, `cx' = (cx + 0.5)·W'/W − 0.5`,
//!   `cy' = (cy + 0.5)·H'/H − 0.5` ([`camera::IndexIntrinsics::scaled_to`]).
//! - **Camera frame** (KITTI): x right, y down, z forward, metres. Poses are
//!   camera-to-world, `p_world = R·p_cam + t`; a sequence's world frame is its first
//!   camera.
//! - **Depth** is z along the optical axis, metres; PNGs store `round(256·z)` in 16 bits,
//!   0 = no value.
//! - Angles are radians unless a name says degrees.
//!
//! # Generator
//! [`synth::Synthesizer`] builds a seeded scene ([`synth::scene_urban`], [`synth::scene_tunnel`]) and
//! camera path ([`synth::camera_path`]) and ray-casts frames ([`synth::render`]) with one ray through
//! each pixel centre: the geometry is analytic (planes, boxes, cylinders, spheres), so
//! depth is exact for the surface each pixel shows. [`synth::write_sequence`] writes the
//! KITTI layout.
//!
//! # Reader
//! [`kitti::Sequence`] opens `ROOT/sequences/NN`, resamples frames to the network
//! resolution ([`resample`]) and loads ground truth when present; failures are
//! [`kitti::format::DataError`]s naming the path and the problem (→ exit code 2).

pub mod camera;
pub mod kitti;
pub mod resample;
pub mod synth;

pub use camera::{IndexIntrinsics, Pose};
pub use kitti::format::{DataError, DepthMap};
pub use kitti::Sequence;
pub use synth::{write_sequence, SceneKind, SynthConfig, Synthesizer};
