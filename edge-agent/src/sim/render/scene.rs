//! The ceiling prepared for per-pixel shading: planes, lamps, vents and tiles in f32, plus the
//! flicker integrals that turn radiance into exposure.

use crate::sim::scenario::{Lamp, Scenario};
use std::f64::consts::TAU;

/// A horizontal ceiling plane over a polygon.
struct Plane {
    height: f32,
    polygon: Vec<[f32; 2]>,
    /// Bounding box `[x0, y0, x1, y1]` for a cheap reject.
    bbox: [f32; 4],
}

/// A lamp rectangle in its own frame plus the per-exposure RGB it adds.
struct PreparedLamp {
    centre: [f32; 2],
    /// (cos, sin) of the yaw.
    axis: [f32; 2],
    half: [f32; 2],
    rgb: [f32; 3],
}

/// The ceiling ready for shading one exposure.
pub(super) struct Scene {
    planes: Vec<Plane>,
    default_height: f32,
    lamps: Vec<PreparedLamp>,
    vents: Vec<([f32; 4], f32)>,
    tile: f32,
    inv_tile: f32,
    half_line: f32,
    origin: [f32; 2],
    line_refl: f32,
    /// Reflectance of each tile in a repeating 64 × 64 block (hashed variation, precomputed).
    tiles: Box<[f32; TILE_BLOCK * TILE_BLOCK]>,
    /// Ambient exposure for this frame (DN at gain 1 for reflectance 1).
    ambient: f32,
}

/// ∫ (1 + m·cos(ωt + φ)) dt over [t0, t1] (s).
pub(super) fn flicker_integral(t0: f64, t1: f64, depth: f64, freq_hz: f64, phase: f64) -> f64 {
    let w = TAU * freq_hz;
    (t1 - t0) + depth / w * ((w * t1 + phase).sin() - (w * t0 + phase).sin())
}

impl Scene {
    /// Prepares the ceiling of `s`, sorted so the lowest plane is tested first.
    pub(super) fn new(s: &Scenario) -> Self {
        let mut planes: Vec<Plane> = s
            .ceiling
            .regions
            .iter()
            .map(|r| {
                let polygon: Vec<[f32; 2]> = r
                    .polygon()
                    .iter()
                    .map(|p| [p[0] as f32, p[1] as f32])
                    .collect();
                let mut bbox = [f32::MAX, f32::MAX, f32::MIN, f32::MIN];
                for p in &polygon {
                    bbox = [
                        bbox[0].min(p[0]),
                        bbox[1].min(p[1]),
                        bbox[2].max(p[0]),
                        bbox[3].max(p[1]),
                    ];
                }
                Plane {
                    height: r.height_m as f32,
                    polygon,
                    bbox,
                }
            })
            .collect();
        planes.sort_by(|a, b| a.height.total_cmp(&b.height));
        let t = &s.ceiling.texture;
        Self {
            planes,
            default_height: s.ceiling.default_height_m as f32,
            lamps: s.lamps.iter().map(prepare_lamp).collect(),
            vents: s
                .ceiling
                .vents
                .iter()
                .map(|v| (v.rect.map(|c| c as f32), v.reflectance as f32))
                .collect(),
            tile: t.tile_size_m as f32,
            inv_tile: 1.0 / t.tile_size_m as f32,
            half_line: 0.5 * t.line_width_m as f32,
            origin: t.origin_m.map(|c| c as f32),
            line_refl: t.line_reflectance as f32,
            tiles: (0..TILE_BLOCK * TILE_BLOCK)
                .map(|i| {
                    let h = hash2((i % TILE_BLOCK) as i32, (i / TILE_BLOCK) as i32);
                    (t.tile_reflectance * (1.0 + t.tile_variation * (2.0 * h as f64 - 1.0))) as f32
                })
                .collect::<Vec<f32>>()
                .try_into()
                .expect("TILE_BLOCK² tiles"),
            ambient: 0.0,
        }
    }

    /// Sets the lamp and ambient exposures for the window [t0, t1] (s).
    pub(super) fn set_exposure(&mut self, s: &Scenario, t0: f64, t1: f64) {
        let l = &s.lighting;
        let f = 2.0 * l.mains_hz;
        self.ambient = if l.lamps_on {
            (l.ambient_on_dn_per_s * flicker_integral(t0, t1, l.ambient_flicker_depth, f, 0.0))
                as f32
        } else {
            (l.ambient_off_dn_per_s * (t1 - t0)) as f32
        };
        let mid = 0.5 * (t0 + t1);
        for (i, (p, lamp)) in self.lamps.iter_mut().zip(&s.lamps).enumerate() {
            let e = if l.lamps_on && lamp.is_lit(i, s.seed, mid) {
                lamp.brightness_dn_per_s
                    * flicker_integral(t0, t1, lamp.flicker_depth, f, lamp.phase_rad)
            } else {
                0.0
            };
            p.rgb = lamp.colour.map(|c| (c * e) as f32);
        }
    }

    /// Height of the ceiling plane a ray from `c` along `d` (map frame, d.z > 0) hits, and the hit point.
    #[inline]
    pub(super) fn hit(&self, c: [f32; 3], d: [f32; 3]) -> [f32; 2] {
        let inv = 1.0 / d[2];
        if self.planes.is_empty() {
            let t = (self.default_height - c[2]) * inv;
            return [c[0] + t * d[0], c[1] + t * d[1]];
        }
        for p in &self.planes {
            let t = (p.height - c[2]) * inv;
            let q = [c[0] + t * d[0], c[1] + t * d[1]];
            if t > 0.0
                && q[0] >= p.bbox[0]
                && q[0] <= p.bbox[2]
                && q[1] >= p.bbox[1]
                && q[1] <= p.bbox[3]
                && inside(&p.polygon, q)
            {
                return q;
            }
        }
        let t = (self.default_height - c[2]) * inv;
        [c[0] + t * d[0], c[1] + t * d[1]]
    }

    /// Exposure (DN at gain 1, RGB) of the ceiling at map point `q`.
    #[inline]
    pub(super) fn shade(&self, q: [f32; 2]) -> [f32; 3] {
        for l in &self.lamps {
            if l.contains(q) {
                return l.rgb;
            }
        }
        let mut refl = self.texture(q);
        for (r, vr) in &self.vents {
            if q[0] >= r[0] && q[0] <= r[2] && q[1] >= r[1] && q[1] <= r[3] {
                refl = *vr;
            }
        }
        let e = refl * self.ambient;
        [e, e, e]
    }

    /// Reflectance of the tile grid at `q`: bars, and a per-tile hashed variation.
    #[inline]
    fn texture(&self, q: [f32; 2]) -> f32 {
        let u = (q[0] - self.origin[0]) * self.inv_tile;
        let v = (q[1] - self.origin[1]) * self.inv_tile;
        let (iu, iv) = (fast_floor(u), fast_floor(v));
        let (fu, fv) = ((u - iu) * self.tile, (v - iv) * self.tile);
        let near = |f: f32| f < self.half_line || self.tile - f < self.half_line;
        if near(fu) || near(fv) {
            return self.line_refl;
        }
        let i = (iu as i32 & (TILE_BLOCK as i32 - 1)) as usize;
        let j = (iv as i32 & (TILE_BLOCK as i32 - 1)) as usize;
        self.tiles[j * TILE_BLOCK + i]
    }
}

/// Map-space bounding box `[x0, y0, x1, y1]` (m) of the hit points of a run of pixels.
pub(super) type Bbox = [f32; 4];

/// What [`Scene::shade`] can return over a run of pixels whose hit points lie in one bounding box:
/// built by [`Scene::plan`] so that [`Scene::shade_planned`] gives exactly `shade`'s value for every
/// point of the box while testing only the features that cross it.
#[derive(Debug, Default)]
pub(super) struct Plan {
    /// Lamps that cover part of the box, in scene order.
    lamps: Vec<usize>,
    /// The RGB of a lamp covering the whole box (after `lamps`), if any.
    cover: Option<[f32; 3]>,
    /// Reflectance under the vents: `Some` when constant over the box (a tile interior or a covering
    /// vent), `None` when the tile grid must be evaluated per point.
    base: Option<f32>,
    /// Vents that cover part of the box, in scene order (after the last covering vent).
    vents: Vec<usize>,
}

impl Plan {
    /// Whether no lamp meets the box: [`Scene::shade_gray`] applies.
    pub(super) fn is_gray(&self) -> bool {
        self.lamps.is_empty() && self.cover.is_none()
    }

    /// Allocates the index lists for a scene's lamps and vents.
    pub(super) fn for_scene(scene: &Scene) -> Self {
        Self {
            lamps: Vec::with_capacity(scene.lamps.len()),
            vents: Vec::with_capacity(scene.vents.len()),
            ..Self::default()
        }
    }
}

impl Scene {
    /// Fills `plan` for the box `b`; returns the exposure (DN at gain 1, RGB) when it is the same for
    /// every point of the box.
    pub(super) fn plan(&self, b: Bbox, plan: &mut Plan) -> Option<[f32; 3]> {
        plan.lamps.clear();
        plan.vents.clear();
        plan.cover = None;
        for (i, l) in self.lamps.iter().enumerate() {
            match l.overlap(b) {
                Overlap::None => {}
                Overlap::Part => plan.lamps.push(i),
                Overlap::All => {
                    plan.cover = Some(l.rgb);
                    break;
                }
            }
        }
        if let (true, Some(rgb)) = (plan.lamps.is_empty(), plan.cover) {
            return Some(rgb);
        }
        plan.base = self.uniform_texture(b);
        for (i, (r, vr)) in self.vents.iter().enumerate() {
            if b[0] >= r[0] && b[2] <= r[2] && b[1] >= r[1] && b[3] <= r[3] {
                plan.vents.clear();
                plan.base = Some(*vr);
            } else if !(b[2] < r[0] || b[0] > r[2] || b[3] < r[1] || b[1] > r[3]) {
                plan.vents.push(i);
            }
        }
        match (plan.lamps.is_empty() && plan.vents.is_empty(), plan.base) {
            (true, Some(refl)) => {
                let e = refl * self.ambient;
                Some([e, e, e])
            }
            _ => None,
        }
    }

    /// [`Scene::shade`] at a point of the box `plan` was made for.
    #[inline]
    pub(super) fn shade_planned(&self, plan: &Plan, q: [f32; 2]) -> [f32; 3] {
        for &i in &plan.lamps {
            if self.lamps[i].contains(q) {
                return self.lamps[i].rgb;
            }
        }
        if let Some(rgb) = plan.cover {
            return rgb;
        }
        let mut refl = plan.base.unwrap_or_else(|| self.texture(q));
        for &i in &plan.vents {
            let (r, vr) = &self.vents[i];
            if q[0] >= r[0] && q[0] <= r[2] && q[1] >= r[1] && q[1] <= r[3] {
                refl = *vr;
            }
        }
        let e = refl * self.ambient;
        [e, e, e]
    }

    /// [`Scene::shade_planned`] (its equal R, G, B) at the points (`qx[j]`, `qy[j]`) of the box of a
    /// plan without lamps ([`Plan::is_gray`]), in lanes the compiler vectorises.
    #[inline]
    pub(super) fn shade_gray<const N: usize>(
        &self,
        plan: &Plan,
        qx: &[f32; N],
        qy: &[f32; N],
    ) -> [f32; N] {
        let mut refl = match plan.base {
            Some(r) => [r; N],
            None => self.texture_lanes(qx, qy),
        };
        for &i in &plan.vents {
            let (r, vr) = &self.vents[i];
            for j in 0..N {
                let inside = qx[j] >= r[0] && qx[j] <= r[2] && qy[j] >= r[1] && qy[j] <= r[3];
                refl[j] = if inside { *vr } else { refl[j] };
            }
        }
        refl.map(|r| r * self.ambient)
    }

    /// [`Scene::texture`] at each point, branch-free but for the tile lookup.
    #[inline]
    fn texture_lanes<const N: usize>(&self, qx: &[f32; N], qy: &[f32; N]) -> [f32; N] {
        let mut idx = [0usize; N];
        let mut bar = [false; N];
        let near = |f: f32| (f < self.half_line) | (self.tile - f < self.half_line);
        for j in 0..N {
            let u = (qx[j] - self.origin[0]) * self.inv_tile;
            let v = (qy[j] - self.origin[1]) * self.inv_tile;
            let (iu, iv) = (fast_floor(u), fast_floor(v));
            let (fu, fv) = ((u - iu) * self.tile, (v - iv) * self.tile);
            bar[j] = near(fu) | near(fv);
            let i = (iu as i32 & (TILE_BLOCK as i32 - 1)) as usize;
            let k = (iv as i32 & (TILE_BLOCK as i32 - 1)) as usize;
            idx[j] = k * TILE_BLOCK + i;
        }
        std::array::from_fn(|j| {
            if bar[j] {
                self.line_refl
            } else {
                self.tiles[idx[j]]
            }
        })
    }

    /// The tile grid's reflectance if it is the same at every point of `b` (one tile, no bar), else
    /// `None`. Exact: [`Scene::texture`]'s cell index and offsets are monotonic in the point.
    fn uniform_texture(&self, b: Bbox) -> Option<f32> {
        let axis = |lo: f32, hi: f32, o: f32| {
            let (u0, u1) = ((lo - o) * self.inv_tile, (hi - o) * self.inv_tile);
            let i = fast_floor(u0);
            let clear = fast_floor(u1) == i
                && (u0 - i) * self.tile >= self.half_line
                && self.tile - (u1 - i) * self.tile >= self.half_line;
            clear.then_some(i)
        };
        let iu = axis(b[0], b[2], self.origin[0])?;
        let iv = axis(b[1], b[3], self.origin[1])?;
        let i = (iu as i32 & (TILE_BLOCK as i32 - 1)) as usize;
        let j = (iv as i32 & (TILE_BLOCK as i32 - 1)) as usize;
        Some(self.tiles[j * TILE_BLOCK + i])
    }

    /// Whether no hit point inside `b` (on region `i`'s plane) passes region `i`'s bounding-box test,
    /// so [`Scene::hit`] cannot return a point on that region.
    pub(super) fn plane_misses(&self, i: usize, b: Bbox) -> bool {
        let p = &self.planes[i].bbox;
        b[2] < p[0] || b[0] > p[2] || b[3] < p[1] || b[1] > p[3]
    }

    /// Heights (m) of the ceiling regions with their indices, in [`Scene::hit`]'s order.
    pub(super) fn plane_heights(&self) -> impl Iterator<Item = (usize, f32)> + '_ {
        self.planes.iter().map(|p| p.height).enumerate()
    }

    /// Height of the default ceiling plane (m).
    pub(super) fn default_height(&self) -> f32 {
        self.default_height
    }
}

/// How a lamp meets a bounding box.
enum Overlap {
    None,
    Part,
    All,
}

impl PreparedLamp {
    /// Whether map point `q` is on the lamp (the test [`Scene::shade`] makes).
    #[inline]
    fn contains(&self, q: [f32; 2]) -> bool {
        let (dx, dy) = (q[0] - self.centre[0], q[1] - self.centre[1]);
        let u = dx * self.axis[0] + dy * self.axis[1];
        let v = -dx * self.axis[1] + dy * self.axis[0];
        u.abs() <= self.half[0] && v.abs() <= self.half[1]
    }

    /// Conservative classification of box `b`: `None`/`All` only when the per-point test is certain to
    /// fail/pass everywhere in it (with a margin far above f32 rounding).
    fn overlap(&self, b: Bbox) -> Overlap {
        let margin = 1e-3 + 1e-5 * (self.centre[0].abs() + self.centre[1].abs());
        let (c, s) = (self.axis[0].abs(), self.axis[1].abs());
        let ex = c * self.half[0] + s * self.half[1] + margin;
        let ey = s * self.half[0] + c * self.half[1] + margin;
        if b[2] < self.centre[0] - ex
            || b[0] > self.centre[0] + ex
            || b[3] < self.centre[1] - ey
            || b[1] > self.centre[1] + ey
        {
            return Overlap::None;
        }
        let inner = |q: [f32; 2]| {
            let (dx, dy) = (q[0] - self.centre[0], q[1] - self.centre[1]);
            let u = dx * self.axis[0] + dy * self.axis[1];
            let v = -dx * self.axis[1] + dy * self.axis[0];
            u.abs() <= self.half[0] - margin && v.abs() <= self.half[1] - margin
        };
        let corners = [[b[0], b[1]], [b[2], b[1]], [b[0], b[3]], [b[2], b[3]]];
        if corners.into_iter().all(inner) {
            Overlap::All
        } else {
            Overlap::Part
        }
    }
}

fn prepare_lamp(l: &Lamp) -> PreparedLamp {
    PreparedLamp {
        centre: l.centre_m.map(|c| c as f32),
        axis: [l.yaw_rad.cos() as f32, l.yaw_rad.sin() as f32],
        half: l.size_m.map(|c| 0.5 * c as f32),
        rgb: [0.0; 3],
    }
}

/// Side of the block of distinct tile reflectances (a power of two); the pattern repeats every 64 tiles.
const TILE_BLOCK: usize = 64;

/// floor() without a libm call (f32::floor is one on baseline x86-64); exact for |x| < 2³¹.
#[inline]
fn fast_floor(x: f32) -> f32 {
    let t = x as i32 as f32;
    if t > x { t - 1.0 } else { t }
}

/// Even–odd point-in-polygon test.
fn inside(poly: &[[f32; 2]], q: [f32; 2]) -> bool {
    let mut inside = false;
    let mut j = poly.len() - 1;
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[j]);
        if (a[1] > q[1]) != (b[1] > q[1])
            && q[0] < (b[0] - a[0]) * (q[1] - a[1]) / (b[1] - a[1]) + a[0]
        {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// A deterministic value in [0, 1) per integer cell.
fn hash2(x: i32, y: i32) -> f32 {
    let mut h = (x as u32).wrapping_mul(0x8DA6_B343) ^ (y as u32).wrapping_mul(0xD816_3841);
    h ^= h >> 13;
    h = h.wrapping_mul(0x85EB_CA6B);
    h ^= h >> 16;
    (h >> 8) as f32 / (1u32 << 24) as f32
}
