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
    tiles: Vec<f32>,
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
                .collect(),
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
        for (p, lamp) in self.lamps.iter_mut().zip(&s.lamps) {
            let e = if l.lamps_on {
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
            let (dx, dy) = (q[0] - l.centre[0], q[1] - l.centre[1]);
            let u = dx * l.axis[0] + dy * l.axis[1];
            let v = -dx * l.axis[1] + dy * l.axis[0];
            if u.abs() <= l.half[0] && v.abs() <= l.half[1] {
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
