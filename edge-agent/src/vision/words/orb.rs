//! Binary keypoint features for place recognition on real photographs, in the manner of ORB
//! (Rublee et al., 2011): oriented corners on a Gaussian pyramid, each described by 256 binary
//! intensity tests steered by the corner's orientation. A frame gives a few hundred of them (the
//! attention windows give about 20), and a vocabulary trained on them by k-majority
//! (`asterism_model::vocab::train_binary`, as DBoW2 does) turns each into a word.
//!
//! # Detection
//!
//! The grey frame (`gray::rgb_to_gray`) and `levels − 1` halvings (OpenCV's `pyrDown`, the
//! odometry's [`Pyramid`]) are searched for Harris corners with the odometry's
//! [`CornerDetector`] (7 × 7 structure window, k = 0.04), keeping corners above
//! [`OrbParams::quality_level`] × the level's strongest, at least [`OrbParams::min_distance_px`]
//! apart, spread over an 8 × 6 grid of cells and [`BORDER_PX`] from the edge so that every
//! test of the descriptor stays inside the level. Level `l` gets a share of
//! [`OrbParams::max_features`] proportional to its area (4^−l). Harris rather than FAST: its
//! ranking is unchanged when the exposure scales every intensity, and it is already the corner
//! kernel of the edge, measured against OpenCV. Level 0 is searched on a 5-tap binomial blur of
//! the frame (the coarser levels are blurred by `pyrDown` already), so that sensor noise does not
//! make corners of flat ceiling; the descriptors read the unblurred levels.
//!
//! A frame gets as many of [`OrbParams::levels`] as it holds ([`levels_for`]: a 160 × 120 robot
//! camera gets 2), and a fisheye's black border and the rim of its image circle are masked out of
//! the corner search, found in each frame ([`border`]).
//!
//! # Orientation and descriptor
//!
//! The orientation is the *intensity centroid* of the disc of radius [`PATCH_RADIUS`] around the
//! corner: θ = atan2(m01, m10) with m10 = Σ dx·I, m01 = Σ dy·I (pixels, y down, so θ turns from +x
//! towards +y). Bit `i` of the descriptor compares two points `p_i`, `q_i` of a fixed pattern
//! ([`pattern`]) rotated by θ: it is set when the 5 × 5 box mean of the level around the rotated
//! `p_i` is below the one around `q_i`. A robot turning under the ceiling turns the image, the
//! corner's θ turns with it and the rotated tests see the same pixels: the descriptor is
//! rotation-invariant up to the pixel grid. Bit order is that of the vocabulary
//! (`asterism_model::vocab::hamming`): bit `i` is bit `i % 8` of byte `i / 8`.
//!
//! Pixel convention: as in [`crate::vision`], origin at the centre of the top-left pixel, x right,
//! y down; a feature's position is given in level-0 (full image) pixels.

pub mod border;
mod describe;
#[cfg(test)]
mod tests;

pub use describe::{PATTERN_SEED, Pattern, pattern};

use super::WordsError;
use crate::vision::gray::{GrayView, rgb_to_gray};
use crate::vision::odometry::corners::{Corner, CornerDetector, HarrisParams, SpreadGrid};
use crate::vision::odometry::flow::Pyramid;
use describe::{Integral, orientation};

/// Bytes of a binary descriptor (256 bits).
pub const BINARY_BYTES: usize = 32;

/// Radius of the orientation disc at every level (px of that level).
pub const PATCH_RADIUS: usize = 15;

/// Distance from the level's edge inside which no corner is kept (px of that level): the
/// orientation disc and every rotated test box (pattern radius 12, rounding, box half-side 2)
/// must lie inside the level.
pub const BORDER_PX: usize = PATCH_RADIUS + 1;

/// Spread grid of every level: cells across and down.
const GRID: (usize, usize) = (8, 6);

/// Parameters of the [`OrbExtractor`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrbParams {
    /// Most features per frame over all levels (1..=5000, default 500).
    pub max_features: usize,
    /// Most pyramid levels, each half the size of the one before (1..=4, default 3: corner patches
    /// of 31, 62 and 124 px of the full frame). A frame too small for them gets as many as fit
    /// (the coarsest at least 3 · [`BORDER_PX`] on a side): a 160 × 120 camera gets 2.
    pub levels: usize,
    /// Mask a fisheye's black border and its rim out of the corner search, found in each frame
    /// (see [`border`]; default true: a frame without one is unchanged).
    pub mask_border: bool,
    /// Corners must have a Harris response above this fraction of the level's strongest (default
    /// 1e-5: a saturated lamp's corner answers ~10⁴ times a tile joint's, and both count; with a
    /// larger fraction only the lamps survive, and which corners do changes with the exposure).
    pub quality_level: f64,
    /// Least distance between two corners of one level (px of that level, default 5).
    pub min_distance_px: f32,
}

impl Default for OrbParams {
    fn default() -> Self {
        Self {
            max_features: 500,
            levels: 3,
            mask_border: true,
            quality_level: 1e-5,
            min_distance_px: 5.0,
        }
    }
}

/// One binary feature.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BinaryFeature {
    /// Corner x in full-image pixels.
    pub x_px: f32,
    /// Corner y in full-image pixels.
    pub y_px: f32,
    /// Pyramid level it was found on (0 = full image).
    pub level: u8,
    /// Orientation θ (rad, from +x towards +y, in `(−π, π]`).
    pub angle_rad: f32,
    /// Harris response at the corner (units of `CornerDetector::harris_response`).
    pub response: f32,
    /// The 256 test bits.
    pub descriptor: [u8; BINARY_BYTES],
}

/// One pyramid level's detector, border mask and integral image.
#[derive(Debug, Clone)]
struct LevelState {
    detector: CornerDetector,
    mask: Vec<u8>,
    /// `mask` and the frame's border mask, rebuilt every frame.
    frame_mask: Vec<u8>,
    integral: Integral,
    params: HarrisParams,
}

/// Extracts [`BinaryFeature`]s from RGB8 frames of one size; buffers are allocated once in
/// [`OrbExtractor::new`].
#[derive(Debug, Clone)]
pub struct OrbExtractor {
    width: usize,
    height: usize,
    params: OrbParams,
    gray: Vec<u8>,
    pyramid: Pyramid,
    levels: Vec<LevelState>,
    pattern: Pattern,
    corners: Vec<Corner>,
    /// Level 0 smoothed for detection, and the horizontal pass's scratch.
    smoothed: Vec<u8>,
    scratch: Vec<u16>,
    /// The frame's fisheye border (1 = border) and the flood fill's queue.
    border: Vec<u8>,
    queue: Vec<usize>,
}

impl OrbExtractor {
    /// An extractor for `width × height` frames, with as many of `params.levels` as the frame
    /// holds ([`levels_for`]). Fails, naming the field, when `max_features` or `levels` is out of
    /// range, `quality_level` is not in (0, 1], `min_distance_px` is negative or not finite, or
    /// the frame itself is smaller than 3 · [`BORDER_PX`] on a side.
    pub fn new(width: usize, height: usize, params: OrbParams) -> Result<Self, WordsError> {
        check_params(&params)?;
        let least = 3 * BORDER_PX;
        let Some(levels) = levels_for(width, height, params.levels) else {
            return Err(WordsError::InvalidParam {
                field: "width",
                rule: format!(
                    "{width} × {height} px is too small: the frame must be at least {least} px on a side"
                ),
            });
        };
        let params = OrbParams { levels, ..params };
        let pyramid =
            Pyramid::new(width, height, params.levels).map_err(|e| WordsError::InvalidParam {
                field: "levels",
                rule: e.to_string(),
            })?;
        let levels = level_states(&pyramid, &params)?;
        Ok(Self {
            width,
            height,
            params,
            gray: Vec::with_capacity(width * height),
            pyramid,
            levels,
            pattern: pattern(),
            corners: Vec::new(),
            smoothed: vec![0; width * height],
            scratch: vec![0; width * height],
            border: vec![0; width * height],
            queue: Vec::new(),
        })
    }

    /// The frame size (width, height) in pixels.
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// The parameters this extractor was built with, `levels` as the frame holds them.
    pub fn params(&self) -> &OrbParams {
        &self.params
    }

    /// Replaces `out` with the features of one interleaved RGB8 frame (`width·height·3` bytes),
    /// level by level, strongest first within a level. Fails, leaving `out` untouched, when `rgb`
    /// has the wrong length.
    pub fn extract(&mut self, rgb: &[u8], out: &mut Vec<BinaryFeature>) -> Result<(), WordsError> {
        let expected = self.width * self.height * 3;
        if rgb.len() != expected {
            return Err(WordsError::BufferSize {
                field: "rgb",
                expected,
                got: rgb.len(),
            });
        }
        let mut gray = std::mem::take(&mut self.gray);
        rgb_to_gray(rgb, &mut gray);
        let result = self.extract_gray(&gray, out);
        self.gray = gray;
        result
    }

    /// [`extract`](Self::extract) on an 8-bit grey frame (`width·height` bytes).
    pub fn extract_gray(
        &mut self,
        gray: &[u8],
        out: &mut Vec<BinaryFeature>,
    ) -> Result<(), WordsError> {
        let (w, h) = (self.width, self.height);
        if gray.len() != w * h {
            return Err(WordsError::BufferSize {
                field: "gray",
                expected: w * h,
                got: gray.len(),
            });
        }
        let view = GrayView {
            data: gray,
            width: w,
            height: h,
        };
        self.pyramid.build(&view).map_err(internal)?;
        binomial5(&view, &mut self.scratch, &mut self.smoothed);
        let bordered = self.params.mask_border
            && border::find_border(&self.smoothed, w, h, &mut self.border, &mut self.queue) > 0;
        out.clear();
        for (l, state) in self.levels.iter_mut().enumerate() {
            let level = &self.pyramid.levels()[l];
            let (lw, lh) = (level.width(), level.height());
            let img = GrayView {
                data: level.image(),
                width: lw,
                height: lh,
            };
            // Level 0 is the raw frame: its corners are found on a 5-tap binomial blur so that
            // sensor noise does not make corners of flat ceiling (the coarser levels are
            // already smoothed by `pyrDown`).
            let search = if l == 0 {
                GrayView {
                    data: &self.smoothed,
                    ..img
                }
            } else {
                img
            };
            let mask = if bordered {
                border::keep_mask(
                    &self.border,
                    (w, h),
                    1 << l,
                    (lw, lh),
                    &mut state.frame_mask,
                );
                for (k, m) in state.frame_mask.iter_mut().zip(&state.mask) {
                    *k &= m;
                }
                &state.frame_mask
            } else {
                &state.mask
            };
            state
                .detector
                .detect(&search, Some(mask), &state.params, &mut self.corners)
                .map_err(internal)?;
            state.integral.fill(&img);
            let scale = (1u32 << l) as f32;
            for c in &self.corners {
                let (x, y) = (c.x as usize, c.y as usize);
                let angle = orientation(&img, x, y);
                out.push(BinaryFeature {
                    x_px: c.x * scale,
                    y_px: c.y * scale,
                    level: l as u8,
                    angle_rad: angle,
                    response: c.response,
                    descriptor: self.pattern.describe(&state.integral, x, y, angle),
                });
            }
        }
        Ok(())
    }
}

/// The most levels up to `max_levels` whose coarsest is at least 3 · [`BORDER_PX`] on a side for a
/// `width × height` frame; `None` when even the frame is smaller.
pub fn levels_for(width: usize, height: usize, max_levels: usize) -> Option<usize> {
    let least = 3 * BORDER_PX;
    (1..=max_levels)
        .rev()
        .find(|&l| width >> (l - 1) >= least && height >> (l - 1) >= least)
}

/// `img` smoothed by the separable binomial kernel [1 4 6 4 1]/16 (borders clamped) into `out`,
/// with `scratch` for the horizontal pass (both `width·height`).
fn binomial5(img: &GrayView, scratch: &mut [u16], out: &mut [u8]) {
    let (w, h) = (img.width, img.height);
    let clamp = |i: isize, n: usize| i.clamp(0, n as isize - 1) as usize;
    for (row, dst) in img.data.chunks_exact(w).zip(scratch.chunks_exact_mut(w)) {
        let px = |i: isize| u16::from(row[clamp(i, w)]);
        let tap = |x: isize| px(x - 2) + 4 * px(x - 1) + 6 * px(x) + 4 * px(x + 1) + px(x + 2);
        for x in (0..2.min(w)).chain(w.saturating_sub(2).max(2)..w) {
            dst[x] = tap(x as isize);
        }
        for x in 2..w.saturating_sub(2) {
            let r = &row[x - 2..x + 3];
            dst[x] = u16::from(r[0])
                + 4 * u16::from(r[1])
                + 6 * u16::from(r[2])
                + 4 * u16::from(r[3])
                + u16::from(r[4]);
        }
    }
    for y in 0..h {
        let rows: [&[u16]; 5] = std::array::from_fn(|k| {
            let r = clamp(y as isize + k as isize - 2, h);
            &scratch[r * w..(r + 1) * w]
        });
        let dst = &mut out[y * w..(y + 1) * w];
        for x in 0..w {
            let sum = u32::from(rows[0][x])
                + 4 * u32::from(rows[1][x])
                + 6 * u32::from(rows[2][x])
                + 4 * u32::from(rows[3][x])
                + u32::from(rows[4][x]);
            dst[x] = ((sum + 128) >> 8) as u8;
        }
    }
}

/// A kernel error that the extractor's own checks should have ruled out.
fn internal(e: impl std::fmt::Display) -> WordsError {
    WordsError::InvalidParam {
        field: "frame",
        rule: e.to_string(),
    }
}

fn check_params(p: &OrbParams) -> Result<(), WordsError> {
    let bad = |field: &'static str, rule: &str| {
        Err(WordsError::InvalidParam {
            field,
            rule: rule.to_string(),
        })
    };
    if !(1..=5000).contains(&p.max_features) {
        return bad("max_features", "must be within 1..=5000");
    }
    if !(1..=4).contains(&p.levels) {
        return bad("levels", "must be within 1..=4");
    }
    if !(p.quality_level > 0.0 && p.quality_level <= 1.0) {
        return bad("quality_level", "must be within (0, 1]");
    }
    if !(p.min_distance_px.is_finite() && p.min_distance_px >= 0.0) {
        return bad("min_distance_px", "must be finite and ≥ 0");
    }
    Ok(())
}

/// Detector, border mask and corner quota of every level: level `l` gets `max_features` × its
/// share of the total area, at most twice the even share per grid cell.
fn level_states(pyramid: &Pyramid, p: &OrbParams) -> Result<Vec<LevelState>, WordsError> {
    let total: f64 = (0..p.levels).map(|l| 0.25f64.powi(l as i32)).sum();
    let mut out = Vec::with_capacity(p.levels);
    for (l, level) in pyramid.levels().iter().enumerate() {
        let (w, h) = (level.width(), level.height());
        let quota =
            ((p.max_features as f64 * 0.25f64.powi(l as i32) / total).round() as usize).max(1);
        let mut mask = vec![0u8; w * h];
        for y in BORDER_PX..h - BORDER_PX {
            mask[y * w + BORDER_PX..y * w + w - BORDER_PX].fill(1);
        }
        let per_cell = (2 * quota).div_ceil(GRID.0 * GRID.1);
        let params = HarrisParams {
            block_size: 7,
            k: 0.04,
            quality_level: p.quality_level,
            min_distance_px: p.min_distance_px,
            max_corners: quota,
            spread: Some(SpreadGrid {
                cols: GRID.0,
                rows: GRID.1,
                max_per_cell: per_cell,
            }),
        };
        out.push(LevelState {
            detector: CornerDetector::new(w, h).map_err(internal)?,
            frame_mask: vec![0; w * h],
            mask,
            integral: Integral::new(w, h),
            params,
        });
    }
    Ok(out)
}
