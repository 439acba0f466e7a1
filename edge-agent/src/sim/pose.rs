//! Body-frame velocities of the simulated robot (REP-103: x forward, θ counter-clockwise); poses are
//! `asterism_model::Pose2`.

use asterism_model::Pose2;

/// A body-frame velocity: forward speed (m/s) and yaw rate (rad/s, CCW).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Twist {
    /// Forward speed v (m/s).
    pub v: f64,
    /// Yaw rate ω (rad/s).
    pub omega: f64,
}

impl Twist {
    /// The pose after moving from `pose` with this constant twist for `dt` seconds (negative dt
    /// goes back), along the exact arc a differential drive follows.
    pub fn integrate(&self, pose: &Pose2, dt: f64) -> Pose2 {
        pose.advance(self.v * dt, self.omega * dt)
    }
}
