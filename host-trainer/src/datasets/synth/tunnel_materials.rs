//! Materials of the `tunnel` scene: rock, shotcrete and wet rock walls with steel
//! arches, rock-bolt plates and sagging cable bundles; gravel floors with ruts,
//! puddles and rails; painted pipes, wooden crates, steel drums; and the head lamp's
//! beam profile.
//!
//! Everything is a function of the world position (metres) and the pixel footprint
//! (metres), so a wall point looks the same from every frame (only the lamp moves).
//! Relief is bump-mapped: normals tilt with the gradient of a noise height field
//! (amplitude in metres), which the head lamp turns into strong local shading.

use nalgebra::Vector3;

use super::geom::{Solid, SolidHit};
use super::noise::{fbm3, gradient3, octave_weight, ridged3, smoothstep};
use super::rng::{hash, unit, RandomStream};
use super::scene_tunnel::{Finish, Segment, TunnelScene, CAP0, CAP1, CRATE, DRUM, FLOOR, PIPE, WALL};
use super::texture::{box_coverage, mix, pulse_coverage, scale, srgb, vary, Rgb};

/// What a ray hit.
#[derive(Debug)]
pub(crate) enum Surface<'a> {
    /// A face (`WALL`, `FLOOR`, `CAP0`, `CAP1`) of a drift segment.
    Segment(&'a Segment, u8),
    /// A solid (pipe, crate, drum).
    Solid(&'a Solid, SolidHit),
}

/// Rock colours (base, secondary, strata), linear light, seeded.
pub(crate) fn rock_palette(rng: &mut RandomStream) -> [Rgb; 3] {
    let sets: [[Rgb; 3]; 5] = [
        [srgb(118, 112, 104), srgb(84, 80, 76), srgb(150, 140, 122)], // granite
        [srgb(132, 104, 78), srgb(96, 72, 52), srgb(164, 130, 92)],   // sandstone
        [srgb(120, 98, 60), srgb(88, 70, 46), srgb(150, 122, 70)],    // ochre
        [srgb(82, 84, 88), srgb(56, 58, 62), srgb(112, 114, 112)],    // schist
        [srgb(124, 86, 70), srgb(90, 62, 52), srgb(150, 110, 90)],    // red
    ];
    let s = sets[rng.below(sets.len() as u64) as usize];
    let k = rng.range(0.85, 1.15);
    [scale(s[0], k), scale(s[1], k), scale(s[2], k)]
}

/// Relative lamp intensity at angle `acos(cos_a)` off the lamp axis: a bright core
/// (≈ 25° wide) and a dimmer spill out to ≈ 75°.
pub(crate) fn lamp_profile(cos_a: f64) -> f64 {
    let a = cos_a.clamp(-1.0, 1.0).acos();
    0.7 * (-(a / 0.5) * (a / 0.5)).exp() + 0.3 * (1.0 - smoothstep(0.8, 1.4, a))
}

/// Tilts `n` by the gradient of the height field `h(p)` (metres), estimated with
/// forward differences of step `eps`.
fn bump(n: Vector3<f64>, p: &Vector3<f64>, eps: f64, h: impl Fn(&Vector3<f64>) -> f64) -> Vector3<f64> {
    let h0 = h(p);
    let g = Vector3::new(
        h(&(p + Vector3::new(eps, 0.0, 0.0))) - h0,
        h(&(p + Vector3::new(0.0, eps, 0.0))) - h0,
        h(&(p + Vector3::new(0.0, 0.0, eps))) - h0,
    ) / eps;
    let tangential = g - n * g.dot(&n);
    (n - tangential).normalize()
}

/// Albedo (linear light) and shading normal (world, unit, facing the camera) at `p`.
/// `fp0` is the pixel footprint at normal incidence, metres.
pub(crate) fn shade(scene: &TunnelScene, surf: &Surface<'_>, p: &Vector3<f64>, dhat: &Vector3<f64>, fp0: f64) -> (Rgb, Vector3<f64>) {
    let sd = scene.tex_seed;
    let (albedo, n) = match surf {
        Surface::Segment(seg, face) => {
            let pl = seg.frame.to_local(p);
            let n_local = match *face {
                WALL => Vector3::new(-pl.x, -pl.y, 0.0).normalize(),
                FLOOR => Vector3::y(),
                CAP0 => Vector3::z(),
                CAP1 => -Vector3::z(),
                _ => -seg.frame.dir_to_local(dhat),
            };
            let n = seg.frame.dir_to_world(&n_local);
            let fp = fp0 / n.dot(dhat).abs().max(0.25);
            if *face == FLOOR {
                floor(seg, sd, p, &pl, n, fp)
            } else {
                wall(seg, sd, p, &pl, n, fp, *face == WALL)
            }
        }
        Surface::Solid(s, h) => {
            let n = s.frame.dir_to_world(&h.normal_local);
            let fp = fp0 / n.dot(dhat).abs().max(0.25);
            (solid(s, sd, p, h, fp), n)
        }
    };
    let n = if n.dot(dhat) > 0.0 { -n } else { n };
    (albedo, n)
}

fn arr(p: &Vector3<f64>) -> [f64; 3] {
    [p.x, p.y, p.z]
}

fn wall(seg: &Segment, sd: u32, p: &Vector3<f64>, pl: &Vector3<f64>, n: Vector3<f64>, fp: f64, curved: bool) -> (Rgb, Vector3<f64>) {
    let q = arr(p);
    let s_along = seg.s0 + pl.z;
    // Angle from the crown (0 at the top, ±π/2 at axis height), radians.
    let theta = pl.x.atan2(pl.y);
    let arc = theta * seg.radius;
    let pal = seg.palette;
    let (mut col, relief) = match seg.finish {
        Finish::Rock | Finish::DarkRock => {
            let zone = fbm3(sd, q, 0.12, 3, 0.5, fp);
            let mut c = mix(pal[0], pal[1], smoothstep(-0.35, 0.35, zone));
            let warp = fbm3(sd + 1, q, 0.25, 3, 0.5, fp);
            let strata = 0.5 + 0.5 * ((p.y * 1.9 + p.x * 0.35 + warp * 2.5) * std::f64::consts::TAU / 1.1).sin();
            c = mix(c, pal[2], 0.45 * strata * strata);
            c = vary(c, fbm3(sd + 2, q, 1.1, 9, 0.62, fp), 0.75);
            let crack = smoothstep(0.86, 0.97, ridged3(sd + 3, q, 0.45, 5, 0.55, fp));
            c = scale(c, 1.0 - 0.65 * crack);
            // Seepage streaks running down the walls.
            let streak = fbm3(sd + 4, [p.x * 3.0, p.y * 0.35, p.z * 3.0], 1.0, 4, 0.5, fp);
            c = scale(c, 1.0 - 0.3 * smoothstep(0.15, 0.5, streak));
            if seg.finish == Finish::DarkRock {
                c = scale(c, 0.38);
            }
            (c, 0.16)
        }
        Finish::Shotcrete => {
            let base = srgb(150, 146, 136);
            let mut c = vary(base, fbm3(sd + 5, q, 0.35, 4, 0.5, fp), 0.35);
            c = vary(c, fbm3(sd + 6, q, 6.0, 5, 0.6, fp), 0.45);
            let drip = fbm3(sd + 7, [p.x * 4.0, p.y * 0.5, p.z * 4.0], 1.0, 3, 0.5, fp);
            c = scale(c, 1.0 - 0.25 * smoothstep(0.2, 0.5, drip));
            // Rock-bolt plates on a 1.5 m grid.
            let bu = box_coverage((s_along.rem_euclid(1.5)) - 0.75, -0.08, 0.08, fp);
            let bv = box_coverage((arc + 40.0).rem_euclid(1.5) - 0.75, -0.08, 0.08, fp);
            c = mix(c, srgb(70, 62, 56), bu * bv);
            (c, 0.05)
        }
    };
    // Steel arches.
    if seg.supports > 0.0 && curved {
        let band = pulse_coverage(s_along, seg.supports, 0.22, fp);
        if band > 0.0 {
            let rust = fbm3(sd + 8, q, 3.0, 5, 0.55, fp);
            let steel = mix(srgb(150, 116, 40), srgb(96, 60, 36), smoothstep(-0.2, 0.4, rust));
            col = mix(col, steel, band);
        }
        // Contact shadow on the rock either side of each arch.
        let near = pulse_coverage(s_along + 0.07, seg.supports, 0.36, fp) - band;
        col = scale(col, 1.0 - 0.35 * near.max(0.0));
    }
    // Cable bundle sagging between hangers.
    if let (Some((side, th0)), true) = (seg.cables, curved) {
        if theta * side > 0.0 {
            let hang = 1.8;
            let f = (s_along / hang).rem_euclid(1.0);
            let a0 = th0 * seg.radius + 0.16 * 4.0 * f * (1.0 - f);
            let a = arc.abs();
            let colours = [srgb(22, 22, 22), srgb(170, 80, 20), srgb(30, 30, 34)];
            for (k, cc) in colours.iter().enumerate() {
                let ac = a0 + 0.06 * k as f64;
                let cov = box_coverage(a, ac - 0.016, ac + 0.016, fp);
                let shadow = box_coverage(a, ac + 0.016, ac + 0.06, fp);
                col = scale(col, 1.0 - 0.35 * shadow);
                col = mix(col, *cc, cov);
            }
            let hanger = pulse_coverage(s_along + 0.02, hang, 0.04, fp) * box_coverage(a, a0 - 0.08, a0 + 0.2, fp);
            col = mix(col, srgb(110, 110, 104), hanger);
        }
    }
    let eps = fp.max(0.015);
    let n = bump(n, p, eps, |x| {
        relief * fbm3(sd + 9, [x.x, x.y, x.z], 0.8, 5, 0.55, fp)
            + 0.25 * relief * gradient3(sd + 10, x.x * 7.0, x.y * 7.0, x.z * 7.0) * octave_weight(0.14, fp)
    });
    (col, n)
}

fn floor(seg: &Segment, sd: u32, p: &Vector3<f64>, pl: &Vector3<f64>, n: Vector3<f64>, fp: f64) -> (Rgb, Vector3<f64>) {
    let q = arr(p);
    let s_along = seg.s0 + pl.z;
    let mut c = vary(srgb(92, 84, 74), fbm3(sd + 20, q, 0.2, 3, 0.5, fp), 0.4);
    c = vary(c, fbm3(sd + 21, q, 4.0, 6, 0.6, fp), 0.55);
    let stones = smoothstep(0.25, 0.45, gradient3(sd + 22, p.x * 6.0, p.y * 6.0, p.z * 6.0)) * octave_weight(0.17, fp);
    c = mix(c, srgb(140, 136, 128), 0.6 * stones);
    // Wheel ruts, darker and smoother.
    let rut = box_coverage(pl.x.abs(), 0.65, 1.1, fp);
    c = scale(c, 1.0 - 0.35 * rut);
    let puddle = smoothstep(0.22, 0.32, fbm3(sd + 23, q, 0.15, 4, 0.5, fp));
    c = mix(c, srgb(26, 28, 30), 0.85 * puddle);
    if seg.rails {
        let sleeper = pulse_coverage(s_along, 0.7, 0.22, fp) * box_coverage(pl.x, -0.85, 0.85, fp);
        let wood = vary(srgb(70, 52, 38), fbm3(sd + 24, [p.x * 8.0, p.y, p.z * 0.6], 2.0, 3, 0.5, fp), 0.4);
        c = mix(c, wood, sleeper);
        let rail = box_coverage(pl.x, -0.57, -0.51, fp) + box_coverage(pl.x, 0.51, 0.57, fp);
        c = mix(c, srgb(150, 146, 140), rail.min(1.0));
    }
    let relief = 0.04 * (1.0 - puddle);
    let n = bump(n, p, fp.max(0.01), |x| relief * fbm3(sd + 25, [x.x, x.y, x.z], 2.5, 4, 0.55, fp));
    (c, n)
}

fn solid(s: &Solid, sd: u32, p: &Vector3<f64>, h: &SolidHit, fp: f64) -> Rgb {
    let q = arr(p);
    let r = unit(hash(&[s.tag as u64, 1]));
    match s.material {
        PIPE => {
            let colours = [srgb(196, 150, 30), srgb(120, 124, 128), srgb(40, 74, 140), srgb(34, 34, 36)];
            let base = colours[(r * colours.len() as f64) as usize % colours.len()];
            let mut c = vary(base, fbm3(sd + 30, q, 1.5, 6, 0.55, fp), 0.35);
            let flange = pulse_coverage(h.local.y + 100.0, 6.0, 0.12, fp);
            c = scale(c, 1.0 - 0.45 * flange);
            let dirt = smoothstep(0.1, 0.5, fbm3(sd + 31, q, 0.8, 4, 0.5, fp));
            mix(c, srgb(70, 60, 50), 0.5 * dirt)
        }
        CRATE => {
            let wood = mix(srgb(150, 110, 70), srgb(110, 80, 50), r);
            let lp = h.local;
            let grain = fbm3(sd + 32, [lp.x * 0.5 + r * 9.0, lp.y * 8.0, lp.z * 0.5], 3.0, 4, 0.5, fp);
            let c = vary(wood, grain, 0.35);
            let gaps = pulse_coverage(lp.y + 1.0, 0.16, 0.015, fp);
            scale(c, 1.0 - 0.6 * gaps)
        }
        DRUM => {
            let colours = [srgb(30, 60, 130), srgb(150, 36, 30), srgb(40, 100, 50)];
            let base = colours[(r * 3.0) as usize % 3];
            let ribs = pulse_coverage(h.local.y + 1.0, 0.29, 0.03, fp);
            let c = vary(base, fbm3(sd + 33, q, 2.0, 5, 0.55, fp), 0.3);
            scale(c, 1.0 - 0.4 * ribs)
        }
        _ => [0.2; 3],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lamp_profile_falls_off_with_angle() {
        assert!(lamp_profile(1.0) > 0.99);
        assert!(lamp_profile(0.5f64.to_radians().cos()) > lamp_profile(30f64.to_radians().cos()));
        assert!(lamp_profile(30f64.to_radians().cos()) > lamp_profile(60f64.to_radians().cos()));
        assert!(lamp_profile(-1.0) < 1e-6);
    }

    #[test]
    fn palettes_are_plausible() {
        let mut r = RandomStream::new(1);
        for _ in 0..10 {
            let p = rock_palette(&mut r);
            assert!(p.iter().flatten().all(|&c| c > 0.02 && c < 0.6));
        }
    }
}
