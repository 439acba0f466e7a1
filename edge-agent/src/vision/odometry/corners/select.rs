//! Corner selection (OpenCV's `goodFeaturesToTrack` after the response map, plus the spread
//! grid) and the texture mask.

use super::error::{check_len, check_params, param};
use super::{Corner, CornerDetector, CornerError, GrayView, HarrisParams, order_key};

impl CornerDetector {
    /// Detects corners like `cv2.goodFeaturesToTrack(img, max_corners, quality_level,
    /// min_distance_px, mask, block_size, useHarrisDetector=True, k=k)` and writes them to `out`
    /// (cleared first), strongest first. Steps: R map; threshold at `quality_level` × max R (max
    /// over the mask); keep pixels whose R is nonzero and equals the 3×3 maximum of the thresholded
    /// map, skipping the 1-pixel image border and masked pixels (`mask` nonzero = allowed, one
    /// byte per pixel); sort by R descending (ties: later pixel in raster order first, as
    /// OpenCV 4+); accept greedily if no accepted corner lies closer than `min_distance_px`
    /// (cell grid of side round(min_distance_px)), then the optional spread cap, up to
    /// `max_corners`. Sizes and parameters are checked before any work.
    pub fn detect(
        &mut self,
        img: &GrayView,
        mask: Option<&[u8]>,
        params: &HarrisParams,
        out: &mut Vec<Corner>,
    ) -> Result<(), CornerError> {
        self.check_image(img)?;
        if let Some(m) = mask {
            check_len("mask", m.len(), self.width, self.height)?;
        }
        check_params(params)?;
        out.clear();
        let max = self.compute_response(img, params, mask);
        if !max.is_finite() {
            return Ok(()); // the mask allows no pixel
        }
        let thresh = (f64::from(max) * params.quality_level) as f32;
        self.collect_candidates(thresh, mask);
        self.candidates.sort_unstable_by(|a, b| b.cmp(a));
        self.select(params, out);
        Ok(())
    }

    /// Pushes the keys of the local maxima above `thresh` (interior pixels only).
    fn collect_candidates(&mut self, thresh: f32, mask: Option<&[u8]>) {
        const CHUNK: usize = 16;
        let (w, h) = (self.width, self.height);
        self.candidates.clear();
        if w < 3 || h < 3 {
            return; // no interior pixel
        }
        let t = |v: f32| if v > thresh { v } else { 0.0 };
        for y in 1..h.saturating_sub(1) {
            let rows = &self.response[(y - 1) * w..(y + 2) * w];
            let (up, rest) = rows.split_at(w);
            let (mid, dn) = rest.split_at(w);
            for (c, chunk) in mid[1..w - 1].chunks(CHUNK).enumerate() {
                if !chunk.iter().fold(false, |any, &v| any | (v > thresh)) {
                    continue;
                }
                for (i, &v) in chunk.iter().enumerate() {
                    let x = 1 + c * CHUNK + i;
                    if !(v > thresh && v != 0.0) || mask.is_some_and(|m| m[y * w + x] == 0) {
                        continue;
                    }
                    let nb = up[x - 1..=x + 1].iter().chain(&dn[x - 1..=x + 1]);
                    let peak = nb.chain([&mid[x - 1], &mid[x + 1]]).all(|&n| v >= t(n));
                    if peak {
                        let key = (u64::from(order_key(v)) << 32) | (y * w + x) as u64;
                        self.candidates.push(key);
                    }
                }
            }
        }
    }

    /// Greedy selection over the sorted candidates (min distance, spread cap, max count).
    fn select(&mut self, params: &HarrisParams, out: &mut Vec<Corner>) {
        let (w, h) = (self.width, self.height);
        let min_d = f64::from(params.min_distance_px);
        // OpenCV: cvRound (ties to even) of minDistance; the 3×3 cell search is exact for integer
        // positions because two cells apart means ≥ round(d) + 1 > d pixels apart.
        let cell = if min_d >= 1.0 {
            min_d.round_ties_even() as usize
        } else {
            0
        };
        let (gw, gh) = if cell > 0 {
            (w.div_ceil(cell), h.div_ceil(cell))
        } else {
            (0, 0)
        };
        self.cell_head.clear();
        self.cell_head.resize(gw * gh, u32::MAX);
        self.placed.clear();
        let spread = params.spread.filter(|s| s.max_per_cell > 0);
        self.spread_count.clear();
        if let Some(s) = spread {
            self.spread_count.resize(s.cols * s.rows, 0);
        }
        let min_d2 = min_d * min_d;
        for &key in &self.candidates {
            let idx = (key & 0xFFFF_FFFF) as usize;
            let (x, y) = (idx % w, idx / w);
            let sc = spread.map(|s| (y * s.rows / h) * s.cols + x * s.cols / w);
            if let (Some(s), Some(sc)) = (spread, sc)
                && self.spread_count[sc] as usize >= s.max_per_cell
            {
                continue;
            }
            if let (Some(cx), Some(cy)) = (x.checked_div(cell), y.checked_div(cell)) {
                if self.too_close(x as f32, y as f32, (cx, cy), (gw, gh), min_d2) {
                    continue;
                }
                let c = cy * gw + cx;
                self.placed.push((x as f32, y as f32, self.cell_head[c]));
                self.cell_head[c] = (self.placed.len() - 1) as u32;
            }
            if let Some(sc) = sc {
                self.spread_count[sc] += 1;
            }
            let response = self.response[idx];
            out.push(Corner {
                x: x as f32,
                y: y as f32,
                response,
            });
            if params.max_corners > 0 && out.len() == params.max_corners {
                break;
            }
        }
    }

    /// Whether an accepted corner in the 3×3 cells around `cell` lies closer than √`min_d2`.
    fn too_close(
        &self,
        x: f32,
        y: f32,
        cell: (usize, usize),
        grid: (usize, usize),
        min_d2: f64,
    ) -> bool {
        let (x0, x1) = (cell.0.saturating_sub(1), (cell.0 + 1).min(grid.0 - 1));
        let (y0, y1) = (cell.1.saturating_sub(1), (cell.1 + 1).min(grid.1 - 1));
        for cy in y0..=y1 {
            for cx in x0..=x1 {
                let mut i = self.cell_head[cy * grid.0 + cx];
                while i != u32::MAX {
                    let (px, py, next) = self.placed[i as usize];
                    let (dx, dy) = (x - px, y - py);
                    if f64::from(dx * dx + dy * dy) < min_d2 {
                        return true;
                    }
                    i = next;
                }
            }
        }
        false
    }
}

/// Builds a texture mask for [`CornerDetector::detect`]: 0 within `dilate_px` pixels (square,
/// Chebyshev distance ≤ `dilate_px`, 0..=254) of any saturated pixel (value ≥ `saturation_dn`,
/// DN: LEDs, lamps, which are not ceiling texture), 255 elsewhere. `out` holds one byte per pixel.
/// Two-pass 1-D distance transforms, rows then columns; no allocation.
pub fn texture_mask(
    img: &GrayView,
    saturation_dn: u8,
    dilate_px: usize,
    out: &mut [u8],
) -> Result<(), CornerError> {
    let (w, h) = (img.width, img.height);
    check_len("img.data", img.data.len(), w, h)?;
    check_len("out", out.len(), w, h)?;
    let d = dilate_px as f64;
    param("dilate_px", d, dilate_px <= 254, "must be ≤ 254")?;
    let d = dilate_px as u8;
    let near = |v: u8| if v <= d { 0 } else { 255 };
    // Rows: distance to the nearest saturated pixel in the row (saturating at 255).
    for (src, dst) in img.data.chunks_exact(w).zip(out.chunks_exact_mut(w)) {
        let mut run = 255u8;
        for (o, &v) in dst.iter_mut().zip(src) {
            run = if v >= saturation_dn {
                0
            } else {
                run.saturating_add(1)
            };
            *o = run;
        }
        let mut run = 255u8;
        for o in dst.iter_mut().rev() {
            run = (*o).min(run.saturating_add(1));
            *o = near(run);
        }
    }
    // Columns, on the row-dilated marks (0 or 255), all columns of a row at once.
    for y in 1..h {
        let (prev, cur) = out[(y - 1) * w..(y + 1) * w].split_at_mut(w);
        cur.iter_mut()
            .zip(prev.iter())
            .for_each(|(c, &p)| *c = (*c).min(p.saturating_add(1)));
    }
    for y in (0..h.saturating_sub(1)).rev() {
        let (cur, next) = out[y * w..(y + 2) * w].split_at_mut(w);
        cur.iter_mut()
            .zip(next.iter())
            .for_each(|(c, &n)| *c = (*c).min(n.saturating_add(1)));
    }
    out.iter_mut().for_each(|v| *v = near(*v));
    Ok(())
}
