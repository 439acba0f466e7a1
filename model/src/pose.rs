//! Planar poses in the map or odometry frame (REP-103: x, y on the floor, θ counter-clockwise from
//! the frame's x axis, wrapped to (−π, π]).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};

/// Wraps an angle (rad) to (−π, π]. A non-finite input gives NaN.
///
/// `wrap_angle(π) == π` and `wrap_angle(−π) == π`, so every heading has exactly one representation.
pub fn wrap_angle(a: f64) -> f64 {
    if !a.is_finite() {
        return f64::NAN;
    }
    // r ∈ [0, 2π)
    let r = a.rem_euclid(TAU);
    if r > PI { r - TAU } else { r }
}

/// A planar pose: position (m) and heading θ (rad, CCW from the frame's x axis).
///
/// [`Pose2::new`] wraps θ; the fields are public, so a pose built field by field keeps the θ it
/// was given (the filter's state, for one, is wrapped by the filter).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Pose2 {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// Heading θ (rad).
    pub theta: f64,
}

impl Pose2 {
    /// A pose from x, y (m) and θ (rad, wrapped to (−π, π]).
    pub fn new(x: f64, y: f64, theta: f64) -> Self {
        Self {
            x,
            y,
            theta: wrap_angle(theta),
        }
    }

    /// The pose from a state vector `[x, y, θ]` (θ wrapped).
    pub fn from_vector(v: &Vector3<f64>) -> Self {
        Self::new(v.x, v.y, v.z)
    }

    /// The state vector `[x, y, θ]`.
    pub fn to_vector(&self) -> Vector3<f64> {
        Vector3::new(self.x, self.y, self.theta)
    }

    /// Whether x, y and θ are all finite.
    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.theta.is_finite()
    }

    /// Moves along an exact circular arc of length `ds` (m) turning by `dtheta` (rad), as a
    /// differential drive does when both wheel speeds are constant over the step.
    pub fn advance(&self, ds: f64, dtheta: f64) -> Pose2 {
        let (x, y) = if dtheta.abs() < 1e-9 {
            let h = self.theta + 0.5 * dtheta;
            (self.x + ds * h.cos(), self.y + ds * h.sin())
        } else {
            let r = ds / dtheta;
            let t1 = self.theta + dtheta;
            (
                self.x + r * (t1.sin() - self.theta.sin()),
                self.y - r * (t1.cos() - self.theta.cos()),
            )
        };
        Pose2::new(x, y, self.theta + dtheta)
    }

    /// This pose expressed in the frame whose origin is `origin` (origin⁻¹ ∘ self).
    pub fn relative_to(&self, origin: &Pose2) -> Pose2 {
        let (s, c) = origin.theta.sin_cos();
        let dx = self.x - origin.x;
        let dy = self.y - origin.y;
        Pose2::new(c * dx + s * dy, -s * dx + c * dy, self.theta - origin.theta)
    }

    /// `other` (given in this pose's frame) expressed in this pose's parent frame (self ∘ other).
    pub fn compose(&self, other: &Pose2) -> Pose2 {
        let (s, c) = self.theta.sin_cos();
        Pose2::new(
            self.x + c * other.x - s * other.y,
            self.y + s * other.x + c * other.y,
            self.theta + other.theta,
        )
    }
}

impl std::fmt::Display for Pose2 {
    /// `(x m, y m, θ rad)` with millimetre and milliradian precision.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "({:.3} m, {:.3} m, {:.3} rad)",
            self.x, self.y, self.theta
        )
    }
}

impl From<Vector3<f64>> for Pose2 {
    fn from(v: Vector3<f64>) -> Self {
        Self::from_vector(&v)
    }
}

impl From<Pose2> for Vector3<f64> {
    fn from(p: Pose2) -> Self {
        p.to_vector()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn wrap_angle_hand_cases() {
        assert_eq!(wrap_angle(0.0), 0.0);
        assert_eq!(wrap_angle(PI), PI);
        assert_eq!(wrap_angle(-PI), PI);
        assert_relative_eq!(wrap_angle(3.0 * PI / 2.0), -PI / 2.0, epsilon = 1e-12);
        assert_relative_eq!(wrap_angle(-3.0 * PI / 2.0), PI / 2.0, epsilon = 1e-12);
        assert_relative_eq!(wrap_angle(7.0 * TAU + 0.25), 0.25, epsilon = 1e-9);
        assert!(wrap_angle(f64::NAN).is_nan());
        assert!(wrap_angle(f64::INFINITY).is_nan());
    }

    #[test]
    fn compose_and_relative_to_are_inverse() {
        let origin = Pose2::new(1.0, 2.0, PI / 2.0);
        let step = Pose2::new(1.0, 0.0, 0.0);
        let moved = origin.compose(&step);
        // Facing +y, one metre forward is one metre up in y.
        assert_relative_eq!(moved.x, 1.0, epsilon = 1e-12);
        assert_relative_eq!(moved.y, 3.0, epsilon = 1e-12);
        let back = moved.relative_to(&origin);
        assert_relative_eq!(back.x, 1.0, epsilon = 1e-12);
        assert_relative_eq!(back.y, 0.0, epsilon = 1e-12);
        assert_relative_eq!(back.theta, 0.0, epsilon = 1e-12);
    }

    #[test]
    fn advance_on_a_quarter_circle() {
        // An arc of radius 1 m turning by π/2 from the origin facing +x ends at (1, 1) facing +y.
        let p = Pose2::default().advance(PI / 2.0, PI / 2.0);
        assert_relative_eq!(p.x, 1.0, epsilon = 1e-12);
        assert_relative_eq!(p.y, 1.0, epsilon = 1e-12);
        assert_relative_eq!(p.theta, PI / 2.0, epsilon = 1e-12);
    }

    #[test]
    fn display_gives_units() {
        assert_eq!(
            Pose2::new(1.0, -2.5, 0.25).to_string(),
            "(1.000 m, -2.500 m, 0.250 rad)"
        );
    }

    #[test]
    fn vector_round_trip_wraps_theta() {
        let p = Pose2::from(Vector3::new(1.0, -2.0, 3.0 * PI));
        assert_relative_eq!(p.theta, PI, epsilon = 1e-12);
        assert_eq!(Vector3::from(p), Vector3::new(1.0, -2.0, p.theta));
    }
}
