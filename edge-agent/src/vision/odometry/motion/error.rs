//! The error type of [`super::estimate_motion`] and [`super::three_roi_motion`].

use super::Roi;

/// Why a motion could not be estimated.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum MotionError {
    /// Fewer point pairs than needed.
    #[error("too few point pairs: {got} given, {need} needed")]
    TooFewPoints {
        /// Pairs given.
        got: usize,
        /// Pairs needed.
        need: usize,
    },
    /// `src` and `dst` (or, in the three-ROI method, `prev_px` and `next_px`) differ in length.
    #[error("point lists differ in length: {src} vs {dst}")]
    LengthMismatch {
        /// Length of the first slice.
        src: usize,
        /// Length of the second slice.
        dst: usize,
    },
    /// The pair at this index contains NaN or an infinity.
    #[error("point pair {index} is not finite")]
    NonFinite {
        /// Index of the offending pair.
        index: usize,
    },
    /// The points (or the inliers) lie nearly on a line or on one spot.
    #[error("degenerate geometry: narrow-axis spread {spread_m} m below {min_spread_m} m")]
    DegenerateGeometry {
        /// Narrow-axis RMS spread, m.
        spread_m: f64,
        /// The configured minimum, m.
        min_spread_m: f64,
    },
    /// No minimal sample had two well-separated, distance-consistent points.
    #[error("no valid 2-point sample in {tried} tries")]
    NoValidSample {
        /// Samples tried.
        tried: usize,
    },
    /// The best consensus is too small.
    #[error("too few inliers: {inliers} of {total}, {need} needed")]
    TooFewInliers {
        /// Inliers of the best model.
        inliers: usize,
        /// Pairs given.
        total: usize,
        /// Required count: `max(min_inliers, ⌈min_inlier_ratio · total⌉)`.
        need: usize,
    },
    /// A three-ROI region holds fewer tracked points than required.
    #[error("{roi:?} ROI has {points} points, {need} needed")]
    EmptyRoi {
        /// The region.
        roi: Roi,
        /// Points in it.
        points: usize,
        /// Points required.
        need: usize,
    },
    /// A parameter (named) is out of its valid range.
    #[error("parameter {0} is out of range")]
    InvalidParam(&'static str),
}
