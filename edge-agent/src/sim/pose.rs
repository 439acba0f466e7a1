//! Planar poses and twists in the map or odometry frame (REP-103: x, y on the floor, θ CCW).

use std::f64::consts::PI;

/// Wraps an angle (rad) to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let w = a.rem_euclid(2.0 * PI);
    if w > PI { w - 2.0 * PI } else { w }
}

/// A planar pose: position (m) and heading θ (rad, CCW from the frame's x axis, in (−π, π]).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Pose {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// Heading θ (rad).
    pub theta: f64,
}

/// A body-frame velocity: forward speed (m/s) and yaw rate (rad/s, CCW).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Twist {
    /// Forward speed v (m/s).
    pub v: f64,
    /// Yaw rate ω (rad/s).
    pub omega: f64,
}

impl Pose {
    /// A pose from x, y (m) and θ (rad, wrapped).
    pub fn new(x: f64, y: f64, theta: f64) -> Self {
        Self {
            x,
            y,
            theta: wrap_angle(theta),
        }
    }

    /// Moves along an exact circular arc of length `ds` (m) turning by `dtheta` (rad), as a
    /// differential drive does when both wheel speeds are constant over the step.
    pub fn advance(&self, ds: f64, dtheta: f64) -> Pose {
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
        Pose::new(x, y, self.theta + dtheta)
    }

    /// This pose expressed in the frame whose origin is `origin` (origin⁻¹ ∘ self).
    pub fn relative_to(&self, origin: &Pose) -> Pose {
        let (s, c) = origin.theta.sin_cos();
        let dx = self.x - origin.x;
        let dy = self.y - origin.y;
        Pose::new(c * dx + s * dy, -s * dx + c * dy, self.theta - origin.theta)
    }

    /// `other` (given in this pose's frame) expressed in this pose's parent frame (self ∘ other).
    pub fn compose(&self, other: &Pose) -> Pose {
        let (s, c) = self.theta.sin_cos();
        Pose::new(
            self.x + c * other.x - s * other.y,
            self.y + s * other.x + c * other.y,
            self.theta + other.theta,
        )
    }

    /// The pose after moving with a constant twist for `dt` seconds (negative dt goes back).
    pub fn integrate(&self, twist: &Twist, dt: f64) -> Pose {
        self.advance(twist.v * dt, twist.omega * dt)
    }
}
