//! The JSON document of one robot-side pose: what a UDP datagram carries (docs/robot.md lists
//! every field). The fields the server's REST pose has keep its names and units.

use serde::{Deserialize, Serialize};
use time::OffsetDateTime;
use time::format_description::well_known::Rfc3339;

use super::{FrameIds, RobotPose};

/// A planar pose: metres, metres, radians.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlanarJson {
    /// x, m.
    pub x: f64,
    /// y, m.
    pub y: f64,
    /// θ, rad, counter-clockwise, in (−π, π].
    pub theta: f64,
}

impl From<asterism_model::Pose2> for PlanarJson {
    fn from(p: asterism_model::Pose2) -> Self {
        Self {
            x: p.x,
            y: p.y,
            theta: p.theta,
        }
    }
}

/// One robot-side pose as JSON.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseDatagram {
    /// The robot's id.
    pub robot_id: String,
    /// The map the pose is in (null while uninitialized).
    pub map_id: Option<String>,
    /// Map-frame x of `base_link`, m (null while uninitialized).
    pub x: Option<f64>,
    /// Map-frame y, m.
    pub y: Option<f64>,
    /// Heading, rad, counter-clockwise from the map's x axis, in (−π, π].
    pub theta: Option<f64>,
    /// Covariance over (x, y, θ), 3×3 row-major (m², m·rad, rad²).
    pub covariance: Option<[f64; 9]>,
    /// The odometry sample's time the pose is valid at (edge clock), RFC 3339.
    pub stamp: Option<String>,
    /// The same time, nanoseconds since the UNIX epoch.
    pub stamp_ns: i64,
    /// `uninitialized`, `tracking`, `dead_reckoning`, `lost` or `link_lost`.
    pub status: String,
    /// Seconds since the server's last accepted landmark fix, at `stamp` (null if none).
    pub last_fix_age_s: Option<f64>,
    /// Sequence number of the observation whose server pose this rests on (0 before any).
    pub seq: u64,
    /// The frame of x, y, θ (`map`).
    pub frame_id: String,
    /// The robot's frame (`base_link`).
    pub child_frame_id: String,
    /// The odometry frame (`odom`).
    pub odom_frame_id: String,
    /// The odometry at `stamp`: `odom → base_link`.
    pub odom: PlanarJson,
    /// The correction `map → odom` (pose ∘ odom⁻¹; null while uninitialized).
    pub map_to_odom: Option<PlanarJson>,
    /// Capture time of the server pose this rests on, RFC 3339 (null before any).
    pub server_stamp: Option<String>,
    /// That server pose's own status (REST's names).
    pub server_status: Option<String>,
    /// Odometry time since that server pose, s.
    pub server_age_s: Option<f64>,
    /// Whether the link to the server was open.
    pub link_connected: bool,
    /// Time left of a hand-over blend, s (0 when none).
    pub blend_remaining_s: f64,
    /// Which odometry the pose is carried by: `wheels` or `visual`.
    pub odometry: String,
}

/// RFC 3339 in UTC of a UNIX-epoch time in nanoseconds.
pub fn rfc3339(ns: i64) -> Option<String> {
    OffsetDateTime::from_unix_timestamp_nanos(i128::from(ns))
        .ok()?
        .format(&Rfc3339)
        .ok()
}

impl PoseDatagram {
    /// The document of `pose` for robot `robot_id` with these frame ids, carried by `odometry`.
    pub fn new(robot_id: &str, frames: &FrameIds, odometry: &str, pose: &RobotPose) -> Self {
        let e = pose.estimate.as_ref();
        let stamp_ns = asterism_model::time::s_to_ns(pose.stamp_s);
        let server_ns = e.map(|e| asterism_model::time::s_to_ns(e.server_stamp_s));
        Self {
            robot_id: robot_id.to_owned(),
            map_id: e.map(|e| e.map_id.clone()),
            x: e.map(|e| e.pose.x),
            y: e.map(|e| e.pose.y),
            theta: e.map(|e| e.pose.theta),
            covariance: e.map(|e| {
                let c = &e.covariance;
                std::array::from_fn(|k| c[(k / 3, k % 3)])
            }),
            stamp: rfc3339(stamp_ns),
            stamp_ns,
            status: pose.status.as_str().to_owned(),
            last_fix_age_s: e.and_then(|e| e.last_fix_age_s),
            seq: e.map_or(0, |e| e.server_seq),
            frame_id: frames.map.clone(),
            child_frame_id: frames.base.clone(),
            odom_frame_id: frames.odom.clone(),
            odom: pose.odom.into(),
            map_to_odom: e.map(|e| e.map_to_odom.into()),
            server_stamp: server_ns.and_then(rfc3339),
            server_status: e.map(|e| e.server_status.as_str().to_owned()),
            server_age_s: e.map(|e| e.server_age_s),
            link_connected: pose.link_connected,
            blend_remaining_s: e.map_or(0.0, |e| e.blend_remaining_s),
            odometry: odometry.to_owned(),
        }
    }
}
