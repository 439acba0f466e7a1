//! What a robot actor publishes after every change: the latest pose, read by
//! REST through a `watch` channel without locks on the observation path.

use std::sync::Arc;

use asterism_model::Pose2;
use nalgebra::{Matrix3, Vector3};

use asterism_localize::filter::{StatusPolicy, TrackingStatus};

/// The latest estimate of one robot.
#[derive(Debug, Clone)]
pub struct PoseSnapshot {
    /// Map the pose is in.
    pub map_id: Arc<str>,
    /// Whether the filter has a pose at all.
    pub initialized: bool,
    /// Pose (x m, y m, θ rad) in the map frame.
    pub pose: Pose2,
    /// Covariance over (x, y, θ).
    pub cov: Matrix3<f64>,
    /// Capture time (edge clock) the estimate is valid at, UNIX-epoch ns.
    pub stamp_ns: Option<i64>,
    /// Server time when it was published, UNIX-epoch ns.
    pub published_ns: i64,
    /// Capture time of the last accepted landmark fix, UNIX-epoch ns.
    pub last_fix_ns: Option<i64>,
    /// Status when published.
    pub status: TrackingStatus,
    /// Sequence number of the last observation applied (0 before any).
    pub seq: u64,
    /// Landmarks identified in the last observation.
    pub landmarks_identified: u32,
    /// Their ids, each once.
    pub landmark_ids: Vec<String>,
    /// The last observation's landmark fix before fusion: (x m, y m, θ rad) and its covariance.
    pub fix: Option<(Vector3<f64>, Matrix3<f64>)>,
    /// Height of the last observation's identified LEDs above the camera, m.
    pub ceiling_height_m: Option<f64>,
    /// The room decision after the last observation with visual words.
    pub place: Option<crate::places::PlaceView>,
    /// The camera tilt learned from the robot's fixes (self-calibration on).
    pub tilt: Option<asterism_localize::locate::tilt::TiltEstimate>,
}

impl PoseSnapshot {
    /// The snapshot of a robot that has no pose yet.
    pub fn uninitialized(map_id: Arc<str>, now_ns: i64) -> Self {
        Self {
            map_id,
            initialized: false,
            pose: Pose2::default(),
            cov: Matrix3::zeros(),
            stamp_ns: None,
            published_ns: now_ns,
            last_fix_ns: None,
            status: TrackingStatus::Uninitialized,
            seq: 0,
            landmarks_identified: 0,
            landmark_ids: Vec::new(),
            fix: None,
            ceiling_height_m: None,
            place: None,
            tilt: None,
        }
    }

    /// Seconds since the last fix as of server time `now_ns`: the age at
    /// publication (edge clock) plus the time since publication (server clock),
    /// so clock offsets between edge and server cancel.
    pub fn last_fix_age_s(&self, now_ns: i64) -> Option<f64> {
        let fix = self.last_fix_ns?;
        let stamp = self.stamp_ns.unwrap_or(fix);
        let at_publication = (stamp - fix).max(0);
        let since = (now_ns - self.published_ns).max(0);
        Some(asterism_model::time::ns_to_s(at_publication + since))
    }

    /// Status as of server time `now_ns` (a robot that stopped streaming
    /// drops from tracking to dead reckoning, then lost).
    pub fn status_at(&self, policy: &StatusPolicy, now_ns: i64) -> TrackingStatus {
        if !self.initialized {
            return TrackingStatus::Uninitialized;
        }
        let aged = policy
            .classify(true, self.last_fix_age_s(now_ns), &self.cov)
            .0;
        // Time only makes a status worse: a pose restored at start stays
        // dead reckoning until a fix arrives, however recent its last fix.
        let rank = |s: TrackingStatus| match s {
            TrackingStatus::Tracking => 0,
            TrackingStatus::DeadReckoning => 1,
            TrackingStatus::Lost | TrackingStatus::Uninitialized => 2,
        };
        if rank(self.status) > rank(aged) {
            self.status
        } else {
            aged
        }
    }

    /// Covariance as 9 row-major values.
    pub fn covariance_row_major(&self) -> [f64; 9] {
        row_major(&self.cov)
    }
}

/// The 9 row-major values of a 3×3 matrix.
pub fn row_major(m: &Matrix3<f64>) -> [f64; 9] {
    std::array::from_fn(|k| m[(k / 3, k % 3)])
}

/// A 3×3 matrix from 9 row-major values.
pub fn matrix_from_row_major(v: &[f64; 9]) -> Matrix3<f64> {
    Matrix3::from_row_slice(v)
}
