//! The error type of [`super::estimate_motion`] and [`super::three_roi_motion`].

use std::fmt;

use super::Roi;

/// Why a motion could not be estimated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MotionError {
    /// Fewer point pairs than needed.
    TooFewPoints {
        /// Pairs given.
        got: usize,
        /// Pairs needed.
        need: usize,
    },
    /// `src` and `dst` (or, in the three-ROI method, `prev_px` and `next_px`) differ in length.
    LengthMismatch {
        /// Length of the first slice.
        src: usize,
        /// Length of the second slice.
        dst: usize,
    },
    /// The pair at this index contains NaN or an infinity.
    NonFinite {
        /// Index of the offending pair.
        index: usize,
    },
    /// The points (or the inliers) lie nearly on a line or on one spot.
    DegenerateGeometry {
        /// Narrow-axis RMS spread, m.
        spread_m: f64,
        /// The configured minimum, m.
        min_spread_m: f64,
    },
    /// No minimal sample had two well-separated, distance-consistent points.
    NoValidSample {
        /// Samples tried.
        tried: usize,
    },
    /// The best consensus is too small.
    TooFewInliers {
        /// Inliers of the best model.
        inliers: usize,
        /// Pairs given.
        total: usize,
        /// Required count: `max(min_inliers, ⌈min_inlier_ratio · total⌉)`.
        need: usize,
    },
    /// A three-ROI region holds fewer tracked points than required.
    EmptyRoi {
        /// The region.
        roi: Roi,
        /// Points in it.
        points: usize,
        /// Points required.
        need: usize,
    },
    /// A parameter (named) is out of its valid range.
    InvalidParam(&'static str),
}

impl fmt::Display for MotionError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::TooFewPoints { got, need } => {
                write!(f, "too few point pairs: {got} given, {need} needed")
            }
            Self::LengthMismatch { src, dst } => {
                write!(f, "point lists differ in length: {src} vs {dst}")
            }
            Self::NonFinite { index } => write!(f, "point pair {index} is not finite"),
            Self::DegenerateGeometry {
                spread_m,
                min_spread_m,
            } => write!(
                f,
                "degenerate geometry: narrow-axis spread {spread_m} m below {min_spread_m} m"
            ),
            Self::NoValidSample { tried } => {
                write!(f, "no valid 2-point sample in {tried} tries")
            }
            Self::TooFewInliers {
                inliers,
                total,
                need,
            } => write!(f, "too few inliers: {inliers} of {total}, {need} needed"),
            Self::EmptyRoi { roi, points, need } => {
                write!(f, "{roi:?} ROI has {points} points, {need} needed")
            }
            Self::InvalidParam(name) => write!(f, "parameter {name} is out of range"),
        }
    }
}

impl std::error::Error for MotionError {}
