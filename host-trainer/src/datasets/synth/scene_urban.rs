//! The `urban` scene: a street canyon in daylight, with parked cars, trees, lamp posts
//! and optionally independently moving cars (`--movers`).
//!
//! Streets are convex *strips* (map frame, y up, metres): between two facade planes,
//! above the ground plane, between two end caps (the buildings across a T-junction).
//! The free space is their union; a ray leaving it through a facade below that
//! building's roof line hits the facade, above it the ray passes over the roof (and may
//! enter another street, or reach the sky). Sidewalks, cars, trees and posts are solids.
//! Sunlight is shadowed by the same geometry. The route is a staircase of straight
//! streets joined by 90° corners and gentle bends, so it never crosses itself.
//! Appearance is in [`super::urban_materials`].

use nalgebra::Vector3;

use super::camera_path::{forward, left, Centreline, MotionSpec};
use super::geom::{LocalFrame, Shape, Solid, SolidHit, Span};
use super::render::{RaySample, SceneModel, Sensor};
use super::rng::RandomStream;
use super::texture::{add, mul, scale};
use super::urban_materials as mat;
use super::urban_strip::{make_strip, Strip, GROUND};
use crate::datasets::camera::{IndexIntrinsics, Pose};

/// Solid materials.
pub(crate) const SIDEWALK: u16 = 1;
pub(crate) const CAR_BODY: u16 = 2;
pub(crate) const CAR_CABIN: u16 = 3;
pub(crate) const WHEEL: u16 = 4;
pub(crate) const TRUNK: u16 = 5;
pub(crate) const CROWN: u16 = 6;
pub(crate) const POLE: u16 = 7;
pub(crate) const CRATE: u16 = 8;

const RANGE: f64 = 340.0;
const CAMERA_HEIGHT: f64 = 1.65;

/// A group of solids with one bounding sphere (a car, a tree...).
#[derive(Debug, Clone)]
pub(crate) struct Group {
    centre: Vector3<f64>,
    radius: f64,
    solids: Vec<Solid>,
}

impl Group {
    fn new(solids: Vec<Solid>) -> Group {
        let centre = solids.iter().map(|s| s.frame.centre).sum::<Vector3<f64>>() / solids.len() as f64;
        let radius = solids.iter().map(|s| (s.frame.centre - centre).norm() + s.bound).fold(0.0, f64::max);
        Group { centre, radius, solids }
    }

    #[inline]
    fn may_hit(&self, o: &Vector3<f64>, d: &Vector3<f64>, t_max: f64) -> bool {
        let oc = o - self.centre;
        let a = d.dot(d);
        let b = oc.dot(d);
        let c = oc.dot(&oc) - self.radius * self.radius;
        let disc = b * b - a * c;
        disc >= 0.0 && (-b + disc.sqrt()) / a > 0.0 && (-b - disc.sqrt()) / a < t_max
    }
}

/// An independently moving car.
#[derive(Debug, Clone, Copy)]
struct Mover {
    s0: f64,
    speed: f64,
    lateral: f64,
    oncoming: bool,
    tag: u32,
}

/// The urban world.
#[derive(Debug, Clone)]
pub struct UrbanScene {
    pub(crate) strips: Vec<Strip>,
    groups: Vec<Group>,
    movers: Vec<Mover>,
    centreline: Centreline,
    sun: Vector3<f64>,
    seed: u64,
    pub(crate) tex_seed: u32,
}

/// Per-frame view: nearby strips, solid groups in the view frustum (primary rays) and
/// in range (shadow rays), and the movers placed for this frame.
#[derive(Debug)]
pub struct UrbanView<'a> {
    strips: Vec<&'a Strip>,
    visible: Vec<&'a Group>,
    casters: Vec<&'a Group>,
    movers: Vec<Group>,
}

/// What a ray hit.
#[derive(Debug)]
pub(crate) enum UrbanHit<'a> {
    Facade(&'a Strip, u8),
    Ground,
    Solid(&'a Solid, SolidHit),
}

/// The four solids of a car (body, cabin, two axles) facing `fwd` at ground point `base`.
fn car(base: Vector3<f64>, fwd: Vector3<f64>, tag: u32) -> Vec<Solid> {
    let f = LocalFrame::looking(base, fwd);
    let (x, y, z) = (f.axes.column(0).into_owned(), f.axes.column(1).into_owned(), f.axes.column(2).into_owned());
    let at = |lx: f64, ly: f64, lz: f64| base + x * lx + y * ly + z * lz;
    let mut v = vec![
        Solid::new(LocalFrame { centre: at(0.0, 0.68, 0.0), axes: f.axes }, Shape::Box(Vector3::new(0.88, 0.36, 2.15)), CAR_BODY, tag),
        Solid::new(LocalFrame { centre: at(0.0, 1.28, -0.25), axes: f.axes }, Shape::Box(Vector3::new(0.78, 0.26, 1.1)), CAR_CABIN, tag),
    ];
    let wheel_axes = nalgebra::Matrix3::from_columns(&[y, x, -z]);
    for lz in [-1.35, 1.35] {
        v.push(Solid::new(LocalFrame { centre: at(0.0, 0.33, lz), axes: wheel_axes }, Shape::Cylinder(0.33, 0.9), WHEEL, tag));
    }
    v
}

impl UrbanScene {
    /// Builds a city route long enough for `frames` frames at up to 2 m/frame, with
    /// `movers` moving cars.
    pub fn new(seed: u64, frames: usize, movers: usize) -> UrbanScene {
        let mut rng = RandomStream::new(seed ^ 0x7572_6261_6e);
        let need = frames as f64 * 2.1 + 60.0;
        let mut nodes = vec![Vector3::zeros()];
        let mut widths = Vec::new();
        let mut base = 0.0f64; // 0 or ±90°
        let mut total = 0.0;
        let mut psi_prev = 0.0;
        while total < need {
            let first = widths.is_empty();
            if !first && rng.chance(0.6) {
                base = if base == 0.0 { rng.sign() * std::f64::consts::FRAC_PI_2 } else { 0.0 };
            }
            let wobble = if base == 0.0 { 12f64 } else { 6.0 };
            let mut psi = base + rng.range(-wobble, wobble).to_radians();
            if first {
                psi = 0.0;
            } else if (psi - psi_prev).abs() < 4f64.to_radians() {
                psi = psi_prev; // no kink worth a corner
            }
            psi_prev = psi;
            let len = if base == 0.0 { rng.range(80.0, 160.0) } else { rng.range(60.0, 120.0) };
            let last = *nodes.last().unwrap();
            nodes.push(last + forward(psi) * len);
            let rw = rng.range(5.2, 6.2);
            widths.push((rw + rng.range(3.0, 5.5), rw));
            total += len;
        }
        let n_seg = nodes.len() - 1;
        let tex_seed = rng.next_u64() as u32;
        // Turn at each interior node (radians) and whether it is a street corner.
        let turn = |i: usize| -> f64 {
            let a = nodes[i] - nodes[i - 1];
            let b = nodes[i + 1] - nodes[i];
            (a.z * b.x - a.x * b.z).atan2(a.x * b.x + a.z * b.z).abs()
        };
        let corner = |i: usize| i > 0 && i < n_seg && turn(i) > 45f64.to_radians();
        // Extension past node i: at a corner, to 0.5 m short of the crossing street's far
        // facade (so no two faces are coplanar); at a bend, just enough to close the wedge.
        let ext_at = |i: usize, w_other: f64, w_self: f64| -> f64 {
            if corner(i) {
                w_other - 0.5
            } else {
                w_other.max(w_self) * (turn(i) / 2.0).tan() + 0.5
            }
        };
        let mut strips: Vec<Strip> = Vec::new();
        for i in 0..n_seg {
            let (w, rw) = widths[i];
            let ext0 = if i == 0 { 25.0 } else { ext_at(i, widths[i - 1].0, w) };
            let ext1 = if i + 1 == n_seg { 40.0 } else { ext_at(i + 1, widths[i + 1].0, w) };
            let clear0 = if corner(i) { widths[i - 1].1 } else { 0.0 };
            let clear1 = if corner(i + 1) { widths[i + 1].1 } else { 0.0 };
            strips.push(make_strip(&mut rng, nodes[i], nodes[i + 1], w, rw, ext0, ext1, [clear0, clear1], [corner(i), corner(i + 1)]));
        }
        // Side streets: dead ends off the route, kept clear of every other street.
        let main = strips.clone();
        let mut openings: Vec<Vec<(usize, f64, f64)>> = vec![Vec::new(); n_seg];
        for (i, st) in main.iter().enumerate() {
            if st.len < 70.0 || !rng.chance(0.6) {
                continue;
            }
            let z = rng.range(30.0, st.len - 30.0);
            let side = if rng.chance(0.5) { 0usize } else { 1 };
            let dir_sign = if side == 1 { 1.0 } else { -1.0 };
            let x_axis = st.frame.axes.column(0).into_owned();
            let start = st.frame.centre + st.frame.axes.column(2) * z;
            let dir = x_axis * dir_sign;
            let len = rng.range(25.0, 50.0);
            let (rw, w) = {
                let rw = rng.range(4.5, 5.5);
                (rw, rw + rng.range(2.5, 4.0))
            };
            let clear = strips.iter().enumerate().filter(|&(j, _)| j != i).all(|(_, o)| {
                (0..=20).all(|k| {
                    let c = start + dir * (st.w + (len + 5.0) * k as f64 / 20.0);
                    [-w - 3.0, 0.0, w + 3.0].iter().all(|&off| {
                        let q = c + st.frame.axes.column(2) * off;
                        !o.contains(&q)
                    })
                })
            });
            if !clear {
                continue;
            }
            let end = start + dir * len;
            strips.push(make_strip(&mut rng, start, end, w, rw, st.w - 0.5, 0.0, [st.rw, 0.0], [true, false]));
            openings[i].push((side, z - w, z + w));
        }
        let mut groups = Vec::new();
        for (i, st) in main.iter().enumerate() {
            furnish(st, i, n_seg, &nodes, &openings[i], &mut rng, &mut groups);
        }
        for st in &strips[n_seg..] {
            furnish(st, 1, 3, &[], &[], &mut rng, &mut groups);
        }
        let centreline = Centreline::new(&nodes, 9.0, 1.0);
        let lane = widths[0].1 / 2.0;
        let movers = (0..movers)
            .map(|_| {
                let oncoming = rng.chance(0.7);
                Mover {
                    s0: rng.range(0.0, centreline.length()),
                    speed: if oncoming { rng.range(0.6, 1.8) } else { rng.range(2.3, 2.8) },
                    lateral: if oncoming { -lane } else { lane },
                    oncoming,
                    tag: rng.next_u64() as u32,
                }
            })
            .collect::<Vec<_>>();
        // Same-direction movers start ahead of the camera so it never catches them.
        let movers = movers
            .into_iter()
            .map(|mut m| {
                if !m.oncoming {
                    m.s0 = m.s0.max(30.0);
                }
                m
            })
            .collect();
        let az = rng.range(0.0, std::f64::consts::TAU);
        let el = rng.range(28f64, 55.0).to_radians();
        let sun = Vector3::new(az.sin() * el.cos(), el.sin(), az.cos() * el.cos());
        UrbanScene { strips, groups, movers, centreline, sun, seed, tex_seed }
    }

    /// The route's centreline, map frame.
    pub fn centreline(&self) -> &Centreline {
        &self.centreline
    }

    /// How the camera moves: 1–2 m/frame in the right-hand lane.
    pub fn motion(&self, abrupt: bool) -> MotionSpec {
        MotionSpec {
            speed: (1.0, 2.0),
            turn_slowdown: 0.5,
            lateral: self.strips[0].rw / 2.0,
            height: CAMERA_HEIGHT,
            wobble: (0.006, 0.006, 0.004, 0.01),
            abrupt,
            start_s: 8.0,
        }
    }

    /// First surface of the street geometry along the ray (facades below roof lines,
    /// the ground), ignoring solids.
    fn cast<'a>(&self, strips: &[&'a Strip], o: &Vector3<f64>, d: &Vector3<f64>) -> Option<(f64, UrbanHit<'a>)> {
        let mut spans: [(Span, usize); 32] = [(Span::EMPTY, 0); 32];
        let mut n = 0;
        for (k, st) in strips.iter().enumerate() {
            if n == spans.len() {
                break;
            }
            let oc = o - st.bound_centre;
            let (a, b) = (d.dot(d), oc.dot(d));
            let c = oc.dot(&oc) - st.bound_radius * st.bound_radius;
            if c > 0.0 && (b > 0.0 || b * b < a * c) {
                continue;
            }
            let s = st.span_local(&st.frame.to_local(o), &st.frame.dir_to_local(d));
            if !s.is_empty() && s.t1 > 1e-9 {
                spans[n] = (s, k);
                n += 1;
            }
        }
        let spans = &spans[..n];
        // Start inside the street containing the origin, if any.
        let mut end = 0.0;
        let mut exit: Option<(usize, u8)> = None;
        for (s, k) in spans {
            if s.t0 <= 0.0 && s.t1 > end {
                end = s.t1;
                exit = Some((*k, s.f1));
            }
        }
        loop {
            if let Some((k, f)) = exit {
                loop {
                    let mut grown = false;
                    for (s, kk) in spans {
                        if s.t0 <= end && s.t1 > end + 1e-9 {
                            end = s.t1;
                            exit = Some((*kk, s.f1));
                            grown = true;
                        }
                    }
                    if !grown {
                        break;
                    }
                }
                let (k2, f2) = exit.unwrap_or((k, f));
                if f2 == GROUND {
                    return Some((end, UrbanHit::Ground));
                }
                if !end.is_finite() {
                    return None;
                }
                let st = strips[k2];
                let pl = st.frame.to_local(&(o + d * end));
                if pl.y < st.building(f2, &pl).0.height {
                    return Some((end, UrbanHit::Facade(st, f2)));
                }
            }
            // Over a roof: the next street the ray enters, if any.
            let next = spans.iter().filter(|(s, _)| s.t0 > end + 1e-9).min_by(|a, b| a.0.t0.total_cmp(&b.0.t0));
            let (s, k) = next?;
            let st = strips[*k];
            let pl = st.frame.to_local(&(o + d * s.t0));
            if s.f0 != GROUND && pl.y < st.building(s.f0, &pl).0.height {
                return Some((s.t0, UrbanHit::Facade(st, s.f0)));
            }
            end = s.t1;
            exit = Some((*k, s.f1));
        }
    }

    /// Whether anything blocks the ray to the sun from `p`.
    fn in_shadow(&self, view: &UrbanView<'_>, p: &Vector3<f64>) -> bool {
        let d = self.sun;
        if self.cast(&view.strips, p, &d).is_some() {
            return true;
        }
        let groups = view.casters.iter().copied().chain(view.movers.iter());
        for g in groups {
            if g.may_hit(p, &d, f64::INFINITY) && g.solids.iter().any(|s| s.hit(p, &d, 1e-4, f64::INFINITY).is_some()) {
                return true;
            }
        }
        false
    }
}

/// Sidewalks, parked cars, trees, lamp posts and crates along strip `st` (index `i`
/// of `n` route strips; `openings` are side-street mouths `(side, z0, z1)`).
fn furnish(
    st: &Strip,
    i: usize,
    n: usize,
    nodes: &[Vector3<f64>],
    openings: &[(usize, f64, f64)],
    rng: &mut RandomStream,
    groups: &mut Vec<Group>,
) {
    let axes = st.frame.axes;
    let (x, z) = (axes.column(0).into_owned(), axes.column(2).into_owned());
    let at = |lx: f64, ly: f64, lz: f64| st.frame.centre + x * lx + Vector3::y() * ly + z * lz;
    // Which side is the outside of the corner at each end (its sidewalk runs to the cap).
    let turn_sign = |node: usize| -> f64 {
        if node == 0 || node + 1 >= nodes.len() {
            return 0.0;
        }
        let a = nodes[node] - nodes[node - 1];
        let b = nodes[node + 1] - nodes[node];
        (a.z * b.x - a.x * b.z).signum() // +1: left turn
    };
    let (t0, t1) = if nodes.is_empty() { (0.0, 0.0) } else { (turn_sign(i), turn_sign(i + 1)) };
    for side in 0..2usize {
        let sgn = if side == 1 { 1.0 } else { -1.0 }; // +1: left (x > 0)
        let outer0 = i > 0 && t0 * sgn < 0.0;
        let outer1 = i + 1 < n && t1 * sgn < 0.0;
        let z_start = if i == 0 || outer0 { -st.ext0 } else { st.clear[0] };
        let z_end = if i + 1 == n || outer1 { st.len + st.ext1 } else { st.len - st.clear[1] };
        // Runs of sidewalk between side-street mouths on this side.
        let mut cuts: Vec<(f64, f64)> = openings.iter().filter(|o| o.0 == side).map(|o| (o.1, o.2)).collect();
        cuts.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut runs = Vec::new();
        let mut zs = z_start;
        for (c0, c1) in cuts {
            runs.push((zs, c0));
            zs = c1;
        }
        runs.push((zs, z_end));
        let sw = st.w - st.rw;
        for (r0, r1) in runs {
            if r1 - r0 < 1.0 {
                continue;
            }
            let c = at(sgn * (st.rw + sw / 2.0), 0.075, (r0 + r1) / 2.0);
            let slab = Solid::new(
                LocalFrame { centre: c, axes },
                Shape::Box(Vector3::new(sw / 2.0 + 0.02, 0.075, (r1 - r0) / 2.0)),
                SIDEWALK,
                rng.next_u64() as u32,
            );
            groups.push(Group::new(vec![slab]));
            // Parked cars along the curb, clear of the junctions.
            let (p0, p1) = (r0.max(st.clear[0] + 10.0), r1.min(st.len - st.clear[1] - 10.0));
            let mut zc = p0 + rng.range(1.0, 6.0);
            while zc < p1 - 3.0 {
                if rng.chance(0.55) {
                    let fwd = if rng.chance(0.8) { z } else { -z };
                    let base = at(sgn * (st.rw - 1.1), 0.0, zc + 2.2);
                    groups.push(Group::new(car(base, fwd, rng.next_u64() as u32)));
                }
                zc += rng.range(5.6, 8.0);
            }
            // Trees and lamp posts on the sidewalk.
            let tree_gap = rng.range(9.0, 16.0);
            let mut zt = r0 + rng.range(2.0, tree_gap);
            let trees = rng.chance(0.7);
            while zt < r1 - 2.0 {
                let tag = rng.next_u64() as u32;
                if trees && rng.chance(0.8) {
                    let lx = sgn * (st.rw + 1.2);
                    let h = rng.range(2.6, 3.6);
                    let cr = rng.range(1.4, 2.2);
                    let trunk = Solid::new(LocalFrame { centre: at(lx, h / 2.0, zt), axes }, Shape::Cylinder(0.14, h / 2.0), TRUNK, tag);
                    let crown = Solid::new(LocalFrame { centre: at(lx, h + cr * 0.8, zt), axes }, Shape::Sphere(cr), CROWN, tag);
                    groups.push(Group::new(vec![trunk, crown]));
                } else if rng.chance(0.5) {
                    let pole =
                        Solid::new(LocalFrame { centre: at(sgn * (st.rw + 0.45), 3.5, zt), axes }, Shape::Cylinder(0.08, 3.5), POLE, tag);
                    groups.push(Group::new(vec![pole]));
                } else if rng.chance(0.5) {
                    let h = Vector3::new(rng.range(0.4, 0.8), rng.range(0.4, 0.7), rng.range(0.5, 1.0));
                    let c = at(sgn * (st.w - h.x - 0.3), 0.15 + h.y, zt);
                    groups.push(Group::new(vec![Solid::new(LocalFrame { centre: c, axes }, Shape::Box(h), CRATE, tag)]));
                }
                zt += tree_gap * rng.range(0.8, 1.2);
            }
        }
    }
}

impl SceneModel for UrbanScene {
    type View<'a> = UrbanView<'a>;

    fn view<'a>(&'a self, frame: usize, cam: &Pose, k: &IndexIntrinsics) -> UrbanView<'a> {
        let c = cam.translation.vector;
        let strips = self.strips.iter().filter(|s| (s.bound_centre - c).norm() - s.bound_radius < RANGE).collect();
        let casters: Vec<&Group> = self.groups.iter().filter(|g| (g.centre - c).norm() - g.radius < RANGE).collect();
        // Frustum planes through the camera centre (inward normals), generous margins.
        let r = cam.rotation;
        let fwd = r * Vector3::z();
        let tx = 1.05 * (k.cx + 0.5).max(k.width as f64 - k.cx - 0.5) / k.fx;
        let ty = 1.05 * (k.cy + 0.5).max(k.height as f64 - k.cy - 0.5) / k.fy;
        let planes = [
            r * Vector3::new(1.0, 0.0, tx).normalize(),
            r * Vector3::new(-1.0, 0.0, tx).normalize(),
            r * Vector3::new(0.0, 1.0, ty).normalize(),
            r * Vector3::new(0.0, -1.0, ty).normalize(),
            fwd,
        ];
        let visible = casters.iter().copied().filter(|g| planes.iter().all(|n| n.dot(&(g.centre - c)) > -g.radius)).collect();
        let kf = frame as f64;
        let movers = self
            .movers
            .iter()
            .filter_map(|m| {
                let s = if m.oncoming { m.s0 - m.speed * kf } else { m.s0 + m.speed * kf };
                if s < 0.0 || s > self.centreline.length() {
                    return None;
                }
                let st = self.centreline.at(s);
                let base = Vector3::new(st.pos.x, 0.0, st.pos.z) - left(st.psi) * m.lateral;
                let fwd = if m.oncoming { -forward(st.psi) } else { forward(st.psi) };
                Some(Group::new(car(base, fwd, m.tag)))
            })
            .collect();
        UrbanView { strips, visible, casters, movers }
    }

    fn trace(&self, view: &UrbanView<'_>, o: &Vector3<f64>, d: &Vector3<f64>, pixel_angle: f64) -> RaySample {
        let dn = d.norm();
        let dhat = d / dn;
        let (mut t, mut hit) = match self.cast(&view.strips, o, d) {
            Some((t, h)) => (t, Some(h)),
            None => (f64::INFINITY, None),
        };
        for g in view.visible.iter().copied().chain(view.movers.iter()) {
            if !g.may_hit(o, d, t) {
                continue;
            }
            for s in &g.solids {
                if let Some(h) = s.hit(o, d, 1e-4, t) {
                    t = h.t;
                    hit = Some(UrbanHit::Solid(s, h));
                }
            }
        }
        let Some(hit) = hit else {
            return RaySample { depth: 0.0, radiance: mat::sky(self.tex_seed, &dhat, &self.sun) };
        };
        let p = o + d * t;
        let dist = t * dn;
        let (albedo, n) = mat::shade(self, &view.strips, &hit, &p, &dhat, dist * pixel_angle);
        let sun_cos = n.dot(&self.sun);
        let lit = sun_cos > 0.0 && !self.in_shadow(view, &(p + n * 1e-3));
        let sun = if lit { scale([1.0, 0.94, 0.84], 2.6 * sun_cos) } else { [0.0; 3] };
        let sky = scale([0.50, 0.58, 0.72], 0.55 * (0.65 + 0.35 * n.y) * mat::occlusion(&hit, &p));
        let radiance = mul(albedo, add(sun, sky));
        RaySample { depth: t, radiance }
    }

    fn sensor(&self, _frame: usize) -> Sensor {
        Sensor { exposure: 0.9, read_noise: 0.005, shot_noise: 0.006, seed: self.seed ^ 0x6e6f_6973_65 }
    }
}
