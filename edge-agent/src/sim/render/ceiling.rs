//! The ceiling pass, run by run.
//!
//! A row is cut into runs of [`RUN`] pixels. For each run the hit points on the default plane are
//! computed for every sub-pose (a rotation and a divide per pixel, in fixed-size arrays the compiler
//! vectorises), and their map-space bounding box is classified by [`Scene::plan`]: where one tile
//! interior, vent or lamp covers the whole box (most runs: a tile is ~90 px across) the run is filled
//! with one value; otherwise only the features crossing the box are tested per pixel. Runs that may
//! see a ceiling region, a ray without projection, or a ray parallel to the ceiling take the per-pixel
//! path of [`Scene::hit`] and [`Scene::shade`]. All three give the same value per pixel (bit for bit):
//! this is an exact reorganisation, not an approximation.

use super::scene::{Bbox, Plan, Scene};

/// Pixels per run (a row's last run is padded with copies of its last ray).
pub(super) const RUN: usize = 16;

/// Most sub-poses a frame is rendered with (`camera.blur_samples` ≤ 16).
pub(super) const MAX_SUBS: usize = 16;

/// One run's values, one lane per pixel.
type Lanes = [f32; RUN];

/// A sub-pose's camera in f32: camera→map rotation (row-major) and centre (m, map frame).
#[derive(Clone, Copy, Default)]
pub(super) struct Cam {
    /// Rotation matrix, row-major.
    pub m: [f32; 9],
    /// Camera centre (m, map frame).
    pub c: [f32; 3],
}

/// Camera-frame rays (z = 1) by run, and the per-run scratch of the pass.
pub(super) struct Ceiling {
    width: usize,
    runs_per_row: usize,
    /// Ray x and y (z = 1) of each run's pixels.
    rx: Vec<Lanes>,
    ry: Vec<Lanes>,
    /// Whether every ray of the run is finite.
    finite: Vec<bool>,
    /// Default-plane hit points (m, map frame) of the current run for each sub-pose.
    qx: [Lanes; MAX_SUBS],
    qy: [Lanes; MAX_SUBS],
    /// The same on a ceiling region's plane.
    px: [Lanes; MAX_SUBS],
    py: [Lanes; MAX_SUBS],
    plan: Plan,
}

impl Ceiling {
    /// Arranges `rays` (row-major, `width` per row, NaN where there is no ray) into runs.
    pub(super) fn new(rays: &[[f32; 3]], width: usize, scene: &Scene) -> Self {
        let runs_per_row = width.div_ceil(RUN);
        let rows = rays.len() / width.max(1);
        let mut c = Self {
            width,
            runs_per_row,
            rx: Vec::with_capacity(rows * runs_per_row),
            ry: Vec::with_capacity(rows * runs_per_row),
            finite: Vec::with_capacity(rows * runs_per_row),
            qx: [[0.0; RUN]; MAX_SUBS],
            qy: [[0.0; RUN]; MAX_SUBS],
            px: [[0.0; RUN]; MAX_SUBS],
            py: [[0.0; RUN]; MAX_SUBS],
            plan: Plan::for_scene(scene),
        };
        for row in rays.chunks_exact(width) {
            for run in 0..runs_per_row {
                let ray = |i: usize| row[(run * RUN + i).min(width - 1)];
                c.rx.push(std::array::from_fn(|i| ray(i)[0]));
                c.ry.push(std::array::from_fn(|i| ray(i)[1]));
                c.finite
                    .push((0..RUN).all(|i| ray(i)[0].is_finite() && ray(i)[1].is_finite()));
            }
        }
        c
    }

    /// Writes rows `y0..y0 + out.len() / (3·width)` of the ceiling and lamps (DN at gain 1, RGB
    /// interleaved), averaged over the sub-poses `cams`, into `out`.
    pub(super) fn draw_rows(&mut self, scene: &Scene, cams: &[Cam], y0: usize, out: &mut [f32]) {
        for (dy, row) in out.chunks_exact_mut(3 * self.width).enumerate() {
            for (run, px) in row.chunks_mut(3 * RUN).enumerate() {
                self.draw_run(scene, cams, (y0 + dy) * self.runs_per_row + run, px);
            }
        }
    }

    /// One run: `out` holds its (up to [`RUN`]) pixels' RGB.
    fn draw_run(&mut self, scene: &Scene, cams: &[Cam], run: usize, out: &mut [f32]) {
        let weight = 1.0 / cams.len() as f32;
        if !self.finite[run] || !self.hit_default(scene, cams, run) {
            return self.draw_exact(scene, cams, run, out);
        }
        let b = bbox(&self.qx[..cams.len()], &self.qy[..cams.len()]);
        if let Some(e) = scene.plan(b, &mut self.plan) {
            let mut sum = [0.0f32; 3];
            for _ in cams {
                sum = [sum[0] + e[0], sum[1] + e[1], sum[2] + e[2]];
            }
            let v = [sum[0] * weight, sum[1] * weight, sum[2] * weight];
            for px in out.chunks_exact_mut(3) {
                px.copy_from_slice(&v);
            }
            return;
        }
        if self.plan.is_gray() {
            let mut sum = [0.0f32; RUN];
            for k in 0..cams.len() {
                let e = scene.shade_gray(&self.plan, &self.qx[k], &self.qy[k]);
                for i in 0..RUN {
                    sum[i] += e[i];
                }
            }
            for (px, s) in out.chunks_exact_mut(3).zip(sum) {
                px.copy_from_slice(&[s * weight; 3]);
            }
            return;
        }
        for (i, px) in out.chunks_exact_mut(3).enumerate() {
            let mut sum = [0.0f32; 3];
            for k in 0..cams.len() {
                let e = scene.shade_planned(&self.plan, [self.qx[k][i], self.qy[k][i]]);
                sum = [sum[0] + e[0], sum[1] + e[1], sum[2] + e[2]];
            }
            px.copy_from_slice(&[sum[0] * weight, sum[1] * weight, sum[2] * weight]);
        }
    }

    /// Fills `qx`, `qy` with the run's default-plane hits for every sub-pose, as [`Scene::hit`]
    /// computes them; false when a ray is (nearly) parallel to the ceiling or may meet a region.
    fn hit_default(&mut self, scene: &Scene, cams: &[Cam], run: usize) -> bool {
        let (rx, ry) = (&self.rx[run], &self.ry[run]);
        let mut upward = true;
        for (k, cam) in cams.iter().enumerate() {
            let (qx, qy) = (&mut self.qx[k], &mut self.qy[k]);
            upward &= hits(cam, rx, ry, scene.default_height(), qx, qy);
        }
        if !upward {
            return false;
        }
        let (qx, qy) = (&mut self.px, &mut self.py);
        scene.plane_heights().all(|(i, h)| {
            for (k, cam) in cams.iter().enumerate() {
                hits(cam, rx, ry, h, &mut qx[k], &mut qy[k]);
            }
            scene.plane_misses(i, bbox(&qx[..cams.len()], &qy[..cams.len()]))
        })
    }

    /// The per-pixel path (the reference the other two reproduce).
    fn draw_exact(&self, scene: &Scene, cams: &[Cam], run: usize, out: &mut [f32]) {
        let weight = 1.0 / cams.len() as f32;
        for (i, px) in out.chunks_exact_mut(3).enumerate() {
            let ray = [self.rx[run][i], self.ry[run][i]];
            let mut sum = [0.0f32; 3];
            if !ray[0].is_nan() {
                for Cam { m, c } in cams {
                    let d = [
                        m[0] * ray[0] + m[1] * ray[1] + m[2],
                        m[3] * ray[0] + m[4] * ray[1] + m[5],
                        m[6] * ray[0] + m[7] * ray[1] + m[8],
                    ];
                    if d[2] > 1e-6 {
                        let e = scene.shade(scene.hit(*c, d));
                        sum = [sum[0] + e[0], sum[1] + e[1], sum[2] + e[2]];
                    }
                }
            }
            px.copy_from_slice(&[sum[0] * weight, sum[1] * weight, sum[2] * weight]);
        }
    }
}

/// Hit points (m, map frame) on the plane at `height` (m) of the rays (`rx`, `ry`, 1) from `cam`, with
/// [`Scene::hit`]'s arithmetic; false if any ray has map z ≤ 1e-6.
#[inline]
fn hits(cam: &Cam, rx: &Lanes, ry: &Lanes, height: f32, qx: &mut Lanes, qy: &mut Lanes) -> bool {
    let Cam { m, c } = cam;
    let mut upward = true;
    for i in 0..RUN {
        let d = [
            m[0] * rx[i] + m[1] * ry[i] + m[2],
            m[3] * rx[i] + m[4] * ry[i] + m[5],
            m[6] * rx[i] + m[7] * ry[i] + m[8],
        ];
        upward &= d[2] > 1e-6;
        let inv = 1.0 / d[2];
        let t = (height - c[2]) * inv;
        qx[i] = c[0] + t * d[0];
        qy[i] = c[1] + t * d[1];
    }
    upward
}

/// Bounding box `[x0, y0, x1, y1]` of the points (`qx[k][i]`, `qy[k][i]`).
#[inline]
fn bbox(qx: &[Lanes], qy: &[Lanes]) -> Bbox {
    let (mut x0, mut x1, mut y0, mut y1) = (qx[0], qx[0], qy[0], qy[0]);
    for (ax, ay) in qx.iter().zip(qy).skip(1) {
        for i in 0..RUN {
            x0[i] = min(x0[i], ax[i]);
            x1[i] = max(x1[i], ax[i]);
            y0[i] = min(y0[i], ay[i]);
            y1[i] = max(y1[i], ay[i]);
        }
    }
    [
        reduce(x0, min),
        reduce(y0, min),
        reduce(x1, max),
        reduce(y1, max),
    ]
}

const _: () = assert!(RUN == 16, "reduce() is written for 16 lanes");

/// `a` folded with `f` as a tree of halvings (vector min/max).
#[inline]
fn reduce(a: Lanes, f: fn(f32, f32) -> f32) -> f32 {
    let h8: [f32; 8] = std::array::from_fn(|i| f(a[i], a[i + 8]));
    let h4: [f32; 4] = std::array::from_fn(|i| f(h8[i], h8[i + 4]));
    f(f(h4[0], h4[2]), f(h4[1], h4[3]))
}

/// The smaller of two finite values (a plain compare, unlike `f32::min`'s NaN handling).
#[inline]
fn min(a: f32, b: f32) -> f32 {
    if b < a { b } else { a }
}

/// The larger of two finite values.
#[inline]
fn max(a: f32, b: f32) -> f32 {
    if b > a { b } else { a }
}
