//! Visual words for place recognition: the edge half of the TF-IDF room recognizer.
//!
//! This follows the precategorizer of the TF-IDF place-recognition paper (§2): *attention windows*
//! are chosen by saliency — intensity contrast, sharp colour changes and changes of edge
//! orientation — and a feature vector of those properties is extracted from each window. The
//! server clusters feature vectors into a vocabulary tree (hierarchical k-means); the edge
//! downloads that [`Vocabulary`], [quantizes](Vocabulary::quantize) every feature to a leaf
//! ("word") and sends the [word counts](word_counts) of a frame. The server scores the
//! counts against each room with TF-IDF.
//!
//! Pixel convention (as in the rest of `vision`): origin at the *centre* of the top-left pixel,
//! x to the right, y down.
//!
//! # Attention windows and saliency
//!
//! Square windows of [`WordParams::window_px`] pixels are laid on a grid with a step of
//! [`WordParams::stride_px`]. Each window gets a dimensionless saliency in `[0, 1]`:
//!
//! `saliency = (C + K + O) / 3` with
//! - `C`, intensity contrast: `2·σ(luma)`, luma in `[0, 1]` (σ ≤ 0.5, so `C ∈ [0, 1]`);
//! - `K`, colour change: `√2·σ(chromaticity)`, the spread of the `(r, g)` chromaticity
//!   (`r = R/(R+G+B)`) weighted by each pixel's `R+G+B`, so dark, noisy pixels hardly count;
//! - `O`, change of edge orientation: `(1 − R)·min(1, edge_density / EDGE_DENSITY_REF)`, where `R`
//!   is the mean resultant length of the doubled gradient angle `2θ` over edge pixels, weighted by
//!   gradient magnitude (`R = 1` for one straight edge at any angle, `R ≈ 0` for crossings, corners
//!   and clutter), and the edge-density factor keeps a few stray edge pixels from scoring.
//!
//! A window is kept when its saliency is at least [`WordParams::min_saliency`] and no 8-neighbour
//! on the grid is more salient (non-maximum suppression; ties go to the earlier window in raster
//! order); the [`WordParams::max_windows`] most salient survive.
//!
//! # Descriptor layout ([`DESCRIPTOR_DIM`] = 24, every component roughly in `[0, 1]`)
//!
//! | index | component |
//! |---|---|
//! | 0 | mean luma (`0.299R + 0.587G + 0.114B`, divided by 255) |
//! | 1 | intensity contrast `C` = 2·σ(luma) |
//! | 2, 3 | mean chromaticity `r`, `g` (intensity-weighted: `ΣR/Σ(R+G+B)`, `ΣG/Σ(R+G+B)`; grey = 1/3) |
//! | 4 | colour change `K` = √2·σ(chromaticity) |
//! | 5–12 | 8-bin gradient-orientation histogram over `[0, π)` (π/8 bins, linear soft binning), weighted by gradient magnitude, edge pixels only, sums to 1 (all 0 without edges), **relative to the dominant orientation**: bin 0 is centred on it, bin k on it + k·π/8 |
//! | 13 | edge density: fraction of pixels with `|∇luma| ≥ EDGE_THRESHOLD` |
//! | 14 | orientation dispersion `1 − R` (0 without edges) |
//! | 15–18 | **radial layout**: mean luma of the centre disc, the inner ring, the outer ring and the corners, split at [`RING_EDGES`] (radius over half the window side) |
//! | 19 | layout range: brightest minus darkest of 15–18 |
//! | 20 | saturated fraction: pixels with a channel ≥ [`SATURATED_DN`] (lamps and LEDs are part of a room's signature, so they are described, not masked) |
//! | 21 | dark fraction: pixels with luma < [`DARK_LUMA`] (vent grilles, dead fittings) |
//! | 22 | mean gradient magnitude ×4, clipped to 1 (luma per pixel) |
//! | 23 | luma range: brightest minus darkest pixel |
//!
//! # Rotation tolerance
//!
//! A robot turns under the ceiling, so a fixture must give the same word at any heading. Every
//! component is a rotation-invariant statistic except the orientation histogram and the spatial
//! layout, and those two are made invariant:
//! - the histogram is taken *relative to the dominant orientation*, found as the peak of a fine
//!   32-bin histogram (π/32 bins) refined by parabolic interpolation — like SIFT's keypoint
//!   orientation — rather than shifting the coarse bins by whole bins, which would jump by up to
//!   half a bin (11°) of energy between neighbours;
//! - the layout is *radial* (centre, rings, corners around the window centre) instead of
//!   quadrants: a quadrant ring rotated brightest-first is exact only for quarter turns, while
//!   the radial profile does not depend on the heading at all.
//!
//! Quarter turns (90°, 180°, 270°) then give the same descriptor up to rounding; other angles leave a
//! residual from the pixel grid, the window grid and the fine binning (measured on a rendered
//! lamp/vent/disc fixture turned by 10°–135°: 0.05–0.14 in L2, against ≈ 0.5 to an unrelated
//! patch; the tests require < 0.2). The window *grid* itself is
//! fixed in the image, so a fixture's position within its window still changes as the robot turns;
//! the vocabulary's clusters have to absorb that.

mod extract;
pub mod orb;
mod quantize;
mod window;

pub use asterism_model::vocab::Vocabulary;
pub use extract::FeatureExtractor;
pub use orb::{BinaryFeature, OrbExtractor, OrbParams};
pub use quantize::{
    FeatureKind, WordExtractor, binary_word_counts, check_vocabulary, load_vocabulary, word_counts,
};

/// Number of components of a [`Feature::descriptor`] (layout in the module docs).
pub const DESCRIPTOR_DIM: usize = 24;

/// Number of gradient-orientation histogram bins over `[0, π)`, each π/8 wide.
pub const ORIENTATION_BINS: usize = 8;

/// Index of the first orientation-histogram bin in a descriptor.
pub const HIST_START: usize = 5;

/// Radii (as fractions of half the window side) that split a window into its centre disc, inner
/// ring, outer ring and corners for the radial layout (descriptor 15–18); the four parts cover
/// roughly equal areas (0.79, 0.98, 1.37 and 0.86 × (side/2)²).
pub const RING_EDGES: [f32; 3] = [0.5, 0.75, 1.0];

/// Smallest luma gradient (luma units of `[0, 1]` per pixel; central difference of the luma smoothed
/// by a 3 × 3 binomial kernel) that makes a pixel an edge pixel: ≈ 5 DN/px, about 6 σ of the
/// smoothed gradient of 2 DN read noise; an 18 DN T-bar edge peaks at 3/8 × 18 ≈ 6.8 DN/px.
pub const EDGE_THRESHOLD: f32 = 0.02;

/// Edge density at which the orientation-change term reaches full weight (fraction of pixels):
/// two crossing 3-pixel bars fill about a quarter of a 32-pixel window with edge pixels.
pub const EDGE_DENSITY_REF: f32 = 0.25;

/// A channel value (DN, 8-bit) at or above which a pixel counts as saturated (lamp, LED).
pub const SATURATED_DN: u8 = 250;

/// Luma (in `[0, 1]`) below which a pixel counts as dark (vent grilles, failed lamps).
pub const DARK_LUMA: f32 = 0.06;

/// Why a feature extractor or a vocabulary was refused. Each variant names the offending field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WordsError {
    /// An input buffer does not have the length the image size needs.
    #[error("buffer `{field}` has {got} bytes, expected {expected}")]
    BufferSize {
        /// Which buffer (`rgb`).
        field: &'static str,
        /// Bytes expected (`width·height·3`).
        expected: usize,
        /// Bytes given.
        got: usize,
    },
    /// A parameter or image dimension is out of its allowed range.
    #[error("invalid parameter `{field}`: {rule}")]
    InvalidParam {
        /// Name of the parameter (`window_px`, `width`, ...).
        field: &'static str,
        /// The rule it broke.
        rule: String,
    },
    /// The vocabulary document breaks a rule; `field` is its path (`nodes[12].children[1]`).
    #[error("vocabulary field `{field}`: {rule}")]
    Vocabulary {
        /// Path of the field in the JSON document.
        field: String,
        /// The rule it broke.
        rule: String,
    },
    /// The vocabulary JSON did not parse.
    #[error("vocabulary JSON: {0}")]
    Json(String),
}

/// Parameters of the attention windows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WordParams {
    /// Side of a square attention window (px). Default 32: at 2.5 m below a ceiling with a 400 px
    /// focal length, 20 cm of ceiling — a lamp end, a vent corner, a tile crossing. At least 4.
    pub window_px: usize,
    /// Grid step between windows (px). Default 16: half a window, so every fixture falls well
    /// inside some window. At least 1.
    pub stride_px: usize,
    /// Most windows kept per frame, the most salient first. Default 200.
    pub max_windows: usize,
    /// Least saliency a window needs (dimensionless, in `[0, 1]`; see the module docs). Default
    /// 0.05: on synthetic 40 DN tiles with 2 DN noise a flat tile scores ≈ 0.005 and a single
    /// straight T-bar ≈ 0.02, while tile crossings (≈ 0.3), lamp edges (≈ 0.26) and vent corners
    /// (≈ 0.2) pass.
    pub min_saliency: f32,
}

impl Default for WordParams {
    fn default() -> Self {
        Self {
            window_px: 32,
            stride_px: 16,
            max_windows: 200,
            min_saliency: 0.05,
        }
    }
}

/// One attention window and its feature vector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Feature {
    /// Window centre x (px; pixel-centre convention, x right).
    pub x_px: f32,
    /// Window centre y (px; pixel-centre convention, y down).
    pub y_px: f32,
    /// Saliency (dimensionless, `[0, 1]`; see the module docs).
    pub saliency: f32,
    /// Feature vector (layout in the module docs), each component roughly in `[0, 1]`.
    pub descriptor: [f32; DESCRIPTOR_DIM],
}

#[cfg(test)]
mod tests;
