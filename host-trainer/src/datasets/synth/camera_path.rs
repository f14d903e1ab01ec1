//! Smooth seeded camera trajectories along a scene's centreline.
//!
//! A [`Centreline`] is a horizontal polyline (map frame: y up, x and z horizontal,
//! metres) whose corners are replaced by circular arcs, with an elevation profile that
//! is piecewise linear through the nodes and box-smoothed around each change of slope.
//! [`camera_poses`] drives a camera along it at a seeded, smoothly varying speed
//! (slower in bends), with small pitch/roll/yaw wobble and, with `abrupt`, sudden
//! jolts. Headings are yaw angles ψ in radians: forward is `(sin ψ, 0, cos ψ)`, so a
//! positive curvature (left turn) increases ψ.

use nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

use super::noise::gradient1;
use super::rng::RandomStream;
use crate::datasets::camera::Pose;

/// Unit forward vector for yaw `psi` (radians).
pub fn forward(psi: f64) -> Vector3<f64> {
    Vector3::new(psi.sin(), 0.0, psi.cos())
}

/// Unit vector to the left of travel for yaw `psi` (radians).
pub fn left(psi: f64) -> Vector3<f64> {
    Vector3::new(psi.cos(), 0.0, -psi.sin())
}

#[derive(Debug, Clone, Copy)]
struct Piece {
    /// Arc length at the start of the piece, metres.
    s0: f64,
    len: f64,
    /// Start point (x, z) and heading.
    p0: (f64, f64),
    psi0: f64,
    /// Signed curvature, 1/m (0 for a straight piece).
    kappa: f64,
}

/// A point of the centreline.
#[derive(Debug, Clone, Copy)]
pub struct Station {
    /// Centreline point, map frame, metres (y = smoothed elevation).
    pub pos: Vector3<f64>,
    /// Heading (yaw), radians.
    pub psi: f64,
    /// Elevation slope dy/ds of the smoothed profile.
    pub slope: f64,
    /// Signed horizontal curvature, 1/m (positive: turning left).
    pub kappa: f64,
}

/// A horizontal path with rounded corners and a smoothed elevation profile.
#[derive(Debug, Clone)]
pub struct Centreline {
    pieces: Vec<Piece>,
    /// (arc length, elevation) at each node.
    knots: Vec<(f64, f64)>,
    smooth: f64,
    length: f64,
}

fn wrap_angle(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    (a + std::f64::consts::PI).rem_euclid(t) - std::f64::consts::PI
}

impl Centreline {
    /// Rounds the corners of the polyline through `nodes` (map frame, metres) with arcs
    /// of radius `radius` (reduced where segments are short) and smooths the elevation
    /// over ±`smooth` metres. Needs at least two nodes.
    pub fn new(nodes: &[Vector3<f64>], radius: f64, smooth: f64) -> Centreline {
        assert!(nodes.len() >= 2, "a centreline needs two nodes");
        let n = nodes.len();
        let seg_len: Vec<f64> = (0..n - 1).map(|i| ((nodes[i + 1].x - nodes[i].x).hypot(nodes[i + 1].z - nodes[i].z)).max(1e-6)).collect();
        let psi: Vec<f64> = (0..n - 1).map(|i| (nodes[i + 1].x - nodes[i].x).atan2(nodes[i + 1].z - nodes[i].z)).collect();
        // Tangent length and radius at each node (0 at the ends).
        let mut tan_len = vec![0.0; n];
        let mut rad = vec![0.0; n];
        let mut turn = vec![0.0; n];
        for i in 1..n - 1 {
            let th = wrap_angle(psi[i] - psi[i - 1]);
            let half = (th.abs() / 2.0).tan();
            if th.abs() < 1e-9 {
                continue;
            }
            let max_t = 0.45 * seg_len[i - 1].min(seg_len[i]);
            let t = (radius * half).min(max_t);
            tan_len[i] = t;
            rad[i] = t / half;
            turn[i] = th;
        }
        let mut pieces = Vec::new();
        let mut knots = Vec::with_capacity(n);
        let mut s = 0.0;
        knots.push((0.0, nodes[0].y));
        for i in 0..n - 1 {
            let h = (psi[i].sin(), psi[i].cos());
            let p0 = (nodes[i].x + h.0 * tan_len[i], nodes[i].z + h.1 * tan_len[i]);
            let len = (seg_len[i] - tan_len[i] - tan_len[i + 1]).max(0.0);
            pieces.push(Piece { s0: s, len, p0, psi0: psi[i], kappa: 0.0 });
            s += len;
            if i + 1 < n - 1 {
                let arc_len = rad[i + 1] * turn[i + 1].abs();
                let pe = (p0.0 + h.0 * len, p0.1 + h.1 * len);
                if arc_len > 0.0 {
                    pieces.push(Piece { s0: s, len: arc_len, p0: pe, psi0: psi[i], kappa: turn[i + 1].signum() / rad[i + 1] });
                }
                knots.push((s + arc_len / 2.0, nodes[i + 1].y));
                s += arc_len;
            }
        }
        knots.push((s, nodes[n - 1].y));
        Centreline { pieces, knots, smooth: smooth.max(1e-3), length: s }
    }

    /// Total arc length, metres.
    pub fn length(&self) -> f64 {
        self.length
    }

    /// Piecewise-linear elevation through the knots (extrapolated at the ends).
    fn elevation_linear(&self, s: f64) -> f64 {
        let k = &self.knots;
        let j = k.partition_point(|&(ks, _)| ks <= s).saturating_sub(1).min(k.len() - 2);
        let (s0, y0) = k[j];
        let (s1, y1) = k[j + 1];
        let m = if s1 - s0 > 1e-9 { (y1 - y0) / (s1 - s0) } else { 0.0 };
        y0 + m * (s - s0)
    }

    /// The centreline at arc length `s` (clamped to `[0, length]` for the plan,
    /// elevation smoothed).
    pub fn at(&self, s: f64) -> Station {
        let sc = s.clamp(0.0, self.length);
        let i = self.pieces.partition_point(|p| p.s0 + p.len < sc).min(self.pieces.len() - 1);
        let p = &self.pieces[i];
        let u = (sc - p.s0).clamp(0.0, p.len);
        let (x, z, psi) = if p.kappa == 0.0 {
            (p.p0.0 + p.psi0.sin() * u, p.p0.1 + p.psi0.cos() * u, p.psi0)
        } else {
            let psi = p.psi0 + p.kappa * u;
            let (l0, l1) = (left(p.psi0), left(psi));
            (p.p0.0 + (l0.x - l1.x) / p.kappa, p.p0.1 + (l0.z - l1.z) / p.kappa, psi)
        };
        // Box smoothing of the linear profile over ±w: a quadratic blend at each kink.
        let w = self.smooth;
        let n = 8;
        let mut y = 0.0;
        for k in 0..n {
            let t = -w + (k as f64 + 0.5) * 2.0 * w / n as f64;
            y += self.elevation_linear(s + t);
        }
        y /= n as f64;
        let slope = (self.elevation_linear(s + w) - self.elevation_linear(s - w)) / (2.0 * w);
        Station { pos: Vector3::new(x, y, z), psi, slope, kappa: p.kappa }
    }
}

/// How a camera moves along a centreline.
#[derive(Debug, Clone)]
pub struct MotionSpec {
    /// Speed range, metres per frame.
    pub speed: (f64, f64),
    /// Fraction by which the speed drops inside bends (0..1).
    pub turn_slowdown: f64,
    /// Lateral offset from the centreline, metres (positive: right of travel).
    pub lateral: f64,
    /// Height above the centreline elevation, metres.
    pub height: f64,
    /// Amplitudes of the smooth wobble: pitch, roll, yaw (radians), vertical bob (metres).
    pub wobble: (f64, f64, f64, f64),
    /// Sudden jolts (potholes, bumps, hand shake) every 15–45 frames.
    pub abrupt: bool,
    /// Arc length at the first frame, metres.
    pub start_s: f64,
}

/// A jolt: a sudden impulse in pitch/roll/yaw (radians) and height (metres) that rings
/// down over a few frames.
#[derive(Debug, Clone, Copy)]
struct Jolt {
    frame: usize,
    amp: [f64; 4],
    speed_kick: f64,
}

impl Jolt {
    fn envelope(&self, k: usize) -> f64 {
        if k < self.frame {
            return 0.0;
        }
        let dt = (k - self.frame) as f64;
        (-dt / 1.6).exp() * (1.9 * dt).cos()
    }
}

/// Camera-to-map poses (KITTI camera axes) for `frames` frames along `line`, and the
/// arc length of each frame. Deterministic in `seed`.
pub fn camera_poses(line: &Centreline, spec: &MotionSpec, frames: usize, seed: u64) -> (Vec<Pose>, Vec<f64>) {
    let mut rng = RandomStream::new(seed ^ 0x6361_6d65_7261);
    let sd = (rng.next_u64() & 0xffff_ffff) as u32;
    let mut jolts = Vec::new();
    if spec.abrupt {
        let mut k = 5 + rng.below(15) as usize;
        while k < frames {
            jolts.push(Jolt {
                frame: k,
                amp: [
                    rng.sign() * rng.range(0.03, 0.08),
                    rng.sign() * rng.range(0.015, 0.05),
                    rng.sign() * rng.range(0.01, 0.04),
                    rng.sign() * rng.range(0.03, 0.10),
                ],
                speed_kick: rng.range(-0.4, 0.4),
            });
            k += 15 + rng.below(30) as usize;
        }
    }
    let in_arc = |s: f64| -> f64 {
        let mut a = 0.0;
        for j in -2..=5 {
            if line.at(s + j as f64 * 3.0).kappa != 0.0 {
                a += 1.0;
            }
        }
        a / 8.0
    };
    let (lo, hi) = spec.speed;
    let mut s = spec.start_s;
    let mut poses = Vec::with_capacity(frames);
    let mut arcs = Vec::with_capacity(frames);
    for k in 0..frames {
        let kf = k as f64;
        let st = line.at(s);
        let mut j = [0.0; 4];
        let mut kick = 0.0;
        for jo in &jolts {
            let e = jo.envelope(k);
            for (ji, a) in j.iter_mut().zip(jo.amp) {
                *ji += e * a;
            }
            if k == jo.frame || k == jo.frame + 1 {
                kick += jo.speed_kick;
            }
        }
        let (wp, wr, wy, wb) = spec.wobble;
        let pitch = st.slope.atan() + wp * gradient1(sd, kf / 17.0) + j[0];
        let roll = wr * gradient1(sd + 1, kf / 23.0) + j[1];
        let yaw = st.psi + wy * gradient1(sd + 2, kf / 13.0) + j[2];
        let bob = wb * gradient1(sd + 3, kf / 5.0) + j[3];
        let right = -left(st.psi);
        let pos = st.pos + right * spec.lateral + Vector3::y() * (spec.height + bob);
        let base = Matrix3::from_columns(&[-left(yaw), -Vector3::y(), forward(yaw)]);
        let r = base
            * Rotation3::from_axis_angle(&Vector3::x_axis(), pitch).matrix()
            * Rotation3::from_axis_angle(&Vector3::z_axis(), roll).matrix();
        let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
        poses.push(Pose::from_parts(Translation3::from(pos), rot));
        arcs.push(s);
        let base_v = lo + (hi - lo) * (0.5 + 0.6 * gradient1(sd + 4, kf / 40.0)).clamp(0.0, 1.0);
        let v = base_v * (1.0 - spec.turn_slowdown * in_arc(s)) * (1.0 + kick);
        s += v.max(0.05);
    }
    (poses, arcs)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square_path() -> Centreline {
        let nodes =
            [Vector3::new(0.0, 0.0, 0.0), Vector3::new(0.0, 0.0, 50.0), Vector3::new(50.0, 5.0, 50.0), Vector3::new(50.0, 5.0, 100.0)];
        Centreline::new(&nodes, 10.0, 5.0)
    }

    #[test]
    fn centreline_is_continuous_with_rounded_corners() {
        let c = square_path();
        // Two 90° corners of radius 10: 150 − 4·10 + 2·(π/2)·10.
        let expect = 150.0 - 40.0 + std::f64::consts::PI * 10.0;
        assert!((c.length() - expect).abs() < 1e-9, "{}", c.length());
        let mut prev = c.at(0.0);
        for i in 1..=400 {
            let st = c.at(c.length() * i as f64 / 400.0);
            let step = (st.pos - prev.pos).norm();
            assert!(step < c.length() / 400.0 * 1.2 + 0.02, "jump at {i}: {step}");
            assert!(wrap_angle(st.psi - prev.psi).abs() < 0.05);
            prev = st;
        }
        assert!((c.at(c.length()).pos - Vector3::new(50.0, 5.0, 100.0)).norm() < 1e-6);
    }

    #[test]
    fn poses_are_rigid_smooth_and_seeded() {
        let c = square_path();
        let spec = MotionSpec {
            speed: (1.0, 2.0),
            turn_slowdown: 0.4,
            lateral: 2.0,
            height: 1.65,
            wobble: (0.01, 0.01, 0.005, 0.02),
            abrupt: false,
            start_s: 0.0,
        };
        let (p, s) = camera_poses(&c, &spec, 60, 9);
        let (q, _) = camera_poses(&c, &spec, 60, 9);
        assert_eq!(p, q);
        assert!(s.windows(2).all(|w| w[1] > w[0] && w[1] - w[0] <= 2.3));
        for w in p.windows(2) {
            let rel = w[0].inverse() * w[1];
            // Bends of radius 10 m at ≤ 2·(1 − 0.4) m per frame turn ≤ 0.12 rad per
            // frame; the wobble adds at most its amplitudes' worth on top.
            assert!(rel.rotation.angle() < 0.12 + 0.025 + 0.01, "rotation step {}", rel.rotation.angle());
            // Forward motion is along the camera's +z.
            assert!(rel.translation.vector.z > 0.5);
        }
        let (r, _) = camera_poses(&c, &spec, 60, 10);
        assert_ne!(p, r);
    }
}
