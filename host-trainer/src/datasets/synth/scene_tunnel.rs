//! The `tunnel` scene: a mine drift with turns, junctions and changes of slope, lit
//! only by a head lamp on the camera.
//!
//! Geometry (map frame, y up, metres) is a union of convex *segments*: each is the
//! inside of a cylinder of radius `R` around the segment axis, above a floor plane
//! `floor` below the axis, between two end caps. Consecutive segments overlap past
//! their common node, side branches (junctions) overlap the main drift, and a ray's
//! hit is where it leaves the connected part of the union that contains the camera —
//! exact, with no tessellation or marching. Pipes, crates and drums are analytic
//! solids inside. Appearance is in [`super::tunnel_materials`].

use nalgebra::Vector3;

use super::camera_path::{forward, Centreline, MotionSpec};
use super::geom::{cylinder_z, slab, LocalFrame, Shape, Solid, Span};
use super::noise::{gradient1, smoothstep};
use super::render::{RaySample, SceneModel, Sensor};
use super::rng::RandomStream;
use super::texture::Rgb;
use super::tunnel_materials::{self as mat, Surface};
use crate::datasets::camera::{IndexIntrinsics, Pose};

/// Face ids of a segment.
pub(crate) const WALL: u8 = 10;
pub(crate) const FLOOR: u8 = 11;
pub(crate) const CAP0: u8 = 12;
pub(crate) const CAP1: u8 = 13;

/// Solid materials.
pub(crate) const PIPE: u16 = 1;
pub(crate) const CRATE: u16 = 2;
pub(crate) const DRUM: u16 = 3;

/// Depth of the floor below the tunnel axis, metres.
const FLOOR_BELOW_AXIS: f64 = 1.25;
/// Camera height above the floor, metres.
const CAMERA_ABOVE_FLOOR: f64 = 1.55;
/// Ray-cast range: anything farther than this cannot be stored in a depth PNG anyway.
const RANGE: f64 = 340.0;

/// Wall finish of a segment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Finish {
    Rock,
    Shotcrete,
    /// Wet, dark rock: the "dark stretches".
    DarkRock,
}

/// One convex piece of the drift.
#[derive(Debug, Clone)]
pub(crate) struct Segment {
    /// Origin at the start node on the axis; local z along the axis, y "up".
    pub frame: LocalFrame,
    pub len: f64,
    pub ext0: f64,
    pub ext1: f64,
    pub radius: f64,
    pub floor: f64,
    /// Distance along the drift at the segment origin (texture coordinate), metres.
    pub s0: f64,
    pub finish: Finish,
    /// Rock colours (base, secondary, strata).
    pub palette: [Rgb; 3],
    /// Spacing of steel arches, metres (0: none).
    pub supports: f64,
    pub rails: bool,
    /// Cable bundle: side (+1 left, −1 right) and angle from the crown, radians.
    pub cables: Option<(f64, f64)>,
    bound_centre: Vector3<f64>,
    bound_radius: f64,
}

impl Segment {
    fn new(a: Vector3<f64>, b: Vector3<f64>, radius: f64, ext0: f64, ext1: f64, s0: f64) -> Segment {
        let len = (b - a).norm();
        let frame = LocalFrame::looking(a, b - a);
        let mid = frame.centre + frame.axes.column(2) * ((len + ext1 - ext0) / 2.0);
        Segment {
            frame,
            len,
            ext0,
            ext1,
            radius,
            floor: FLOOR_BELOW_AXIS,
            s0,
            finish: Finish::Rock,
            palette: [[0.2; 3]; 3],
            supports: 0.0,
            rails: false,
            cables: None,
            bound_centre: mid,
            bound_radius: (len + ext0 + ext1) / 2.0 + radius * 1.5,
        }
    }

    /// Where the ray (local coordinates) is inside this segment.
    #[inline]
    fn span_local(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Span {
        cylinder_z(o, d, self.radius, WALL).and(slab(o.y, d.y, -self.floor, f64::INFINITY, FLOOR, FLOOR)).and(slab(
            o.z,
            d.z,
            -self.ext0,
            self.len + self.ext1,
            CAP0,
            CAP1,
        ))
    }

    fn distance_to(&self, p: &Vector3<f64>) -> f64 {
        ((p - self.bound_centre).norm() - self.bound_radius).max(0.0)
    }
}

/// Seeded lamp and exposure schedule of one frame.
#[derive(Debug, Clone, Copy)]
struct Lighting {
    lamp: f64,
    exposure: f64,
    haze: f64,
}

/// The tunnel world.
#[derive(Debug, Clone)]
pub struct TunnelScene {
    pub(crate) segments: Vec<Segment>,
    pub(crate) solids: Vec<Solid>,
    centreline: Centreline,
    lighting: Vec<Lighting>,
    seed: u64,
    pub(crate) tex_seed: u32,
}

/// Per-frame view: the segments and solids within range of the camera.
#[derive(Debug)]
pub struct TunnelView<'a> {
    segments: Vec<&'a Segment>,
    solids: Vec<&'a Solid>,
    lamp_dir: Vector3<f64>,
    light: Lighting,
}

impl TunnelScene {
    /// Builds a drift long enough for `frames` frames at up to 0.8 m/frame.
    pub fn new(seed: u64, frames: usize) -> TunnelScene {
        let mut rng = RandomStream::new(seed ^ 0x7475_6e6e_656c);
        let need = frames as f64 * 0.85 + 40.0;
        // Main drift nodes: heading kept within ±70° of the start so it never loops.
        let mut nodes = vec![Vector3::zeros()];
        let mut psi = 0.0f64;
        let mut slope = 0.0f64;
        let mut total = 0.0;
        let mut first = true;
        while total < need {
            let len = if first { 26.0 } else { rng.range(14.0, 40.0) };
            if !first {
                if rng.chance(0.65) {
                    let mut turn = rng.sign() * rng.range(10f64, 55.0).to_radians();
                    if (psi + turn).abs() > 70f64.to_radians() {
                        turn = -turn;
                    }
                    psi += turn;
                }
                if rng.chance(0.45) {
                    slope = rng.range(-0.08, 0.08);
                }
            }
            first = false;
            let last = *nodes.last().unwrap();
            nodes.push(last + Vector3::new(psi.sin() * len, slope * len, psi.cos() * len));
            total += len;
        }
        let n_seg = nodes.len() - 1;
        let radii: Vec<f64> = (0..n_seg).map(|_| rng.range(2.3, 2.9)).collect();
        let mut segments = Vec::new();
        let mut s_acc = 0.0;
        let joint_ext = |i: usize, r: f64| -> f64 {
            // Extension past node i (between segment i−1 and i) so the union is watertight.
            let a = (nodes[i] - nodes[i - 1]).normalize();
            let b = (nodes[i + 1] - nodes[i]).normalize();
            let th = a.dot(&b).clamp(-1.0, 1.0).acos();
            r * (th / 2.0).tan() + 0.6
        };
        let tex_seed = (rng.next_u64() & 0xffff_ffff) as u32;
        let mut finish = Finish::Rock;
        let mut palette = mat::rock_palette(&mut rng);
        let mut rails = false;
        let mut cables: Option<(f64, f64)> = None;
        for i in 0..n_seg {
            let r_here = radii[i];
            let ext0 = if i == 0 { 0.0 } else { joint_ext(i, r_here.max(radii[i - 1])) };
            let ext1 = if i + 1 == n_seg { 0.0 } else { joint_ext(i + 1, r_here.max(radii[i + 1])) };
            let mut seg = Segment::new(nodes[i], nodes[i + 1], r_here, ext0, ext1, s_acc);
            if i == 0 || rng.chance(0.45) {
                let roll = rng.uniform();
                finish = if roll < 0.5 {
                    Finish::Rock
                } else if roll < 0.82 {
                    Finish::Shotcrete
                } else {
                    Finish::DarkRock
                };
                palette = mat::rock_palette(&mut rng);
            }
            if rng.chance(0.3) {
                rails = !rails;
            }
            if rng.chance(0.35) {
                cables = if rng.chance(0.75) { Some((rng.sign(), rng.range(0.9, 1.25))) } else { None };
            }
            seg.finish = finish;
            seg.palette = palette;
            seg.rails = rails;
            seg.cables = cables;
            seg.supports = if rng.chance(0.35) { rng.range(1.4, 2.6) } else { 0.0 };
            s_acc += seg.len;
            segments.push(seg);
        }
        let main_count = segments.len();
        // Junctions: dead-end side drifts at some nodes, kept clear of the main drift.
        for i in 1..n_seg {
            if !rng.chance(0.35) {
                continue;
            }
            let d_in = nodes[i] - nodes[i - 1];
            let heading = d_in.x.atan2(d_in.z) + rng.sign() * rng.range(55f64, 100.0).to_radians();
            let len = rng.range(8.0, 24.0);
            let end = nodes[i] + forward(heading) * len;
            let clear = (0..n_seg).filter(|&j| j + 1 != i && j != i).all(|j| point_segment_distance(&end, &nodes[j], &nodes[j + 1]) > 7.0);
            if !clear {
                continue;
            }
            let r = rng.range(2.0, 2.5);
            let mut seg = Segment::new(nodes[i], end, r, 0.3, 0.0, 1000.0 * i as f64);
            seg.finish = if rng.chance(0.5) { Finish::DarkRock } else { Finish::Rock };
            seg.palette = mat::rock_palette(&mut rng);
            seg.supports = if rng.chance(0.5) { rng.range(1.4, 2.6) } else { 0.0 };
            segments.push(seg);
        }
        let solids = place_solids(&segments[..main_count], &mut rng);
        let centreline = Centreline::new(&nodes, 7.0, 5.0);
        let lighting = lighting_schedule(frames, &mut rng);
        TunnelScene { segments, solids, centreline, lighting, seed, tex_seed }
    }

    /// The drift's axis (camera path centreline), map frame.
    pub fn centreline(&self) -> &Centreline {
        &self.centreline
    }

    /// How the camera moves: 0.3–0.8 m/frame, near the middle of the drift.
    pub fn motion(&self, abrupt: bool) -> MotionSpec {
        MotionSpec {
            speed: (0.3, 0.8),
            turn_slowdown: 0.3,
            lateral: 0.2,
            height: CAMERA_ABOVE_FLOOR - FLOOR_BELOW_AXIS,
            wobble: (0.012, 0.015, 0.01, 0.015),
            abrupt,
            start_s: 4.0,
        }
    }

    /// First exit from the union of segments, and what was hit there.
    fn cast(&self, segs: &[&Segment], o: &Vector3<f64>, d: &Vector3<f64>) -> Option<(f64, usize, u8)> {
        let mut spans: [(Span, usize); 48] = [(Span::EMPTY, 0); 48];
        let mut n = 0;
        for (k, seg) in segs.iter().enumerate() {
            if n == spans.len() {
                break;
            }
            // Bounding-sphere rejection.
            let oc = o - seg.bound_centre;
            let a = d.dot(d);
            let b = oc.dot(d);
            let c = oc.dot(&oc) - seg.bound_radius * seg.bound_radius;
            if c > 0.0 && (b > 0.0 || b * b < a * c) {
                continue;
            }
            let ol = seg.frame.to_local(o);
            let dl = seg.frame.dir_to_local(d);
            let s = seg.span_local(&ol, &dl);
            if !s.is_empty() && s.t1 > 0.0 {
                spans[n] = (s, k);
                n += 1;
            }
        }
        let spans = &spans[..n];
        let mut best: Option<(f64, usize, u8)> = None;
        for (s, k) in spans {
            if s.t0 <= 0.0 && best.is_none_or(|b| s.t1 > b.0) {
                best = Some((s.t1, *k, s.f1));
            }
        }
        let (mut end, mut k, mut f) = best?;
        loop {
            let mut grown = false;
            for (s, kk) in spans {
                if s.t0 <= end && s.t1 > end + 1e-9 {
                    end = s.t1;
                    k = *kk;
                    f = s.f1;
                    grown = true;
                }
            }
            if !grown {
                break;
            }
        }
        Some((end, k, f))
    }
}

fn point_segment_distance(p: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let ab = b - a;
    let t = ((p - a).dot(&ab) / ab.dot(&ab)).clamp(0.0, 1.0);
    (p - (a + ab * t)).norm()
}

/// Pipes along the walls (in runs over several segments), crates and drums on the floor.
fn place_solids(segs: &[Segment], rng: &mut RandomStream) -> Vec<Solid> {
    let mut solids = Vec::new();
    let mut pipe: Option<(f64, f64, f64, u32)> = None;
    for (i, seg) in segs.iter().enumerate() {
        if rng.chance(0.3) {
            pipe =
                if rng.chance(0.7) { Some((rng.sign(), rng.range(0.75, 1.2), rng.range(0.08, 0.28), rng.next_u64() as u32)) } else { None };
        }
        let ax = seg.frame.axes;
        let (x, y, z) = (ax.column(0).into_owned(), ax.column(1).into_owned(), ax.column(2).into_owned());
        if let Some((side, phi, r, tag)) = pipe {
            let rho = seg.radius - r - 0.1;
            let c = seg.frame.centre + x * (side * rho * phi.sin()) + y * (rho * phi.cos()) + z * (seg.len / 2.0);
            let frame = LocalFrame { centre: c, axes: nalgebra::Matrix3::from_columns(&[x, z, -y]) };
            solids.push(Solid::new(frame, Shape::Cylinder(r, seg.len / 2.0), PIPE, tag));
        }
        // A few crates and drums along the walls, away from the camera's lane.
        let half_floor = (seg.radius * seg.radius - seg.floor * seg.floor).sqrt();
        let count = rng.below(3) as usize + usize::from(i % 3 == 0);
        for _ in 0..count {
            let along = rng.range(1.0, (seg.len - 1.0).max(1.5));
            let side = rng.sign();
            let tag = rng.next_u64() as u32;
            if rng.chance(0.55) {
                let h = Vector3::new(rng.range(0.25, 0.5), rng.range(0.25, 0.5), rng.range(0.25, 0.6));
                let lat = side * (half_floor - h.x.max(h.z) - 0.25);
                let yaw = rng.range(-0.4, 0.4);
                let c = seg.frame.centre + x * lat + y * (h.y - seg.floor) + z * along;
                let fwd = z * yaw.cos() + x * yaw.sin();
                let mut frame = LocalFrame::looking(c, fwd);
                // Sit flat on the (possibly sloping) floor: keep the segment's up.
                let xx = y.cross(&fwd).normalize();
                frame.axes = nalgebra::Matrix3::from_columns(&[xx, y, fwd]);
                solids.push(Solid::new(frame, Shape::Box(h), CRATE, tag));
            } else {
                let r = 0.29;
                let lat = side * (half_floor - r - 0.3);
                let c = seg.frame.centre + x * lat + y * (0.44 - seg.floor) + z * along;
                let frame = LocalFrame { centre: c, axes: ax };
                solids.push(Solid::new(frame, Shape::Cylinder(r, 0.44), DRUM, tag));
            }
        }
    }
    solids
}

/// Lamp power, exposure and haze per frame: slow auto-exposure drift, occasional
/// sudden exposure changes (×0.55–0.75 or ×1.4–1.8 for a few frames) and dark
/// stretches where the lamp dims to 15–35 %.
fn lighting_schedule(frames: usize, rng: &mut RandomStream) -> Vec<Lighting> {
    let sd = rng.next_u64() as u32;
    let mut lamp = vec![1.0; frames];
    let mut jump = vec![1.0; frames];
    let mut k = 20 + rng.below(60) as usize;
    while k < frames {
        let dur = 6 + rng.below(15) as usize;
        let level = rng.range(0.15, 0.35);
        for (j, l) in lamp.iter_mut().enumerate().skip(k).take(dur + 4) {
            let t = (j - k) as f64;
            let inside = smoothstep(0.0, 2.0, t) * (1.0 - smoothstep(dur as f64, dur as f64 + 3.0, t));
            *l = 1.0 - (1.0 - level) * inside;
        }
        k += dur + 60 + rng.below(120) as usize;
    }
    let mut k = 30 + rng.below(60) as usize;
    while k < frames {
        let factor = if rng.chance(0.5) { rng.range(0.55, 0.75) } else { rng.range(1.4, 1.8) };
        let dur = 4 + rng.below(9) as usize;
        for (j, e) in jump.iter_mut().enumerate().skip(k) {
            let t = (j - k) as f64;
            let w = if t < dur as f64 { 1.0 } else { (-(t - dur as f64) / 3.0).exp() };
            if w < 1e-3 {
                break;
            }
            *e *= factor.powf(w);
        }
        k += dur + 50 + rng.below(100) as usize;
    }
    (0..frames)
        .map(|k| {
            let kf = k as f64;
            Lighting {
                lamp: lamp[k],
                exposure: 1.0 * (1.0 + 0.15 * gradient1(sd, kf / 50.0)) * jump[k],
                haze: 0.025 * (1.0 + 0.9 * gradient1(sd + 1, kf / 70.0)).max(0.1),
            }
        })
        .collect()
}

impl SceneModel for TunnelScene {
    type View<'a> = TunnelView<'a>;

    fn view<'a>(&'a self, frame: usize, cam: &Pose, _k: &IndexIntrinsics) -> TunnelView<'a> {
        let c = cam.translation.vector;
        let segments = self.segments.iter().filter(|s| s.distance_to(&c) < RANGE).collect();
        let solids = self.solids.iter().filter(|s| (s.frame.centre - c).norm() - s.bound < RANGE).collect();
        let lamp_dir = cam.rotation * Vector3::z();
        let light = self.lighting[frame.min(self.lighting.len() - 1)];
        TunnelView { segments, solids, lamp_dir, light }
    }

    fn trace(&self, view: &TunnelView<'_>, o: &Vector3<f64>, d: &Vector3<f64>, pixel_angle: f64) -> RaySample {
        let Some((t_wall, k, face)) = self.cast(&view.segments, o, d) else {
            return RaySample { depth: 0.0, radiance: [0.0; 3] };
        };
        let mut t = t_wall;
        let mut surface = Surface::Segment(view.segments[k], face);
        for s in &view.solids {
            if let Some(h) = s.hit(o, d, 1e-4, t) {
                t = h.t;
                surface = Surface::Solid(s, h);
            }
        }
        let p = o + d * t;
        let dist = t * d.norm();
        let dhat = d / d.norm();
        let (albedo, n) = mat::shade(self, &surface, &p, &dhat, dist * pixel_angle);
        let l = -dhat;
        let cos_i = n.dot(&l).max(0.0);
        let cos_a = dhat.dot(&view.lamp_dir);
        let profile = mat::lamp_profile(cos_a);
        let power = 12.0 * view.light.lamp;
        let e = power * profile * cos_i / (dist * dist + 0.3);
        let sigma = view.light.haze;
        let att = (-2.0 * sigma * dist).exp();
        let inscatter = 0.012 * power * profile * (1.0 - (-sigma * dist.min(25.0)).exp());
        let radiance =
            [albedo[0] * e * att + inscatter * 0.95, albedo[1] * e * att + inscatter * 0.9, albedo[2] * e * att + inscatter * 0.8];
        RaySample { depth: t, radiance }
    }

    fn sensor(&self, frame: usize) -> Sensor {
        let light = self.lighting[frame.min(self.lighting.len() - 1)];
        Sensor { exposure: light.exposure, read_noise: 0.010, shot_noise: 0.012, seed: self.seed ^ 0x6e6f_6973_65 }
    }
}
