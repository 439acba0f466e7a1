//! The robot-side pose's tests: hand-checked cases of the maths (`maths`), the hand-over and the
//! statuses (`handover`), and the task, the live feed and the UDP datagrams (`runtime`).

mod handover;
mod maths;
mod runtime;

use asterism_model::Pose2;
use nalgebra::Matrix3;

use super::{OdomPose, PoseOutParams, PoseTracker, ServerPose, ServerStatus};

/// An odometry sample at `t` (s) of pose `(x, y, θ)` with cumulative covariance `cov`.
pub fn odom(t: f64, x: f64, y: f64, theta: f64, cov: Matrix3<f64>) -> OdomPose {
    OdomPose {
        t_s: t,
        pose: Pose2::new(x, y, theta),
        cov,
    }
}

/// A server pose of observation `seq` on map `lab` at stamp `t` (s).
pub fn server(
    seq: u64,
    t: f64,
    pose: Pose2,
    cov: Matrix3<f64>,
    status: ServerStatus,
) -> ServerPose {
    ServerPose {
        seq,
        map_id: "lab".into(),
        stamp_s: t,
        pose,
        covariance: cov,
        status,
        last_fix_age_s: Some(0.0),
    }
}

/// A tracker with the default settings and the link up.
pub fn tracker() -> PoseTracker {
    tracker_with(PoseOutParams::default())
}

/// A tracker with `params` and the link up.
pub fn tracker_with(params: PoseOutParams) -> PoseTracker {
    let mut t = PoseTracker::new(params);
    t.set_link(true);
    t
}

/// Asserts two matrices agree entry by entry within `eps`.
pub fn assert_matrix(actual: &Matrix3<f64>, expected: &Matrix3<f64>, eps: f64) {
    let worst = (actual - expected).abs().max();
    assert!(worst <= eps, "got {actual:.10}expected {expected:.10}");
}

/// Asserts a pose within `eps` of `(x, y, θ)`.
pub fn assert_pose(p: &Pose2, x: f64, y: f64, theta: f64, eps: f64) {
    let d = (p.x - x)
        .abs()
        .max((p.y - y).abs())
        .max(asterism_model::wrap_angle(p.theta - theta).abs());
    assert!(d <= eps, "got {p:?}, expected ({x}, {y}, {theta})");
}
