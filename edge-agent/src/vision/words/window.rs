//! Per-frame planes (luma and its gradient) and the statistics of one attention window: its
//! saliency and descriptor (definitions and layout in the parent module's docs).

use super::{
    DARK_LUMA, DESCRIPTOR_DIM, EDGE_DENSITY_REF, EDGE_THRESHOLD, HIST_START, ORIENTATION_BINS,
    RING_EDGES, SATURATED_DN,
};
use std::f64::consts::PI;

/// Bins of the fine orientation histogram the dominant orientation is found in (π/32 ≈ 5.6° each).
const FINE_BINS: usize = 32;

/// Adds `mass` at the fraction `turn` of a half turn (`[0, 1)`, wrapping) to a circular histogram,
/// split linearly between the two nearest bin centres (bin `k` is centred on `k / N`).
fn soft_bin<const N: usize>(hist: &mut [f64; N], turn: f64, mass: f64) {
    let pos = (turn * N as f64).rem_euclid(N as f64);
    let lo = pos.floor();
    let frac = pos - lo;
    let lo = lo as usize % N;
    hist[lo] += mass * (1.0 - frac);
    hist[(lo + 1) % N] += mass * frac;
}

/// Luma and its central-difference gradient for a whole frame, allocated once per size.
#[derive(Debug, Clone)]
pub(super) struct Planes {
    width: usize,
    height: usize,
    /// Luma in `[0, 1]`, row-major.
    luma: Vec<f32>,
    /// Luma smoothed by a 3 × 3 binomial kernel (`[1, 2, 1]/4` on each axis).
    smooth: Vec<f32>,
    /// ∂/∂x of the smoothed luma (luma per pixel, central difference), replicate padding.
    gx: Vec<f32>,
    /// ∂/∂y of the smoothed luma (luma per pixel, y down), replicate padding.
    gy: Vec<f32>,
    /// Side of the attention window (px).
    window: usize,
    /// Radial ring (0–3) of each pixel of a window, row-major `window × window`.
    rings: Vec<u8>,
}

impl Planes {
    /// Zeroed planes for a `width × height` frame (px) and `window × window` attention windows.
    pub(super) fn new(width: usize, height: usize, window: usize) -> Self {
        let n = width * height;
        let centre = (window as f32 - 1.0) / 2.0;
        let half = window as f32 / 2.0;
        let rings = (0..window * window)
            .map(|i| {
                let (dx, dy) = ((i % window) as f32 - centre, (i / window) as f32 - centre);
                let r = dx.hypot(dy) / half;
                RING_EDGES.iter().filter(|&&e| r >= e).count() as u8
            })
            .collect();
        Self {
            width,
            height,
            luma: vec![0.0; n],
            smooth: vec![0.0; n],
            gx: vec![0.0; n],
            gy: vec![0.0; n],
            window,
            rings,
        }
    }

    /// Fills the planes from an interleaved RGB8 frame of exactly `width·height·3` bytes. The
    /// gradient is taken of the smoothed luma: on a raw antialiased edge, central differences give
    /// many pixels an exactly axis-aligned gradient, which would make the orientation histogram
    /// depend on the heading.
    pub(super) fn fill(&mut self, rgb: &[u8]) {
        for (l, px) in self.luma.iter_mut().zip(rgb.chunks_exact(3)) {
            *l = luma_of(px);
        }
        let (w, h) = (self.width, self.height);
        // Horizontal [1, 2, 1]/4 into `gx` (used as scratch), then vertical into `smooth`.
        for y in 0..h {
            for x in 0..w {
                let (left, right) = (x.saturating_sub(1), (x + 1).min(w - 1));
                let row = &self.luma[y * w..(y + 1) * w];
                self.gx[y * w + x] = 0.25 * (row[left] + 2.0 * row[x] + row[right]);
            }
        }
        for y in 0..h {
            let (up, down) = (y.saturating_sub(1), (y + 1).min(h - 1));
            for x in 0..w {
                let t = &self.gx;
                self.smooth[y * w + x] =
                    0.25 * (t[up * w + x] + 2.0 * t[y * w + x] + t[down * w + x]);
            }
        }
        let s = &self.smooth;
        for y in 0..h {
            let (up, down) = (y.saturating_sub(1), (y + 1).min(h - 1));
            for x in 0..w {
                let (left, right) = (x.saturating_sub(1), (x + 1).min(w - 1));
                let i = y * w + x;
                self.gx[i] = 0.5 * (s[y * w + right] - s[y * w + left]);
                self.gy[i] = 0.5 * (s[down * w + x] - s[up * w + x]);
            }
        }
    }
}

/// Rec. 601 luma of one RGB8 pixel, in `[0, 1]`.
fn luma_of(px: &[u8]) -> f32 {
    (0.299 * f32::from(px[0]) + 0.587 * f32::from(px[1]) + 0.114 * f32::from(px[2])) / 255.0
}

/// Running sums over one window's pixels.
#[derive(Debug, Default)]
struct Acc {
    n: f64,
    sum_l: f64,
    sum_l2: f64,
    min_l: f32,
    max_l: f32,
    /// Σ R, Σ G, Σ (R+G+B), Σ R²/(R+G+B), Σ G²/(R+G+B): intensity-weighted chromaticity moments.
    sum_r: f64,
    sum_g: f64,
    sum_s: f64,
    sum_r2_s: f64,
    sum_g2_s: f64,
    /// Fine orientation histogram over `[0, π)`, [`FINE_BINS`] bins centred on `k·π/FINE_BINS`.
    hist: [f64; FINE_BINS],
    /// Magnitude-weighted Σ cos 2θ and Σ sin 2θ over edge pixels, and Σ magnitude over them.
    sum_c2: f64,
    sum_s2: f64,
    edge_mag: f64,
    n_edge: f64,
    sum_mag: f64,
    ring: [f64; 4],
    ring_n: [f64; 4],
    n_sat: f64,
    n_dark: f64,
}

impl Acc {
    /// Adds the colour properties of one pixel.
    fn add_colour(&mut self, px: &[u8], l: f32) {
        self.n += 1.0;
        self.sum_l += f64::from(l);
        self.sum_l2 += f64::from(l) * f64::from(l);
        self.min_l = self.min_l.min(l);
        self.max_l = self.max_l.max(l);
        let (r, g, b) = (f64::from(px[0]), f64::from(px[1]), f64::from(px[2]));
        let s = r + g + b;
        if s > 0.0 {
            self.sum_r += r;
            self.sum_g += g;
            self.sum_s += s;
            self.sum_r2_s += r * r / s;
            self.sum_g2_s += g * g / s;
        }
        if px.iter().any(|&c| c >= SATURATED_DN) {
            self.n_sat += 1.0;
        }
        if l < DARK_LUMA {
            self.n_dark += 1.0;
        }
    }

    /// Adds the gradient `(gx, gy)` (luma per pixel) of one pixel.
    fn add_gradient(&mut self, gx: f32, gy: f32) {
        let m2 = gx * gx + gy * gy;
        let m = m2.sqrt();
        self.sum_mag += f64::from(m);
        if m < EDGE_THRESHOLD {
            return;
        }
        self.n_edge += 1.0;
        self.edge_mag += f64::from(m);
        self.sum_c2 += f64::from((gx * gx - gy * gy) / m);
        self.sum_s2 += f64::from(2.0 * gx * gy / m);
        let theta = gy.atan2(gx);
        soft_bin(&mut self.hist, f64::from(theta) / PI, f64::from(m));
    }
}

/// Saliency and descriptor of the `w × w` window whose top-left pixel is `(x0, y0)`.
pub(super) fn describe(
    planes: &Planes,
    rgb: &[u8],
    x0: usize,
    y0: usize,
    w: usize,
) -> (f32, [f32; DESCRIPTOR_DIM]) {
    let mut acc = Acc {
        min_l: f32::INFINITY,
        max_l: f32::NEG_INFINITY,
        ..Acc::default()
    };
    debug_assert_eq!(w, planes.window);
    for y in y0..y0 + w {
        for x in x0..x0 + w {
            let i = y * planes.width + x;
            let l = planes.luma[i];
            acc.add_colour(&rgb[3 * i..3 * i + 3], l);
            acc.add_gradient(planes.gx[i], planes.gy[i]);
            let ring = usize::from(planes.rings[(y - y0) * w + (x - x0)]);
            acc.ring[ring] += f64::from(l);
            acc.ring_n[ring] += 1.0;
        }
    }
    finish(&acc)
}

/// Turns the sums into the saliency and the descriptor.
fn finish(acc: &Acc) -> (f32, [f32; DESCRIPTOR_DIM]) {
    let mut d = [0.0f32; DESCRIPTOR_DIM];
    let n = acc.n.max(1.0);
    let mean_l = acc.sum_l / n;
    let contrast = (2.0 * (acc.sum_l2 / n - mean_l * mean_l).max(0.0).sqrt()).min(1.0);
    let (chroma_r, chroma_g, colour_change) = chromaticity(acc);
    d[0] = mean_l as f32;
    d[1] = contrast as f32;
    d[2] = chroma_r;
    d[3] = chroma_g;
    d[4] = colour_change;
    d[HIST_START..HIST_START + ORIENTATION_BINS].copy_from_slice(&relative_histogram(&acc.hist));
    let edge_density = (acc.n_edge / n) as f32;
    let dispersion = if acc.edge_mag > 0.0 {
        let r = acc.sum_c2.hypot(acc.sum_s2) / acc.edge_mag;
        (1.0 - r).clamp(0.0, 1.0) as f32
    } else {
        0.0
    };
    d[13] = edge_density;
    d[14] = dispersion;
    let rings: [f32; 4] = std::array::from_fn(|k| (acc.ring[k] / acc.ring_n[k].max(1.0)) as f32);
    d[15..19].copy_from_slice(&rings);
    d[19] = rings.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b))
        - rings.iter().fold(f32::INFINITY, |a, &b| a.min(b));
    d[20] = (acc.n_sat / n) as f32;
    d[21] = (acc.n_dark / n) as f32;
    d[22] = ((4.0 * acc.sum_mag / n) as f32).min(1.0);
    d[23] = (acc.max_l - acc.min_l).max(0.0);
    let orientation_change = dispersion * (edge_density / EDGE_DENSITY_REF).min(1.0);
    let saliency = (contrast as f32 + colour_change + orientation_change) / 3.0;
    (saliency, d)
}

/// Intensity-weighted mean chromaticity `(r, g)` and the colour change `√2·σ`, all in `[0, 1]`.
/// A black window is grey (1/3, 1/3) with no colour change.
fn chromaticity(acc: &Acc) -> (f32, f32, f32) {
    if acc.sum_s <= 0.0 {
        return (1.0 / 3.0, 1.0 / 3.0, 0.0);
    }
    let r = acc.sum_r / acc.sum_s;
    let g = acc.sum_g / acc.sum_s;
    let var =
        (acc.sum_r2_s / acc.sum_s - r * r).max(0.0) + (acc.sum_g2_s / acc.sum_s - g * g).max(0.0);
    let change = (std::f64::consts::SQRT_2 * var.sqrt()).min(1.0);
    (r as f32, g as f32, change as f32)
}

/// The coarse orientation histogram relative to the dominant orientation: [`ORIENTATION_BINS`]
/// bins, bin 0 centred on the dominant orientation, normalised to sum 1; all zero when the window
/// has no edge pixels. The dominant orientation is the peak of the fine histogram (smoothed with
/// a circular `[1, 2, 1]/4` kernel), refined by a parabola through the peak and its neighbours; each
/// fine bin's mass is then soft-binned at its angle relative to it.
fn relative_histogram(fine: &[f64; FINE_BINS]) -> [f32; ORIENTATION_BINS] {
    let total: f64 = fine.iter().sum();
    let mut out = [0.0f32; ORIENTATION_BINS];
    if total <= 0.0 {
        return out;
    }
    let at = |k: usize| fine[k % FINE_BINS];
    let smooth: [f64; FINE_BINS] =
        std::array::from_fn(|k| 0.25 * at(k + FINE_BINS - 1) + 0.5 * at(k) + 0.25 * at(k + 1));
    let peak = argmax(&smooth);
    let (l, c, r) = (
        smooth[(peak + FINE_BINS - 1) % FINE_BINS],
        smooth[peak],
        smooth[(peak + 1) % FINE_BINS],
    );
    let curvature = l - 2.0 * c + r;
    let offset = if curvature < 0.0 {
        (0.5 * (l - r) / curvature).clamp(-0.5, 0.5)
    } else {
        0.0
    };
    let dominant = (peak as f64 + offset) / FINE_BINS as f64;
    let mut coarse = [0.0f64; ORIENTATION_BINS];
    for (k, &mass) in fine.iter().enumerate() {
        soft_bin(&mut coarse, k as f64 / FINE_BINS as f64 - dominant, mass);
    }
    for (o, c) in out.iter_mut().zip(coarse) {
        *o = (c / total) as f32;
    }
    out
}

/// Index of the largest value; the lowest index wins ties.
fn argmax(values: &[f64]) -> usize {
    let mut best = 0;
    for (i, &v) in values.iter().enumerate() {
        if v > values[best] {
            best = i;
        }
    }
    best
}
