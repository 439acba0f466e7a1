//! Pose out: the robot's own pose in the map, on the robot, at its odometry's rate — through
//! link loss — for every output sink (the UDP datagrams of [`udp`], ROS 2 topics of [`ros2`]) from one
//! source: [`PoseTracker`] (pure) run by [`PoseOutput`] (the task that feeds it).
//!
//! # The correction (REP-105)
//!
//! The server's pose `S` (map frame, covariance `Σ_S`) is for the capture stamp `t_s` of one
//! observation. With the odometry `O(t)` (`odom → base_link`, interpolated at `t_s` from a short
//! history, [`OdomHistory`]), the correction of the odometry frame is
//!
//! ```text
//! C = map → odom = S ∘ O(t_s)⁻¹
//! ```
//!
//! and every odometry sample `O(t)` gives the pose `M(t) = C ∘ O(t) = S ∘ (O(t_s)⁻¹ ∘ O(t))`. Its
//! covariance starts at `Σ_S` and is carried over each odometry step `δ = O(t_{k−1})⁻¹ ∘ O(t_k)`
//! with the Jacobians of the composition, `Σ ← J_M Σ J_Mᵀ + J_δ Q_δ J_δᵀ`, where `Q_δ` is the noise
//! the odometry itself reports for that step (from its cumulative covariances, [`se2`]). Out of the
//! map it rests on nothing: the server's pose is always the origin of the growth.
//!
//! # The hand-over to a new server pose
//!
//! A new server pose gives a new correction `C'`. Compared at the newest odometry sample, the
//! jump is `e = M_published − C' ∘ O(t)` with `d² = eᵀ (Σ_published + Σ')⁻¹ e`:
//!
//! - `d² ≤ gate_chi2` (default 11.34, χ² with 3 degrees of freedom at 99 %): the new correction
//!   is taken at once — the jump is one the two covariances allow;
//! - beyond the gate: the published pose is blended from the old to the new over `blend_s`
//!   (default 1 s of odometry time), the offset `e` shrinking linearly to zero in x, y and θ (map
//!   frame, so nothing swings about the map's origin); the published covariance is the new one
//!   plus `r rᵀ` for the offset `r` still applied (the mean squared error of a pose that is `r`
//!   off). Server poses that arrive during the blend become its target without restarting it:
//!   the blend still ends on time.
//!
//! A pose for a different map is taken at once (nothing to blend between maps). Server poses are
//! used in stamp order; one older than the anchor is stale, one newer than the newest odometry
//! waits for the odometry to reach it, one older than the history is dropped.
//!
//! # Statuses ([`PoseStatus`])
//!
//! - `uninitialized`: no server pose with a pose yet (or the odometry was reset since);
//! - `link_lost`: no server pose for a capture stamp newer than `link_timeout_s` (odometry time):
//!   the link is down or the server stopped answering; the pose is dead reckoning;
//! - `lost`: the server itself says it has lost the robot;
//! - `tracking`: the link is up and the server's pose is `tracking` and at most `tracking_age_s`
//!   old;
//! - `dead_reckoning`: otherwise — the pose rests on odometry since an older or un-fixed server
//!   pose.

mod config;
mod history;
mod json;
mod publisher;
pub mod ros2;
pub mod se2;
mod start;
mod tracker;
pub mod udp;

#[cfg(test)]
mod tests;

pub use config::{FrameIds, PoseOutConfig};
pub use history::{MAX_SAMPLES, OdomHistory, OdomPose, STAMP_TOLERANCE_S};
pub use json::{PlanarJson, PoseDatagram, rfc3339};
pub use publisher::{
    FrameFeed, OdometrySourceKind, PoseOutput, frame_feed, odom_pose_of, odometry_of_observation,
    server_pose_of, spawn_live_feed,
};
pub use start::start;
pub use tracker::{OdomRefused, PoseTracker};

use asterism_model::Pose2;
use nalgebra::{Matrix3, Vector3};

/// The tracker's settings (`[pose_out]` in `edge.toml` gives them, [`PoseOutConfig`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseOutParams {
    /// A server pose at most this old (s, odometry time) that is `tracking` keeps the output
    /// `tracking`. Default 1.0.
    pub tracking_age_s: f64,
    /// No server pose for a stamp newer than this (s) makes the output `link_lost`. Default 3.0.
    pub link_timeout_s: f64,
    /// A hand-over beyond the gate is blended over this long (s; 0: always taken at once).
    /// Default 1.0.
    pub blend_s: f64,
    /// The hand-over gate on the squared Mahalanobis distance of the jump. Default 11.34.
    pub gate_chi2: f64,
    /// Odometry kept for server poses that arrive late (s). Default 30.0.
    pub history_s: f64,
    /// An odometry step longer than this (m) is a reset of the odometry. Default 5.0.
    pub max_step_m: f64,
}

impl Default for PoseOutParams {
    fn default() -> Self {
        Self {
            tracking_age_s: 1.0,
            link_timeout_s: 3.0,
            blend_s: 1.0,
            gate_chi2: 11.34,
            history_s: 30.0,
            max_step_m: 5.0,
        }
    }
}

/// The server's tracking status of a pose it sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ServerStatus {
    /// No pose yet.
    Uninitialized,
    /// A landmark fix was accepted recently.
    Tracking,
    /// On odometry alone since the last fix.
    DeadReckoning,
    /// The uncertainty grew too large or no fix came for too long.
    Lost,
}

impl ServerStatus {
    /// The name REST uses.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Uninitialized => "uninitialized",
            Self::Tracking => "tracking",
            Self::DeadReckoning => "dead_reckoning",
            Self::Lost => "lost",
        }
    }
}

/// One pose from the server, in plain values.
#[derive(Debug, Clone, PartialEq)]
pub struct ServerPose {
    /// The observation it includes.
    pub seq: u64,
    /// The map it is in.
    pub map_id: String,
    /// Capture stamp of that observation, UNIX-epoch s (the edge clock).
    pub stamp_s: f64,
    /// Pose in the map (m, m, rad).
    pub pose: Pose2,
    /// Its covariance over (x, y, θ) (m², m·rad, rad²).
    pub covariance: Matrix3<f64>,
    /// The server's status.
    pub status: ServerStatus,
    /// Seconds since the server's last accepted fix at `stamp_s`; `None` when there was none.
    pub last_fix_age_s: Option<f64>,
}

/// The status of a robot-side pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoseStatus {
    /// No correction yet.
    Uninitialized,
    /// The server's pose is recent and tracking.
    Tracking,
    /// Odometry since an older or un-fixed server pose.
    DeadReckoning,
    /// The server has lost the robot.
    Lost,
    /// No server pose for longer than the link timeout.
    LinkLost,
}

impl PoseStatus {
    /// The name in every output (the REST names plus `link_lost`).
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Uninitialized => "uninitialized",
            Self::Tracking => "tracking",
            Self::DeadReckoning => "dead_reckoning",
            Self::Lost => "lost",
            Self::LinkLost => "link_lost",
        }
    }
}

/// The pose in the map, when there is a correction.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimate {
    /// `map → base_link` (m, m, rad).
    pub pose: Pose2,
    /// Its covariance over (x, y, θ) (m², m·rad, rad²).
    pub covariance: Matrix3<f64>,
    /// `map → odom` consistent with `pose`: `pose ∘ odom⁻¹` (the correction itself outside a
    /// blend).
    pub map_to_odom: Pose2,
    /// Sequence number of the server pose this rests on.
    pub server_seq: u64,
    /// Its capture stamp, UNIX-epoch s.
    pub server_stamp_s: f64,
    /// Its status.
    pub server_status: ServerStatus,
    /// The map.
    pub map_id: String,
    /// Odometry time since that server pose, s.
    pub server_age_s: f64,
    /// Seconds since the server's last accepted fix, at this pose's stamp.
    pub last_fix_age_s: Option<f64>,
    /// Time left of a hand-over blend, s (0 when none).
    pub blend_remaining_s: f64,
}

/// One robot-side pose: produced for every odometry sample, the one source of every sink.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotPose {
    /// The odometry sample's time, UNIX-epoch s: the stamp of the data the pose rests on.
    pub stamp_s: f64,
    /// The odometry at that time, `odom → base_link` (m, m, rad).
    pub odom: Pose2,
    /// The status.
    pub status: PoseStatus,
    /// Whether the link to the server was open.
    pub link_connected: bool,
    /// The pose in the map; `None` while uninitialized.
    pub estimate: Option<Estimate>,
}

/// What a server pose did to the correction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Handover {
    /// The first correction (or the first on this map).
    Initialized,
    /// Taken at once: the jump was within the gate (its squared Mahalanobis distance).
    Taken {
        /// `d²` of the jump.
        mahalanobis2: f64,
    },
    /// Blended: the jump was beyond the gate, or a blend was in progress.
    Blending {
        /// `d²` of the jump.
        mahalanobis2: f64,
        /// The jump (published − new; m, m, rad).
        offset: Vector3<f64>,
    },
    /// Newer than the newest odometry: applied once the odometry reaches it.
    Pending,
    /// Not newer than the pose in use.
    Stale,
    /// Older than the odometry history: dropped.
    OutOfHistory,
    /// The server has no pose yet: nothing changes.
    Uninitialized,
    /// Not usable (why).
    Refused(&'static str),
}
