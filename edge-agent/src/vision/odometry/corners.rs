//! Harris corners for visual odometry on ceiling images, matching OpenCV's
//! `cv2.cornerHarris` (response map) and `cv2.goodFeaturesToTrack(useHarrisDetector=True)`
//! (corner selection), plus two additions for robots: a spread grid that caps corners per image
//! cell, and a texture mask that hides saturated light sources.
//!
//! Pixel convention: origin at the *centre* of the top-left pixel, x right, y down (OpenCV).
//! Corner positions are integer pixel positions (no sub-pixel refinement), as in OpenCV.
//!
//! The response is computed in one streaming pass over image rows: 3×3 Sobel (integer), the
//! products Ix², IxIy, Iy² (f32), a horizontal box sum per row kept in a ring of `block_size` rows,
//! a vertical box sum and R = det M − k (trace M)². All borders use OpenCV's `BORDER_REFLECT_101`
//! (`gfedcb|abcdefgh|gfedcba`) for the Sobel and, separately, for the box filter of the products.
//! Every buffer lives in [`CornerDetector`]; a frame allocates nothing once the buffers that depend
//! on the parameters (ring rows, candidate list, grids) have grown to their working size.

mod error;
mod select;

pub use error::CornerError;
use error::{check_len, check_response_params};
pub use select::texture_mask;

pub use crate::vision::gray::GrayView;

impl<'a> GrayView<'a> {
    /// Wraps `data`, checking that it holds exactly `width * height` bytes.
    pub fn new(data: &'a [u8], width: usize, height: usize) -> Result<Self, CornerError> {
        check_len("img.data", data.len(), width, height)?;
        Ok(Self {
            data,
            width,
            height,
        })
    }

    fn row(&self, y: usize) -> &'a [u8] {
        &self.data[y * self.width..(y + 1) * self.width]
    }
}

/// Spread grid: the image is cut into `cols × rows` equal cells and at most `max_per_cell`
/// corners are kept per cell, so that corners cover the ceiling instead of piling onto one strong
/// structure. `max_per_cell == 0` disables it (same as `None` in [`HarrisParams::spread`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SpreadGrid {
    /// Cells across the image width (≥ 1).
    pub cols: usize,
    /// Cells down the image height (≥ 1).
    pub rows: usize,
    /// Corners kept per cell at most; 0 = no cap.
    pub max_per_cell: usize,
}

/// Parameters of [`CornerDetector::detect`], named after `cv2.goodFeaturesToTrack`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HarrisParams {
    /// Side of the square structure-matrix window (`blockSize`), pixels, 1..=31. Even sizes use
    /// OpenCV's anchor: the window spans `x − size/2 ..= x + size − 1 − size/2`.
    pub block_size: usize,
    /// Harris free parameter k (dimensionless) in R = det M − k (trace M)². The conventional Harris
    /// value is 0.04–0.06 (default 0.04, OpenCV's usual choice); the optical-flow paper of
    /// Rusdinar & Kim (2013, eq. 1) quotes 0.004 < k < 0.006, which favours edges more. Configurable.
    pub k: f32,
    /// Corners must have R > `quality_level` × max R (max over the mask), dimensionless, > 0.
    /// f64 like OpenCV's `qualityLevel`, so the threshold (f64 product, rounded to f32) is the same.
    pub quality_level: f64,
    /// Minimum Euclidean distance between kept corners, pixels (≥ 0; below 1 disables the rule).
    pub min_distance_px: f32,
    /// Corners kept at most (strongest first); 0 = no limit.
    pub max_corners: usize,
    /// Optional spread grid; `None` keeps the selection identical to OpenCV's.
    pub spread: Option<SpreadGrid>,
}

impl Default for HarrisParams {
    fn default() -> Self {
        Self {
            block_size: 3,
            k: 0.04,
            quality_level: 0.01,
            min_distance_px: 10.0,
            max_corners: 300,
            spread: None,
        }
    }
}

/// A detected corner: integer pixel position (as f32, OpenCV convention) and its Harris response
/// (in the units of [`CornerDetector::harris_response`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Corner {
    /// Column, pixels.
    pub x: f32,
    /// Row, pixels.
    pub y: f32,
    /// Harris response R at (x, y).
    pub response: f32,
}

/// OpenCV's `borderInterpolate` for `BORDER_REFLECT_101`: maps any index onto `0..len`.
fn reflect101(mut p: isize, len: usize) -> usize {
    let n = len as isize;
    if n == 1 {
        return 0;
    }
    while p < 0 || p >= n {
        p = if p < 0 { -p } else { 2 * (n - 1) - p };
    }
    p as usize
}

/// Fills `buf[..lo]` and `buf[lo + n..]` by reflecting the `n` values at `buf[lo..lo + n]`.
fn pad_reflect<T: Copy>(buf: &mut [T], lo: usize, n: usize) {
    for i in 0..lo {
        buf[i] = buf[lo + reflect101(i as isize - lo as isize, n)];
    }
    for i in lo + n..buf.len() {
        buf[i] = buf[lo + reflect101((i - lo) as isize, n)];
    }
}

/// Lane-wise maximum of `vals` where `mask` is nonzero (or everywhere); −∞ when none. Written as
/// eight independent lanes so that LLVM turns it into packed max instructions.
fn masked_max(vals: &[f32], mask: Option<&[u8]>) -> f32 {
    let mut acc = [f32::NEG_INFINITY; 8];
    let lanes = |acc: &mut [f32; 8], v: &[f32], m: &[u8]| {
        for ((a, &x), &k) in acc.iter_mut().zip(v).zip(m) {
            let x = if k != 0 { x } else { f32::NEG_INFINITY };
            *a = if x > *a { x } else { *a };
        }
    };
    const ONES: [u8; 8] = [1; 8];
    match mask {
        Some(m) => {
            let (vc, mc) = (vals.chunks_exact(8), m.chunks_exact(8));
            let (vr, mr) = (vc.remainder(), mc.remainder());
            vc.zip(mc).for_each(|(v, m)| lanes(&mut acc, v, m));
            lanes(&mut acc, vr, mr);
        }
        None => {
            let vc = vals.chunks_exact(8);
            let vr = vc.remainder();
            vc.for_each(|v| lanes(&mut acc, v, &ONES));
            lanes(&mut acc, vr, &ONES);
        }
    }
    acc.iter()
        .fold(f32::NEG_INFINITY, |m, &a| if a > m { a } else { m })
}

/// Maps a response to a u32 whose unsigned order is the float order (finite values).
fn order_key(v: f32) -> u32 {
    let b = v.to_bits();
    if b & 0x8000_0000 != 0 {
        !b
    } else {
        b | 0x8000_0000
    }
}

/// Harris detector with all buffers sized for one image size.
#[derive(Debug, Clone)]
pub struct CornerDetector {
    width: usize,
    height: usize,
    /// Response map R, `width * height`.
    response: Vec<f32>,
    /// Vertical Sobel passes of one row (smoothing, difference), padded by one each side.
    vs: Vec<i16>,
    vd: Vec<i16>,
    /// Products Ix², IxIy, Iy² of one row, padded for the horizontal box filter.
    prod: [Vec<f32>; 3],
    /// Ring of horizontally box-filtered product rows: slot s holds 3 planes of `width`.
    ring: Vec<f32>,
    /// Source row held by each ring slot (`usize::MAX` = empty).
    ring_rows: Vec<usize>,
    /// Vertical box sums of one output row, 3 planes of `width`.
    sums: Vec<f32>,
    /// Candidate keys: (order_key(R) << 32) | pixel index.
    candidates: Vec<u64>,
    /// Min-distance grid: first accepted corner per cell (`u32::MAX` = none).
    cell_head: Vec<u32>,
    /// Accepted corners for the min-distance test: (x, y, next in cell).
    placed: Vec<(f32, f32, u32)>,
    /// Corners kept per spread-grid cell.
    spread_count: Vec<u32>,
}

impl CornerDetector {
    /// Allocates the buffers for `width × height` images (pixels, both ≥ 1, area < 2³²).
    pub fn new(width: usize, height: usize) -> Result<Self, CornerError> {
        if width == 0 || height == 0 {
            let rule = "width and height must be ≥ 1";
            return Err(CornerError::InvalidSize {
                width,
                height,
                rule,
            });
        }
        if width
            .checked_mul(height)
            .is_none_or(|n| n > u32::MAX as usize)
        {
            let rule = "width × height must be < 2³²";
            return Err(CornerError::InvalidSize {
                width,
                height,
                rule,
            });
        }
        let block = HarrisParams::default().block_size;
        let mut d = Self {
            width,
            height,
            response: vec![0.0; width * height],
            vs: vec![0; width + 2],
            vd: vec![0; width + 2],
            prod: Default::default(),
            ring: Vec::new(),
            ring_rows: Vec::new(),
            sums: vec![0.0; 3 * width],
            candidates: Vec::new(),
            cell_head: Vec::new(),
            placed: Vec::new(),
            spread_count: Vec::new(),
        };
        d.size_ring(block);
        Ok(d)
    }

    /// Image width, pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Image height, pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// The response map of the last [`harris_response`](Self::harris_response) or
    /// [`detect`](Self::detect) call, row-major `width * height` (zeros before the first call).
    pub fn response(&self) -> &[f32] {
        &self.response
    }

    fn size_ring(&mut self, block: usize) {
        let slots = block.min(self.height);
        let w = self.width;
        for p in &mut self.prod {
            p.resize(w + block - 1, 0.0);
        }
        self.ring.resize(slots * 3 * w, 0.0);
        self.ring_rows.clear();
        self.ring_rows.resize(slots, usize::MAX);
    }

    fn check_image(&self, img: &GrayView) -> Result<(), CornerError> {
        if (img.width, img.height) != (self.width, self.height) {
            let (got, expected) = ((img.width, img.height), (self.width, self.height));
            return Err(CornerError::ImageSize { got, expected });
        }
        check_len("img.data", img.data.len(), img.width, img.height)
    }

    /// Computes the Harris response map R = det M − k (trace M)² for every pixel, with
    /// M = Σ_window [Ix², IxIy; IxIy, Iy²] over a `block_size`² unnormalised box window, and returns
    /// it (row-major). Ix, Iy are 3×3 Sobel derivatives scaled by 1/(4 · block_size · 255), so the
    /// values equal `cv2.cornerHarris(gray_u8, block_size, 3, k)` (for a float32 copy of the same
    /// image OpenCV drops the 255, and its response is 255⁴ times larger). Units: (DN-normalised
    /// gradient)⁴, dimensionless. Only `block_size` and `k` of `params` are used.
    pub fn harris_response(
        &mut self,
        img: &GrayView,
        params: &HarrisParams,
    ) -> Result<&[f32], CornerError> {
        self.check_image(img)?;
        check_response_params(params)?;
        self.compute_response(img, params, None);
        Ok(&self.response)
    }

    /// Computes R into `self.response` and returns its maximum over `mask` (nonzero = counted).
    fn compute_response(
        &mut self,
        img: &GrayView,
        params: &HarrisParams,
        mask: Option<&[u8]>,
    ) -> f32 {
        let (w, h, block) = (self.width, self.height, params.block_size);
        self.size_ring(block);
        let scale = (1.0 / (4.0 * block as f64 * 255.0)) as f32;
        let k = params.k;
        let anchor = block / 2;
        let mut next_row = 0;
        let mut max = f32::NEG_INFINITY;
        for y in 0..h {
            let window = (0..block).map(|i| reflect101((y + i) as isize - anchor as isize, h));
            let last = window.max().unwrap_or(0);
            while next_row <= last {
                self.product_row(img, next_row, block, scale);
                next_row += 1;
            }
            self.vertical_sum(y, block, anchor);
            let out = &mut self.response[y * w..(y + 1) * w];
            let (sxx, rest) = self.sums.split_at(w);
            let (sxy, syy) = rest.split_at(w);
            for (((r, &a), &b), &c) in out.iter_mut().zip(sxx).zip(sxy).zip(syy) {
                let t = a + c;
                *r = a * c - b * b - k * t * t;
            }
            max = max.max(masked_max(out, mask.map(|m| &m[y * w..(y + 1) * w])));
        }
        max
    }

    /// Sobel, products and horizontal box sum of source row `r`, stored in its ring slot.
    fn product_row(&mut self, img: &GrayView, r: usize, block: usize, scale: f32) {
        let (w, h) = (self.width, self.height);
        let up = img.row(reflect101(r as isize - 1, h));
        let dn = img.row(reflect101(r as isize + 1, h));
        let mid = img.row(r);
        let (vs, vd) = (&mut self.vs[1..=w], &mut self.vd[1..=w]);
        for ((((s, d), &u), &m), &n) in vs.iter_mut().zip(vd.iter_mut()).zip(up).zip(mid).zip(dn) {
            let (u, m, n) = (i16::from(u), i16::from(m), i16::from(n));
            *s = u + 2 * m + n;
            *d = n - u;
        }
        pad_reflect(&mut self.vs, 1, w);
        pad_reflect(&mut self.vd, 1, w);
        let anchor = block / 2;
        let [pxx, pxy, pyy] = &mut self.prod;
        let (s0, s2) = (&self.vs[..w], &self.vs[2..]);
        let (d0, d1, d2) = (&self.vd[..w], &self.vd[1..=w], &self.vd[2..]);
        let dst = pxx[anchor..anchor + w]
            .iter_mut()
            .zip(&mut pxy[anchor..])
            .zip(&mut pyy[anchor..]);
        let src = s0.iter().zip(s2).zip(d0).zip(d1).zip(d2);
        for (((xx, xy), yy), ((((&a, &c), &p), &q), &s)) in dst.zip(src) {
            let gx = f32::from(c - a) * scale;
            let gy = f32::from(p + 2 * q + s) * scale;
            *xx = gx * gx;
            *xy = gx * gy;
            *yy = gy * gy;
        }
        let slot = r % self.ring_rows.len();
        self.ring_rows[slot] = r;
        let dst = &mut self.ring[slot * 3 * w..(slot + 1) * 3 * w];
        for (p, out) in self.prod.iter_mut().zip(dst.chunks_exact_mut(w)) {
            pad_reflect(p, anchor, w);
            box_row(p, out, block);
        }
    }

    /// Sums the ring rows of the box window of output row `y` into `self.sums`.
    fn vertical_sum(&mut self, y: usize, block: usize, anchor: usize) {
        let (w, h, slots) = (self.width, self.height, self.ring_rows.len());
        let plane = 3 * w;
        for i in 0..block {
            let r = reflect101(y as isize - anchor as isize + i as isize, h);
            let slot = r % slots;
            debug_assert_eq!(self.ring_rows[slot], r, "ring row evicted too early");
            let src = &self.ring[slot * plane..(slot + 1) * plane];
            if i == 0 {
                self.sums.copy_from_slice(src);
            } else {
                self.sums.iter_mut().zip(src).for_each(|(s, &v)| *s += v);
            }
        }
    }
}

/// `out[x] = Σ_{j < block} padded[x + j]` (the padded row holds `out.len() + block − 1` values).
fn box_row(padded: &[f32], out: &mut [f32], block: usize) {
    let w = out.len();
    if block == 3 {
        let (a, b, c) = (&padded[..w], &padded[1..w + 1], &padded[2..w + 2]);
        for (((o, &a), &b), &c) in out.iter_mut().zip(a).zip(b).zip(c) {
            *o = a + b + c;
        }
        return;
    }
    out.copy_from_slice(&padded[..w]);
    for j in 1..block {
        out.iter_mut()
            .zip(&padded[j..j + w])
            .for_each(|(o, &v)| *o += v);
    }
}

#[cfg(test)]
mod tests;
