//! Materials of the `urban` scene: facades (plaster, brick, concrete panels) with
//! windows, sills, string courses, cornices and shop fronts; asphalt with lane
//! markings, zebra crossings, cracks and manholes; sidewalk tiles and curbs; cars,
//! trees, posts and bins; and the sky.
//!
//! Facade coordinates: `a` along the facade (metres, increasing to the right of a
//! viewer in the street, 0 at the building's left edge), `y` height above the ground
//! (metres). Road coordinates are the owning street's local frame (x left, z along).

use nalgebra::Vector3;

use super::noise::{fbm2, fbm3, octave_weight, ridged3, smoothstep};
use super::rng::{hash, unit, RandomStream};
use super::scene_urban::{UrbanHit, UrbanScene, CAR_BODY, CAR_CABIN, CRATE, CROWN, POLE, SIDEWALK, TRUNK, WHEEL};
use super::texture::{box_coverage, grid_coverage, mix, pulse_coverage, scale, srgb, vary, Rgb};
use super::urban_strip::{Strip, CAP0, CAP1, F_LEFT, F_RIGHT};

/// Wall finish of a building.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Wall {
    Plaster,
    Brick,
    Panels,
}

/// One building's facade parameters.
#[derive(Debug, Clone)]
pub(crate) struct Building {
    /// Extent along the street (strip-local z, metres).
    pub z0: f64,
    pub z1: f64,
    /// Roof line, metres above the ground.
    pub height: f64,
    wall: Rgb,
    trim: Rgb,
    kind: Wall,
    floor_h: f64,
    ground_h: f64,
    spacing: f64,
    win_w: f64,
    win_h: f64,
    sill: f64,
    shop_w: f64,
    shops: bool,
    seed: u64,
}

/// A seeded building covering `[z0, z1)` along its street.
pub(crate) fn building(rng: &mut RandomStream, z0: f64, z1: f64) -> Building {
    let walls = [
        srgb(206, 190, 160),
        srgb(180, 176, 168),
        srgb(200, 160, 120),
        srgb(220, 214, 200),
        srgb(150, 160, 170),
        srgb(190, 140, 110),
        srgb(170, 180, 150),
        srgb(120, 110, 105),
    ];
    let kind = match rng.below(10) {
        0..=4 => Wall::Plaster,
        5..=7 => Wall::Brick,
        _ => Wall::Panels,
    };
    let mut wall = walls[rng.below(walls.len() as u64) as usize];
    if kind == Wall::Brick {
        wall = mix(srgb(150, 72, 50), srgb(120, 90, 70), rng.uniform());
    }
    let floor_h = rng.range(2.9, 3.6);
    let floors = 2 + rng.below(7) as usize;
    Building {
        z0,
        z1,
        height: 4.2 + floor_h * floors as f64 + rng.range(0.3, 1.2),
        wall,
        trim: scale(wall, rng.range(0.65, 1.25)),
        kind,
        floor_h,
        ground_h: rng.range(3.8, 4.6),
        spacing: rng.range(2.3, 3.8),
        win_w: rng.range(0.9, 1.6),
        win_h: rng.range(1.3, 1.9),
        sill: rng.range(0.7, 1.0),
        shop_w: rng.range(3.5, 6.5),
        shops: rng.chance(0.7),
        seed: rng.next_u64(),
    }
}

/// Fake ambient occlusion: facades darken toward the ground.
pub(crate) fn occlusion(hit: &UrbanHit<'_>, p: &Vector3<f64>) -> f64 {
    match hit {
        UrbanHit::Facade(..) => 0.72 + 0.28 * smoothstep(0.0, 2.5, p.y),
        _ => 1.0,
    }
}

/// Sky radiance for a unit view direction: horizon haze to zenith blue, seeded
/// clouds, a glow around the sun.
pub(crate) fn sky(sd: u32, d: &Vector3<f64>, sun: &Vector3<f64>) -> Rgb {
    let el = d.y.max(0.0);
    let mut c = mix(srgb(206, 216, 228), srgb(110, 150, 205), smoothstep(0.0, 0.6, el));
    let k = 1.0 / (d.y.max(0.0) + 0.12);
    let cloud = fbm2(sd + 90, [d.x * k * 0.9, d.z * k * 0.9], 1.0, 7, 0.55, 0.002);
    let cover = smoothstep(-0.05, 0.35, cloud);
    c = mix(c, scale(srgb(238, 238, 240), 0.9 + 0.2 * cloud), cover * 0.85);
    let glow = d.dot(sun).max(0.0).powi(24);
    [c[0] + 0.5 * glow, c[1] + 0.45 * glow, c[2] + 0.35 * glow]
}

/// Albedo (linear light) and normal (world, unit, facing the camera) at a hit.
pub(crate) fn shade(
    scene: &UrbanScene,
    strips: &[&Strip],
    hit: &UrbanHit<'_>,
    p: &Vector3<f64>,
    dhat: &Vector3<f64>,
    fp0: f64,
) -> (Rgb, Vector3<f64>) {
    let sd = scene.tex_seed;
    let (albedo, n) = match hit {
        UrbanHit::Facade(st, face) => {
            let n_local = match *face {
                F_LEFT => -Vector3::x(),
                F_RIGHT => Vector3::x(),
                CAP0 => Vector3::z(),
                CAP1 => -Vector3::z(),
                _ => Vector3::y(),
            };
            let n = st.frame.dir_to_world(&n_local);
            let fp = fp0 / n.dot(dhat).abs().max(0.2);
            let pl = st.frame.to_local(p);
            let (b, a) = st.building(*face, &pl);
            (facade(b, sd, a, p, fp), n)
        }
        UrbanHit::Ground => {
            let n = Vector3::y();
            let fp = fp0 / dhat.y.abs().max(0.08);
            (road(strips, sd, p, fp), n)
        }
        UrbanHit::Solid(s, h) => {
            let n = s.frame.dir_to_world(&h.normal_local);
            let fp = fp0 / n.dot(dhat).abs().max(0.2);
            (solid(s.material, s.tag, sd, p, &h.local, &h.normal_local, fp), n)
        }
    };
    let n = if n.dot(dhat) > 0.0 { -n } else { n };
    (albedo, n)
}

fn arr(p: &Vector3<f64>) -> [f64; 3] {
    [p.x, p.y, p.z]
}

fn facade(b: &Building, sd: u32, a: f64, p: &Vector3<f64>, fp: f64) -> Rgb {
    let y = p.y;
    let q = arr(p);
    let bs = (b.seed & 0xffff) as u32;
    let width = b.z1 - b.z0;
    let mut c = vary(b.wall, fbm3(sd + 40 + bs, q, 0.12, 3, 0.5, fp), 0.22);
    match b.kind {
        Wall::Plaster => {
            c = vary(c, fbm3(sd + 41, q, 2.5, 7, 0.6, fp), 0.2);
        }
        Wall::Brick => {
            let row = (y / 0.075).floor();
            let off = if row as i64 % 2 == 0 { 0.0 } else { 0.12 };
            let brick = hash(&[b.seed, row as i64 as u64, ((a + off) / 0.24).floor() as i64 as u64]);
            let tint = (unit(brick) - 0.5) * octave_weight(0.24, fp);
            c = vary(c, tint, 0.5);
            let mortar = grid_coverage(a + off, y, 0.24, 0.075, 0.012, fp);
            c = mix(c, srgb(170, 165, 155), mortar * 0.8);
            c = vary(c, fbm3(sd + 42, q, 4.0, 5, 0.55, fp), 0.15);
        }
        Wall::Panels => {
            let cell = hash(&[b.seed, (a / 3.0).floor() as i64 as u64, (y / 1.5).floor() as i64 as u64]);
            c = vary(c, (unit(cell) - 0.5) * octave_weight(1.5, fp), 0.25);
            let seam = grid_coverage(a, y, 3.0, 1.5, 0.03, fp);
            c = scale(c, 1.0 - 0.5 * seam);
            c = vary(c, fbm3(sd + 43, q, 3.0, 5, 0.5, fp), 0.12);
        }
    }
    // Rain streaks.
    let streak = fbm2(sd + 44, [a * 2.5 + bs as f64, y * 0.12], 1.0, 4, 0.5, fp);
    c = scale(c, 1.0 - 0.18 * smoothstep(0.1, 0.5, streak));
    if y > b.height - 0.8 {
        // Cornice, with a shadow line below it.
        let band = box_coverage(y, b.height - 0.6, b.height, fp);
        c = mix(scale(c, 1.0 - 0.5 * box_coverage(y, b.height - 0.8, b.height - 0.6, fp)), b.trim, band);
        return c;
    }
    if y < b.ground_h {
        return ground_floor(b, c, a, y, p, sd, fp);
    }
    let yy = y - b.ground_h;
    let yf = yy.rem_euclid(b.floor_h);
    // String course at every floor line.
    c = mix(c, b.trim, box_coverage(yf, 0.0, 0.16, fp) * 0.8);
    let margin = 0.9;
    let cols = ((width - 2.0 * margin) / b.spacing).floor().max(1.0);
    let spacing = (width - 2.0 * margin) / cols;
    let col = ((a - margin) / spacing).floor();
    if col < 0.0 || col >= cols || yy > b.height - b.ground_h - 1.4 {
        return c;
    }
    let u = (a - margin) - (col + 0.5) * spacing;
    let (hw, s0, s1) = (b.win_w / 2.0, b.sill, b.sill + b.win_h);
    let frame_w = 0.08;
    let outer = box_coverage(u, -hw - frame_w, hw + frame_w, fp) * box_coverage(yf, s0 - frame_w, s1 + frame_w, fp);
    let glass = box_coverage(u, -hw, hw, fp) * box_coverage(yf, s0, s1, fp);
    let sill = box_coverage(u, -hw - 0.12, hw + 0.12, fp) * box_coverage(yf, s0 - 0.16, s0 - frame_w, fp);
    let floor_i = (yy / b.floor_h).floor();
    let wh = hash(&[b.seed, col as i64 as u64, floor_i as i64 as u64]);
    let curtain = unit(wh);
    // Glass: dark, with a lit or curtained interior for some windows; recess shadow at the top.
    let inside = if curtain < 0.3 {
        mix(srgb(40, 44, 52), srgb(200, 180, 150), 0.6 + 0.4 * unit(wh >> 7))
    } else {
        scale(srgb(34, 42, 56), 0.7 + 0.6 * unit(wh >> 13))
    };
    let t = ((yf - s0) / b.win_h).clamp(0.0, 1.0);
    let mut g = scale(inside, 0.6 + 0.5 * t);
    g = scale(g, 1.0 - 0.5 * box_coverage(yf, s1 - 0.18, s1, fp));
    let mullion = box_coverage(u, -0.03, 0.03, fp) * f64::from(b.win_w > 1.2);
    g = mix(g, srgb(220, 220, 215), mullion);
    c = mix(c, srgb(225, 225, 220), (outer - glass).max(0.0));
    c = mix(c, g, glass);
    mix(c, b.trim, sill)
}

fn ground_floor(b: &Building, wall: Rgb, a: f64, y: f64, p: &Vector3<f64>, sd: u32, fp: f64) -> Rgb {
    let mut c = scale(wall, 0.85);
    // Stone plinth.
    c = mix(c, vary(srgb(110, 106, 100), fbm3(sd + 45, arr(p), 3.0, 5, 0.55, fp), 0.3), box_coverage(y, 0.0, 0.45, fp));
    if !b.shops {
        return c;
    }
    let cell = (a / b.shop_w).floor();
    let u = a - cell * b.shop_w;
    let h = hash(&[b.seed, cell as i64 as u64, 99]);
    let signs = [srgb(170, 30, 30), srgb(30, 60, 140), srgb(30, 110, 60), srgb(200, 160, 30), srgb(40, 40, 40), srgb(230, 230, 225)];
    let sign_c = signs[(unit(h) * signs.len() as f64) as usize % signs.len()];
    let (g0, g1) = (0.5, b.ground_h - 1.25);
    let glass = box_coverage(u, 0.35, b.shop_w - 0.35, fp) * box_coverage(y, g0, g1, fp);
    let frame = box_coverage(u, 0.25, b.shop_w - 0.25, fp) * box_coverage(y, g0 - 0.1, g1 + 0.1, fp);
    let door = unit(h >> 9) < 0.4;
    let mut g = if unit(h >> 20) < 0.5 {
        scale(srgb(60, 56, 50), 0.8 + 0.5 * ((y - g0) / (g1 - g0)).clamp(0.0, 1.0))
    } else {
        // Shelves and goods behind the glass.
        let shelf = pulse_coverage(y, 0.45, 0.05, fp);
        let goods = vary(srgb(120, 100, 80), fbm2(sd + 46, [u * 3.0, y * 3.0 + cell], 1.0, 5, 0.6, fp), 0.8);
        mix(goods, srgb(30, 30, 30), shelf)
    };
    if door {
        let d = box_coverage(u, 0.6, 1.6, fp) * box_coverage(y, 0.0, g1, fp);
        g = mix(g, srgb(50, 40, 34), d);
    }
    c = mix(c, srgb(60, 60, 64), frame);
    c = mix(c, g, glass);
    // Sign band with "lettering".
    let band = box_coverage(u, 0.2, b.shop_w - 0.2, fp) * box_coverage(y, b.ground_h - 1.0, b.ground_h - 0.3, fp);
    let letters = pulse_coverage(a * 1.0 + unit(h >> 30), 0.32, 0.18, fp) * box_coverage(y, b.ground_h - 0.85, b.ground_h - 0.45, fp);
    let s = mix(sign_c, if sign_c[0] + sign_c[1] > 0.8 { srgb(30, 30, 30) } else { srgb(240, 240, 235) }, letters * 0.85);
    mix(c, s, band)
}

/// The street a ground point belongs to (the first whose core contains it).
fn owner<'a>(strips: &[&'a Strip], p: &Vector3<f64>) -> Option<(&'a Strip, Vector3<f64>)> {
    let mut fallback = None;
    for st in strips {
        let l = st.frame.to_local(p);
        if l.x.abs() <= st.w && l.z >= -st.ext0 && l.z <= st.len + st.ext1 {
            if l.z >= st.clear[0] && l.z <= st.len - st.clear[1] {
                return Some((st, l));
            }
            fallback.get_or_insert((*st, l));
        }
    }
    fallback
}

fn road(strips: &[&Strip], sd: u32, p: &Vector3<f64>, fp: f64) -> Rgb {
    let q = arr(p);
    let mut c = vary(srgb(78, 78, 80), fbm3(sd + 50, q, 0.25, 4, 0.5, fp), 0.3);
    c = vary(c, fbm3(sd + 51, q, 9.0, 6, 0.6, fp), 0.5);
    let patch = smoothstep(0.25, 0.3, fbm3(sd + 52, q, 0.08, 3, 0.5, fp));
    c = scale(c, 1.0 - 0.25 * patch);
    let crack = smoothstep(0.9, 0.98, ridged3(sd + 53, q, 0.35, 5, 0.55, fp));
    c = scale(c, 1.0 - 0.55 * crack);
    let Some((st, l)) = owner(strips, p) else {
        return c;
    };
    let (x, z) = (l.x, l.z);
    let lane = st.rw / 2.0;
    // Tyre-polished tracks.
    let tracks = box_coverage((x.abs() - lane).abs(), 0.5, 1.0, fp);
    c = scale(c, 1.0 - 0.12 * tracks);
    // Manholes every ~35 m.
    let cellz = (z / 35.0).floor();
    let mh = hash(&[sd as u64, cellz as i64 as u64, 5]);
    let (mz, mx) = (cellz * 35.0 + 5.0 + 25.0 * unit(mh), (unit(mh >> 17) - 0.5) * st.rw);
    let r = ((z - mz).powi(2) + (x - mx).powi(2)).sqrt();
    let lid = box_coverage(r, 0.0, 0.36, fp);
    if lid > 0.0 {
        let grid = grid_coverage(x - mx + 5.0, z - mz + 5.0, 0.08, 0.08, 0.02, fp);
        c = mix(c, scale(srgb(70, 64, 60), 1.0 - 0.5 * grid), lid);
    }
    let (z_lo, z_hi) = (st.clear[0], st.len - st.clear[1]);
    if z < z_lo || z > z_hi || x.abs() > st.rw {
        return c;
    }
    let paint = vary(srgb(225, 225, 218), fbm3(sd + 54, q, 3.0, 4, 0.5, fp), 0.25);
    let in_run = box_coverage(z, z_lo + 6.0, z_hi - 6.0, fp);
    let centre = box_coverage(x, -0.07, 0.07, fp) * pulse_coverage(z, 9.0, 3.0, fp) * in_run;
    let edge = box_coverage(x.abs(), st.rw - 0.45, st.rw - 0.3, fp) * box_coverage(z, z_lo + 1.0, z_hi - 1.0, fp);
    let mut m = (centre + edge).min(1.0);
    for (end, zc, dir) in [(0, z_lo, 1.0), (1, z_hi, -1.0)] {
        if st.junction[end] {
            let zz = (z - zc) * dir;
            let zebra =
                pulse_coverage(x + 50.25, 1.0, 0.5, fp) * box_coverage(zz, 1.5, 4.5, fp) * box_coverage(x.abs(), 0.0, st.rw - 0.5, fp);
            let stop = box_coverage(zz, 5.2, 5.6, fp) * box_coverage(x * dir, -st.rw + 0.3, 0.0, fp);
            m = (m + zebra + stop).min(1.0);
        }
    }
    mix(c, paint, m * 0.92)
}

fn solid(material: u16, tag: u32, sd: u32, p: &Vector3<f64>, l: &Vector3<f64>, nl: &Vector3<f64>, fp: f64) -> Rgb {
    let q = arr(p);
    let r = unit(hash(&[tag as u64, 3]));
    match material {
        SIDEWALK => {
            if nl.y > 0.5 {
                let cell = hash(&[tag as u64, (l.x / 0.5).floor() as i64 as u64, (l.z / 0.5).floor() as i64 as u64]);
                let mut c = vary(srgb(160, 156, 150), (unit(cell) - 0.5) * octave_weight(0.5, fp), 0.3);
                c = vary(c, fbm3(sd + 60, q, 2.0, 7, 0.6, fp), 0.3);
                let joints = grid_coverage(l.x + 7.0, l.z + 7.0, 0.5, 0.5, 0.015, fp);
                scale(c, 1.0 - 0.45 * joints)
            } else {
                vary(srgb(186, 182, 174), fbm3(sd + 61, q, 6.0, 5, 0.6, fp), 0.25)
            }
        }
        CAR_BODY => {
            let paints = [
                srgb(230, 230, 230),
                srgb(160, 162, 166),
                srgb(30, 30, 34),
                srgb(150, 24, 24),
                srgb(30, 60, 130),
                srgb(80, 84, 90),
                srgb(200, 170, 60),
                srgb(40, 90, 60),
            ];
            let mut c = paints[(r * paints.len() as f64) as usize % paints.len()];
            c = vary(c, fbm3(sd + 62, q, 1.5, 4, 0.5, fp), 0.12);
            let rocker = box_coverage(l.y, -0.4, -0.2, fp);
            c = mix(c, srgb(28, 28, 30), rocker);
            if nl.z.abs() > 0.5 {
                let lamp = box_coverage(l.x.abs(), 0.5, 0.82, fp) * box_coverage(l.y, 0.02, 0.2, fp);
                let lc = if nl.z > 0.0 { srgb(235, 235, 220) } else { srgb(170, 20, 20) };
                let plate = box_coverage(l.x, -0.26, 0.26, fp) * box_coverage(l.y, -0.16, 0.0, fp);
                c = mix(mix(c, lc, lamp), srgb(230, 230, 225), plate);
            } else if nl.x.abs() > 0.5 {
                let seams = box_coverage(l.z, 0.28, 0.31, fp) + box_coverage(l.z, -0.95, -0.92, fp);
                c = scale(c, 1.0 - 0.6 * seams.min(1.0));
                let handle = box_coverage(l.y, 0.18, 0.22, fp) * (box_coverage(l.z, 0.0, 0.18, fp) + box_coverage(l.z, -1.25, -1.07, fp));
                c = mix(c, srgb(40, 40, 40), handle);
            }
            c
        }
        CAR_CABIN => {
            let glass = srgb(24, 30, 38);
            if nl.y > 0.5 {
                return scale(srgb(60, 60, 64), 1.0 + 0.2 * r);
            }
            let pillar = if nl.x.abs() > 0.5 {
                box_coverage(l.z, -0.08, 0.08, fp) + box_coverage(l.z.abs(), 1.0, 1.2, fp)
            } else {
                box_coverage(l.x.abs(), 0.66, 0.8, fp)
            };
            let g = vary(glass, fbm3(sd + 63, q, 1.0, 3, 0.5, fp), 0.3);
            mix(scale(g, 0.8 + 0.5 * (l.y + 0.26) / 0.52), srgb(36, 36, 38), pillar.min(1.0))
        }
        WHEEL => {
            let rad = (l.x * l.x + l.z * l.z).sqrt();
            let hub = if nl.y.abs() > 0.5 { box_coverage(rad, 0.0, 0.2, fp) } else { 0.0 };
            mix(srgb(22, 22, 24), srgb(150, 150, 155), hub)
        }
        TRUNK => {
            let bark = fbm3(sd + 64, [p.x * 6.0, p.y * 0.8, p.z * 6.0], 2.0, 5, 0.6, fp);
            vary(srgb(80, 62, 46), bark, 0.5)
        }
        CROWN => {
            let leaf = mix(srgb(60, 96, 40), srgb(90, 120, 50), r);
            let c = vary(leaf, fbm3(sd + 65, q, 2.0, 8, 0.65, fp), 0.7);
            let clump = ridged3(sd + 66, q, 1.2, 4, 0.5, fp);
            scale(c, 0.5 + 0.7 * clump)
        }
        POLE => vary(srgb(90, 96, 100), fbm3(sd + 67, q, 3.0, 4, 0.5, fp), 0.2),
        CRATE => {
            let colours = [srgb(40, 90, 60), srgb(50, 60, 110), srgb(100, 100, 96)];
            let c = colours[(r * 3.0) as usize % 3];
            let ribs = pulse_coverage(l.x + l.z + 10.0, 0.25, 0.04, fp);
            scale(vary(c, fbm3(sd + 68, q, 2.0, 5, 0.55, fp), 0.3), 1.0 - 0.4 * ribs)
        }
        _ => [0.3; 3],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sky_is_bright_and_bluer_up() {
        let sun = Vector3::new(0.0, 0.7, 0.7).normalize();
        let h = sky(1, &Vector3::new(1.0, 0.0, 0.0), &sun);
        let z = sky(1, &Vector3::new(0.0, 1.0, 0.0), &sun);
        assert!(h.iter().all(|&c| c > 0.2));
        assert!(z[2] > z[0] * 0.9);
    }

    #[test]
    fn buildings_are_tall_enough() {
        let mut rng = RandomStream::new(4);
        for _ in 0..50 {
            let b = building(&mut rng, 0.0, 12.0);
            assert!(b.height > 10.0 && b.height < 40.0);
        }
    }
}
