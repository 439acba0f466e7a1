//! Per-robot pose filter: an extended Kalman filter over the planar pose (x, y, θ) in the map frame.
//!
//! This module is pure maths over nalgebra types: it knows nothing of transport, storage or time
//! sources. A wrapper feeds it, in time order, odometry increments ([`MotionInput`]) and landmark
//! fixes (full poses from the pose solver, or single LEDs), and reads back the state, its covariance
//! and a [`TrackingStatus`].
//!
//! Conventions (see `DESIGN.md`): SI units (metres, radians); the map frame has x, y on the floor and z
//! up; the robot base frame has x forward and y left; θ is counter-clockwise from the map's x axis,
//! wrapped to (−π, π] by `asterism_model::wrap_angle`.
//!
//! Sources: the motion model, its Jacobians and the update equations follow Rusdinar & Kim,
//! "Vision-Based Indoor Localization Using Artificial Landmarks and Natural Features on the Ceiling
//! with Optical Flow and a Kalman Filter" (eqs. 11, 14–23); the landmark fixes follow the SCL paper
//! (§3–4), whose EKF fuses dead reckoning with landmark observations.

mod covariance;
mod ekf;
mod fix_errors;
mod fuse;
mod linalg;
mod motion;
mod relocalize;
mod status;

#[cfg(test)]
mod tests;

use nalgebra::{SMatrix, SVector};

pub use covariance::{CovarianceError, check_covariance};
pub use ekf::{Ekf, EkfParams, UpdateOutcome};
pub use fix_errors::{DeclaredErrors, FixErrors, off_axis_shape};
pub use fuse::{DEFAULT_FUSION_GATE, FusionOutcome};
pub use motion::{MotionInput, MotionParams, OdomReading};
pub use relocalize::{Relocalizer, RelocalizerParams};
pub use status::{StatusPolicy, TrackingStatus, deviation_range_m, localization_score};

/// Filter state `[x, y, θ]ᵀ` in the map frame: metres, metres, radians (θ wrapped to (−π, π]).
pub type State = SVector<f64, 3>;

/// Covariance of a [`State`]: 3×3, rows and columns ordered as [`StateIndex`]; m², m·rad, rad².
pub type Cov = SMatrix<f64, 3, 3>;

/// Names of the components of a [`State`] (and of the rows and columns of a [`Cov`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub(crate) enum StateIndex {
    /// Position along the map's x axis, m.
    X = 0,
    /// Position along the map's y axis, m.
    Y = 1,
    /// Heading, counter-clockwise from the map's x axis, rad.
    Theta = 2,
}

impl StateIndex {
    /// The index of this component in a [`State`] or a row/column of a [`Cov`].
    pub const fn idx(self) -> usize {
        self as usize
    }
}

/// Why the filter refused an input or a configuration. The filter's state is untouched whenever one
/// of these is returned.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum FilterError {
    /// An input (named) contained NaN or an infinity.
    #[error("{0} is not finite")]
    NonFinite(&'static str),
    /// The innovation covariance S = H P Hᵀ + R is not positive definite, so S⁻¹ does not exist.
    #[error("innovation covariance is not invertible")]
    SingularInnovation,
    /// Two consecutive odometry readings are further apart than [`MotionParams::max_step_m`]:
    /// the odometry was most likely reset, so the increment is meaningless.
    #[error("odometry step of {distance_m} m exceeds the limit of {limit_m} m")]
    StepTooLarge {
        /// Distance between the two readings, m.
        distance_m: f64,
        /// The configured limit, m.
        limit_m: f64,
    },
    /// A parameter (named) is out of its valid range.
    #[error("parameter {0} is out of range")]
    InvalidParam(&'static str),
}
