//! One street of the `urban` scene: a convex strip (map frame, y up, metres)
//! between two facade planes, above the ground plane, between two end caps,
//! and the buildings along its facades. The scene is in [`super::scene_urban`].

use nalgebra::Vector3;

use super::geom::{slab, LocalFrame, Span};
use super::rng::RandomStream;
use super::urban_materials::{self as mat, Building};

/// Face ids of a strip (`F_LEFT` is the facade at local x = +w).
pub(crate) const F_RIGHT: u8 = 20;
pub(crate) const F_LEFT: u8 = 21;
pub(crate) const GROUND: u8 = 22;
pub(crate) const CAP0: u8 = 23;
pub(crate) const CAP1: u8 = 24;

/// One street.
#[derive(Debug, Clone)]
pub(crate) struct Strip {
    /// Origin on the centreline at the start, x left, y up, z along.
    pub frame: LocalFrame,
    pub len: f64,
    pub ext0: f64,
    pub ext1: f64,
    /// Half width facade to facade, metres.
    pub w: f64,
    /// Half width of the carriageway (curb to curb), metres.
    pub rw: f64,
    /// Length at each end taken by the crossing street (no markings there), metres.
    pub clear: [f64; 2],
    /// Whether each end is a junction (zebra crossing) rather than a dead end.
    pub junction: [bool; 2],
    /// Buildings along the right (x = −w) and left (x = +w) facades, sorted by z.
    pub sides: [Vec<Building>; 2],
    /// Buildings across the start and end caps.
    pub caps: [Building; 2],
    /// Centre of a sphere holding the strip and its buildings (map frame).
    pub bound_centre: Vector3<f64>,
    /// Radius of that sphere, metres.
    pub bound_radius: f64,
}

impl Strip {
    /// Where ray `o + t·d` (strip-local frame) is inside the strip, and the
    /// faces it enters and leaves by.
    pub(crate) fn span_local(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Span {
        slab(o.x, d.x, -self.w, self.w, F_RIGHT, F_LEFT).and(slab(o.y, d.y, 0.0, f64::INFINITY, GROUND, GROUND)).and(slab(
            o.z,
            d.z,
            -self.ext0,
            self.len + self.ext1,
            CAP0,
            CAP1,
        ))
    }

    /// The building behind face `face` at local point `pl`, and its along-facade
    /// coordinate (metres).
    pub(crate) fn building(&self, face: u8, pl: &Vector3<f64>) -> (&Building, f64) {
        match face {
            CAP0 => (&self.caps[0], pl.x + self.w),
            CAP1 => (&self.caps[1], self.w - pl.x),
            _ => {
                let side = &self.sides[usize::from(face == F_LEFT)];
                let i = side.partition_point(|b| b.z1 <= pl.z).min(side.len() - 1);
                let b = &side[i];
                // Along-facade coordinate increasing to the viewer's right.
                let a = if face == F_LEFT { pl.z - b.z0 } else { b.z1 - pl.z };
                (b, a)
            }
        }
    }

    /// Whether map point `p` is between the facades and the end caps.
    pub(crate) fn contains(&self, p: &Vector3<f64>) -> bool {
        let l = self.frame.to_local(p);
        l.x.abs() < self.w && l.z > -self.ext0 && l.z < self.len + self.ext1
    }
}

/// A strip from centreline point `a` to `b` (map frame), half widths `w`
/// (facades) and `rw` (carriageway), extended by `ext0` / `ext1` past its
/// ends, with its buildings drawn from `rng`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn make_strip(
    rng: &mut RandomStream,
    a: Vector3<f64>,
    b: Vector3<f64>,
    w: f64,
    rw: f64,
    ext0: f64,
    ext1: f64,
    clear: [f64; 2],
    junction: [bool; 2],
) -> Strip {
    let len = (b - a).norm();
    let frame = LocalFrame::looking(a, b - a);
    let mut sides: [Vec<Building>; 2] = [Vec::new(), Vec::new()];
    for side in &mut sides {
        let mut z = -ext0 - rng.range(0.0, 10.0);
        while z < len + ext1 {
            let width = rng.range(8.0, 24.0);
            side.push(mat::building(rng, z, z + width));
            z += width;
        }
    }
    let caps = [mat::building(rng, -w, w), mat::building(rng, -w, w)];
    let mid = frame.centre + frame.axes.column(2) * ((len + ext1 - ext0) / 2.0);
    let half = (len + ext0 + ext1) / 2.0;
    Strip {
        frame,
        len,
        ext0,
        ext1,
        w,
        rw,
        clear,
        junction,
        sides,
        caps,
        bound_centre: mid + Vector3::y() * 20.0,
        bound_radius: (half * half + w * w + 60.0 * 60.0).sqrt(),
    }
}
