//! Analytic ray intersections for the synthetic scenes: slabs, boxes, cylinders and
//! spheres, as parametric spans `t ∈ [t0, t1]` along a ray `o + t·d`.
//!
//! Rays need not be normalised: the renderer uses `d` with a camera-frame z of 1, so
//! `t` is directly the depth along the optical axis (metres). All coordinates are
//! metres in the scene's map frame (y up) unless a function says "local".

use nalgebra::{Matrix3, Vector3};

/// Face id meaning "no face" (the span is unbounded on that side).
pub const NO_FACE: u8 = u8::MAX;

/// Where a ray is inside a convex region: `t ∈ [t0, t1]`, entering through face `f0`
/// and leaving through face `f1`. Empty when `t0 >= t1`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Span {
    /// Entry parameter (may be −∞).
    pub t0: f64,
    /// Exit parameter (may be +∞).
    pub t1: f64,
    /// Face the ray enters through.
    pub f0: u8,
    /// Face the ray leaves through.
    pub f1: u8,
}

impl Span {
    /// The whole line.
    pub const ALL: Span = Span { t0: f64::NEG_INFINITY, t1: f64::INFINITY, f0: NO_FACE, f1: NO_FACE };

    /// The empty span.
    pub const EMPTY: Span = Span { t0: f64::INFINITY, t1: f64::NEG_INFINITY, f0: NO_FACE, f1: NO_FACE };

    /// True when the span holds no point.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.t0 >= self.t1
    }

    /// Intersection with another span (faces follow the bound that wins).
    #[inline]
    pub fn and(self, o: Span) -> Span {
        let (t0, f0) = if o.t0 > self.t0 { (o.t0, o.f0) } else { (self.t0, self.f0) };
        let (t1, f1) = if o.t1 < self.t1 { (o.t1, o.f1) } else { (self.t1, self.f1) };
        Span { t0, t1, f0, f1 }
    }
}

/// The span where `lo < o + t·d < hi` for scalar origin `o` and direction `d`; the ray
/// enters through `face_lo` or `face_hi` depending on its direction.
#[inline]
pub fn slab(o: f64, d: f64, lo: f64, hi: f64, face_lo: u8, face_hi: u8) -> Span {
    if d.abs() < 1e-300 {
        return if o > lo && o < hi { Span::ALL } else { Span::EMPTY };
    }
    let inv = 1.0 / d;
    let ta = (lo - o) * inv;
    let tb = (hi - o) * inv;
    if d > 0.0 {
        Span { t0: ta, t1: tb, f0: face_lo, f1: face_hi }
    } else {
        Span { t0: tb, t1: ta, f0: face_hi, f1: face_lo }
    }
}

/// Solves `a t² + 2 b t + c = 0` for the span between its roots (`None` without real
/// roots). Numerically stable form.
#[inline]
fn quadratic_span(a: f64, b: f64, c: f64) -> Option<(f64, f64)> {
    if a.abs() < 1e-300 {
        return None;
    }
    let disc = b * b - a * c;
    if disc < 0.0 {
        return None;
    }
    let q = -(b + b.signum() * disc.sqrt());
    if q == 0.0 {
        return Some((0.0, 0.0));
    }
    let (r0, r1) = (q / a, c / q);
    Some(if r0 < r1 { (r0, r1) } else { (r1, r0) })
}

/// Span inside the infinite cylinder of radius `r` around the local y axis (ray given
/// in local coordinates), faces `face` on both sides.
#[inline]
pub fn cylinder_y(o: &Vector3<f64>, d: &Vector3<f64>, r: f64, face: u8) -> Span {
    let a = d.x * d.x + d.z * d.z;
    let c = o.x * o.x + o.z * o.z - r * r;
    if a < 1e-300 {
        return if c < 0.0 { Span::ALL } else { Span::EMPTY };
    }
    let b = o.x * d.x + o.z * d.z;
    match quadratic_span(a, b, c) {
        Some((t0, t1)) => Span { t0, t1, f0: face, f1: face },
        None => Span::EMPTY,
    }
}

/// Span inside the infinite cylinder of radius `r` around the local z axis.
#[inline]
pub fn cylinder_z(o: &Vector3<f64>, d: &Vector3<f64>, r: f64, face: u8) -> Span {
    cylinder_y(&Vector3::new(o.x, o.z, o.y), &Vector3::new(d.x, d.z, d.y), r, face)
}

/// Span inside the sphere of radius `r` at the local origin.
#[inline]
pub fn sphere(o: &Vector3<f64>, d: &Vector3<f64>, r: f64, face: u8) -> Span {
    match quadratic_span(d.dot(d), o.dot(d), o.dot(o) - r * r) {
        Some((t0, t1)) => Span { t0, t1, f0: face, f1: face },
        None => Span::EMPTY,
    }
}

/// A rigid local frame: `p_world = centre + axes · p_local` (columns of `axes` are the
/// local x, y, z axes in world coordinates, orthonormal).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalFrame {
    /// Origin of the local frame, world coordinates (metres).
    pub centre: Vector3<f64>,
    /// Local axes as columns, world coordinates.
    pub axes: Matrix3<f64>,
}

impl LocalFrame {
    /// A frame whose local z is `forward` (horizontal or not), y is as close to world
    /// up as possible, x completes a right-handed basis.
    pub fn looking(centre: Vector3<f64>, forward: Vector3<f64>) -> LocalFrame {
        let z = forward.normalize();
        let up = Vector3::y();
        let x = up.cross(&z);
        let x = if x.norm() < 1e-9 { Vector3::x() } else { x.normalize() };
        let y = z.cross(&x);
        LocalFrame { centre, axes: Matrix3::from_columns(&[x, y, z]) }
    }

    /// World point to local coordinates.
    #[inline]
    pub fn to_local(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.axes.tr_mul(&(p - self.centre))
    }

    /// World direction to local coordinates.
    #[inline]
    pub fn dir_to_local(&self, d: &Vector3<f64>) -> Vector3<f64> {
        self.axes.tr_mul(d)
    }

    /// Local direction to world coordinates.
    #[inline]
    pub fn dir_to_world(&self, d: &Vector3<f64>) -> Vector3<f64> {
        self.axes * d
    }
}

/// Shape of a [`Solid`] in its local frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    /// Box with the given half extents along local x, y, z (metres).
    Box(Vector3<f64>),
    /// Cylinder around local y: radius, half length (metres).
    Cylinder(f64, f64),
    /// Sphere of the given radius (metres).
    Sphere(f64),
}

/// A ray's first entry into a solid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolidHit {
    /// Ray parameter of the hit.
    pub t: f64,
    /// Outward normal at the hit, local coordinates (unit).
    pub normal_local: Vector3<f64>,
    /// Hit point, local coordinates (metres).
    pub local: Vector3<f64>,
}

/// A solid obstacle (car body, pipe, tree crown...) hit from outside.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Solid {
    /// Placement.
    pub frame: LocalFrame,
    /// Geometry.
    pub shape: Shape,
    /// Radius of a bounding sphere around `frame.centre` (metres).
    pub bound: f64,
    /// Scene-specific material id.
    pub material: u16,
    /// Scene-specific instance id (colour variation).
    pub tag: u32,
}

impl Solid {
    /// A solid, with its bounding radius computed from the shape.
    pub fn new(frame: LocalFrame, shape: Shape, material: u16, tag: u32) -> Solid {
        let bound = match shape {
            Shape::Box(h) => h.norm(),
            Shape::Cylinder(r, h) => (r * r + h * h).sqrt(),
            Shape::Sphere(r) => r,
        };
        Solid { frame, shape, bound, material, tag }
    }

    /// The first entry of ray `o + t·d` (world) with `t_min < t < t_max`.
    #[inline]
    pub fn hit(&self, o: &Vector3<f64>, d: &Vector3<f64>, t_min: f64, t_max: f64) -> Option<SolidHit> {
        // Bounding-sphere rejection first: most rays miss most solids.
        let oc = o - self.frame.centre;
        let a = d.dot(d);
        let b = oc.dot(d);
        let c = oc.dot(&oc) - self.bound * self.bound;
        let disc = b * b - a * c;
        if disc < 0.0 {
            return None;
        }
        let sq = disc.sqrt();
        if (-b - sq) / a > t_max || (-b + sq) / a < t_min {
            return None;
        }
        let ol = self.frame.axes.tr_mul(&oc);
        let dl = self.frame.dir_to_local(d);
        let span = match self.shape {
            Shape::Box(h) => {
                slab(ol.x, dl.x, -h.x, h.x, 0, 1).and(slab(ol.y, dl.y, -h.y, h.y, 2, 3)).and(slab(ol.z, dl.z, -h.z, h.z, 4, 5))
            }
            Shape::Cylinder(r, h) => cylinder_y(&ol, &dl, r, 6).and(slab(ol.y, dl.y, -h, h, 2, 3)),
            Shape::Sphere(r) => sphere(&ol, &dl, r, 7),
        };
        if span.is_empty() || span.t0 <= t_min || span.t0 >= t_max {
            return None;
        }
        let local = ol + dl * span.t0;
        let normal_local = match span.f0 {
            0 => -Vector3::x(),
            1 => Vector3::x(),
            2 => -Vector3::y(),
            3 => Vector3::y(),
            4 => -Vector3::z(),
            5 => Vector3::z(),
            6 => Vector3::new(local.x, 0.0, local.z).normalize(),
            _ => local.normalize(),
        };
        Some(SolidHit { t: span.t0, normal_local, local })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_cylinder_sphere_hits() {
        let f = LocalFrame::looking(Vector3::new(0.0, 0.0, 10.0), Vector3::z());
        let o = Vector3::zeros();
        let d = Vector3::new(0.0, 0.0, 1.0);
        let b = Solid::new(f, Shape::Box(Vector3::new(1.0, 1.0, 2.0)), 0, 0);
        let h = b.hit(&o, &d, 0.0, 100.0).unwrap();
        assert!((h.t - 8.0).abs() < 1e-12);
        assert_eq!(h.normal_local, -Vector3::z());
        let c = Solid::new(f, Shape::Cylinder(0.5, 3.0), 0, 0);
        assert!((c.hit(&o, &d, 0.0, 100.0).unwrap().t - 9.5).abs() < 1e-12);
        let s = Solid::new(f, Shape::Sphere(2.0), 0, 0);
        assert!((s.hit(&o, &d, 0.0, 100.0).unwrap().t - 8.0).abs() < 1e-12);
        assert!(s.hit(&o, &d, 0.0, 7.0).is_none());
        assert!(s.hit(&o, &Vector3::new(1.0, 0.0, 0.0), 0.0, 100.0).is_none());
    }

    #[test]
    fn inside_cylinder_span_is_exit_distance() {
        let o = Vector3::new(0.5, 0.0, 0.0);
        let d = Vector3::new(1.0, 0.0, 0.0);
        let s = cylinder_y(&o, &d, 2.0, 9);
        assert!((s.t1 - 1.5).abs() < 1e-12 && (s.t0 + 2.5).abs() < 1e-12);
        let sl = slab(0.0, -2.0, -1.0, 4.0, 1, 2);
        assert_eq!((sl.t0, sl.f0, sl.t1, sl.f1), (-2.0, 2, 0.5, 1));
    }
}
