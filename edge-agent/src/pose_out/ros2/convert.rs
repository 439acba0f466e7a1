//! Robot-side poses to ROS 2 messages and ROS 2 messages to the edge's own values: plain
//! functions, no DDS.
//!
//! # Covariance layout
//!
//! The edge's covariance is 3×3 over (x, y, θ); ROS's is 6×6 row-major over (x, y, z, roll,
//! pitch, yaw). x and y keep their rows and columns (0, 1), θ is yaw (5): entry `(i, j)` of the
//! 3×3 goes to `(k(i), k(j))` with `k = [0, 1, 5]`. z, roll and pitch are not estimated: their
//! variances are [`UNKNOWN_VARIANCE`] (large, so that a 3-D fuser never takes the robot's height
//! or tilt as known; AMCL writes 0 there), their cross terms 0.

use asterism_model::Pose2;
use nalgebra::Matrix3;

use super::msgs::{
    Covariance6, DiagnosticArray, DiagnosticStatus, Header, KeyValue, Odometry, Point, Pose,
    PoseWithCovariance, PoseWithCovarianceStamped, Quaternion, TfMessage, Time, Transform,
    TransformStamped,
};
use crate::agent::OdomSample;
use crate::agent::imu::{ImuSample, MAX_TILT_RAD};
use crate::pose_out::{FrameIds, PoseStatus, RobotPose};

/// The variance of z, roll and pitch in every published covariance (m², rad²).
pub const UNKNOWN_VARIANCE: f64 = 1.0e6;
/// Where the edge's x, y, θ sit among ROS's (x, y, z, roll, pitch, yaw).
const PLANAR: [usize; 3] = [0, 1, 5];

/// The ROS time of a UNIX-epoch time in seconds: whole seconds and the fraction rounded to the
/// nanosecond (split before scaling, so no precision of the fraction is lost); clamped to the
/// `i32` seconds ROS has, 0 for a non-finite time.
pub fn ros_time(t_s: f64) -> Time {
    if !t_s.is_finite() {
        return Time::default();
    }
    let whole = t_s.floor();
    let mut nanosec = ((t_s - whole) * 1e9).round();
    let mut sec = whole.clamp(f64::from(i32::MIN), f64::from(i32::MAX));
    if nanosec >= 1e9 {
        nanosec -= 1e9;
        sec += 1.0;
    }
    Time {
        sec: sec.min(f64::from(i32::MAX)) as i32,
        nanosec: nanosec as u32,
    }
}

/// Seconds since the UNIX epoch of a ROS time.
pub fn seconds(t: Time) -> f64 {
    f64::from(t.sec) + f64::from(t.nanosec) * 1e-9
}

/// The rotation by `theta` (rad, counter-clockwise) about z: `(0, 0, sin θ/2, cos θ/2)`.
pub fn yaw_quaternion(theta: f64) -> Quaternion {
    let (s, c) = (0.5 * theta).sin_cos();
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: s,
        w: c,
    }
}

/// The yaw (rad, in (−π, π]) of a quaternion, of any norm: the heading of its x axis projected
/// on the floor; `None` for a zero or non-finite quaternion.
pub fn yaw(q: &Quaternion) -> Option<f64> {
    let n2 = q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w;
    if !(n2.is_finite() && n2 > 1e-12) {
        return None;
    }
    let siny = 2.0 * (q.w * q.z + q.x * q.y);
    let cosy = n2 - 2.0 * (q.y * q.y + q.z * q.z);
    Some(asterism_model::wrap_angle(siny.atan2(cosy)))
}

/// The 6×6 of a 3×3 (x, y, θ) covariance (see the module doc).
pub fn covariance6(c: &Matrix3<f64>) -> Covariance6 {
    let mut out = [0.0; 36];
    for k in [2, 3, 4] {
        out[k * 6 + k] = UNKNOWN_VARIANCE;
    }
    for (i, &ri) in PLANAR.iter().enumerate() {
        for (j, &rj) in PLANAR.iter().enumerate() {
            out[ri * 6 + rj] = c[(i, j)];
        }
    }
    Covariance6(out)
}

/// The (x, y, θ) 3×3 of a 6×6 covariance.
pub fn covariance3(c: &Covariance6) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| c.0[PLANAR[i] * 6 + PLANAR[j]])
}

/// A planar pose as a ROS pose (z = 0).
pub fn ros_pose(p: Pose2) -> Pose {
    Pose {
        position: Point {
            x: p.x,
            y: p.y,
            z: 0.0,
        },
        orientation: yaw_quaternion(p.theta),
    }
}

/// The pose message of a robot-side pose: `map → base_link` stamped with its odometry sample's
/// time, in the map frame; `None` while uninitialized.
pub fn pose_message(pose: &RobotPose, frames: &FrameIds) -> Option<PoseWithCovarianceStamped> {
    let e = pose.estimate.as_ref()?;
    Some(PoseWithCovarianceStamped {
        header: Header {
            stamp: ros_time(pose.stamp_s),
            frame_id: frames.map.clone(),
        },
        pose: PoseWithCovariance {
            pose: ros_pose(e.pose),
            covariance: covariance6(&e.covariance),
        },
    })
}

/// The `/tf` message of a robot-side pose: `map → odom`, dated `tolerance_s` after the odometry
/// sample (see `transform_tolerance_s`); `None` while uninitialized.
pub fn tf_message(pose: &RobotPose, frames: &FrameIds, tolerance_s: f64) -> Option<TfMessage> {
    let e = pose.estimate.as_ref()?;
    let c = ros_pose(e.map_to_odom);
    Some(TfMessage {
        transforms: vec![TransformStamped {
            header: Header {
                stamp: ros_time(pose.stamp_s + tolerance_s),
                frame_id: frames.map.clone(),
            },
            child_frame_id: frames.odom.clone(),
            transform: Transform {
                translation: c.position,
                rotation: c.orientation,
            },
        }],
    })
}

/// Slack on odometry stamps compared in [`tf_due`] (s): a UNIX-epoch time in an `f64` is exact
/// to about 0.24 µs, so 50 ms after a stamp may compute as a hair under.
const STAMP_EPSILON_S: f64 = 1e-6;
/// How far `map → odom` may move (m in x or y, rad in θ) and still count as the same correction
/// in [`tf_due`]: far above the rounding of `pose ∘ odom⁻¹`, which is recomputed at every sample
/// (10⁻¹⁴ m at 100 m), and far below anything a TF lookup could show.
const CORRECTION_EPSILON: f64 = 1e-9;

/// The last `map → odom` sent on `/tf`: the odometry stamp of the pose it came with (UNIX-epoch
/// s; the message is dated `tolerance_s` later), the correction and the map.
#[derive(Debug, Clone, PartialEq)]
pub struct TfSent {
    /// The odometry stamp, s.
    pub stamp_s: f64,
    /// The correction sent (m, m, rad).
    pub map_to_odom: Pose2,
    /// The map.
    pub map_id: String,
}

impl TfSent {
    /// What `pose` would send (`None` while uninitialized).
    pub fn of(pose: &RobotPose) -> Option<Self> {
        let e = pose.estimate.as_ref()?;
        Some(Self {
            stamp_s: pose.stamp_s,
            map_to_odom: e.map_to_odom,
            map_id: e.map_id.clone(),
        })
    }
}

/// Whether `pose` is to carry a new `map → odom`, as AMCL publishes it: whenever the correction
/// changes (a new server pose, each sample of a hand-over blend and the sample that ends it, a
/// map change) and otherwise re-dated once half of `tolerance_s` has passed since `last`
/// (odometry time), so a lookup at the newest odometry always finds a transform dated ahead of
/// it. So the newest `map → odom` sent at or before any pose's stamp composed with that pose's
/// `odom → base_link` is the pose on the topic. A stamp going back (a restarted odometry) sends
/// one at once.
pub fn tf_due(pose: &RobotPose, last: Option<&TfSent>, tolerance_s: f64) -> bool {
    let Some(e) = &pose.estimate else {
        return false;
    };
    let Some(last) = last else {
        return true;
    };
    let (c, l) = (e.map_to_odom, last.map_to_odom);
    let moved = (c.x - l.x).abs() > CORRECTION_EPSILON
        || (c.y - l.y).abs() > CORRECTION_EPSILON
        || asterism_model::wrap_angle(c.theta - l.theta).abs() > CORRECTION_EPSILON;
    moved
        || e.map_id != last.map_id
        || pose.stamp_s < last.stamp_s
        || pose.stamp_s - last.stamp_s >= 0.5 * tolerance_s - STAMP_EPSILON_S
}

/// The diagnostic level of a status: OK while tracking, ERROR when lost (by the server or the
/// link), WARN otherwise.
pub fn level(status: PoseStatus) -> u8 {
    match status {
        PoseStatus::Tracking => DiagnosticStatus::OK,
        PoseStatus::Lost | PoseStatus::LinkLost => DiagnosticStatus::ERROR,
        PoseStatus::Uninitialized | PoseStatus::DeadReckoning => DiagnosticStatus::WARN,
    }
}

/// The `/diagnostics` message of a robot-side pose of robot `robot_id`: one status named
/// `asterism: <robot_id> localization` with the link and localization state as key/values
/// (units in the keys where not SI).
pub fn diagnostics_message(pose: &RobotPose, robot_id: &str) -> DiagnosticArray {
    let kv = |key: &str, value: String| KeyValue {
        key: key.into(),
        value,
    };
    let mut values = vec![
        kv("status", pose.status.as_str().into()),
        kv("link_connected", pose.link_connected.to_string()),
    ];
    if let Some(e) = &pose.estimate {
        values.extend([
            kv("map_id", e.map_id.clone()),
            kv("x_m", format!("{:.4}", e.pose.x)),
            kv("y_m", format!("{:.4}", e.pose.y)),
            kv("theta_rad", format!("{:.5}", e.pose.theta)),
            kv(
                "sigma_xy_m",
                format!(
                    "{:.4}",
                    (0.5 * (e.covariance[(0, 0)] + e.covariance[(1, 1)])).sqrt()
                ),
            ),
            kv("server_status", e.server_status.as_str().into()),
            kv("server_seq", e.server_seq.to_string()),
            kv("server_age_s", format!("{:.3}", e.server_age_s)),
            kv(
                "last_fix_age_s",
                e.last_fix_age_s
                    .map_or("none".into(), |a| format!("{a:.3}")),
            ),
            kv("blend_remaining_s", format!("{:.3}", e.blend_remaining_s)),
        ]);
    }
    DiagnosticArray {
        header: Header {
            stamp: ros_time(pose.stamp_s),
            frame_id: String::new(),
        },
        status: vec![DiagnosticStatus {
            level: level(pose.status),
            name: format!("asterism: {robot_id} localization"),
            message: pose.status.as_str().into(),
            hardware_id: robot_id.into(),
            values,
        }],
    }
}

/// The odometry sample of a `nav_msgs/Odometry`: its stamp, its pose (x, y, yaw of the
/// orientation) and the variances of x, y and yaw from its pose covariance (taken as the
/// cumulative covariance of the odometry, as the edge's other sources give it); the error says
/// what is wrong.
pub fn odom_sample(m: &Odometry) -> Result<OdomSample, &'static str> {
    let p = &m.pose.pose;
    let theta = yaw(&p.orientation).ok_or("orientation is not a rotation")?;
    let c = &m.pose.covariance.0;
    let sample = OdomSample {
        t_s: seconds(m.header.stamp),
        pose: [p.position.x, p.position.y, theta],
        var: [c[0], c[7], c[35]],
    };
    if !(sample.pose.iter().all(|v| v.is_finite()) && sample.t_s > 0.0) {
        return Err("position or stamp is not finite and positive");
    }
    if !sample.var.iter().all(|v| v.is_finite() && *v >= 0.0) {
        return Err("pose covariance has a negative or non-finite variance of x, y or yaw");
    }
    Ok(sample)
}

/// The roll and pitch sample of a `sensor_msgs/Imu`: its stamp and the roll and pitch of its
/// orientation (REP-103, `R = Rz(yaw) Ry(pitch) Rx(roll)`, any norm); the error says what is
/// wrong (an orientation the IMU marks as absent with `orientation_covariance[0] = -1`, no
/// rotation, a tilt beyond ±0.5 rad).
pub fn imu_sample(m: &super::msgs::Imu) -> Result<ImuSample, &'static str> {
    if m.orientation_covariance[0] == -1.0 {
        return Err("the IMU gives no orientation (orientation_covariance[0] = -1)");
    }
    let q = &m.orientation;
    let n = (q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w).sqrt();
    if !(n.is_finite() && n > 1e-6) {
        return Err("orientation is not a rotation");
    }
    let (x, y, z, w) = (q.x / n, q.y / n, q.z / n, q.w / n);
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    let t_s = seconds(m.header.stamp);
    if t_s <= 0.0 {
        return Err("stamp is not a positive time");
    }
    if roll.abs() > MAX_TILT_RAD || pitch.abs() > MAX_TILT_RAD {
        return Err("roll or pitch beyond ±0.5 rad");
    }
    Ok(ImuSample {
        t_s,
        roll_rad: roll,
        pitch_rad: pitch,
    })
}

/// An operator's pose, as the server's REST API takes it (`POST /v1/robots/{id}/pose`).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct OperatorPose {
    /// Map-frame x, m.
    pub x: f64,
    /// Map-frame y, m.
    pub y: f64,
    /// Heading, rad.
    pub theta: f64,
    /// Covariance over (x, y, θ), row-major; absent when the message's is all zero (the
    /// server's defaults then).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub covariance: Option<[f64; 9]>,
}

/// The operator's pose of an `/initialpose` message: it must be in the map frame (`map_frame`,
/// or an empty frame id); the error says why not.
pub fn operator_pose(
    m: &PoseWithCovarianceStamped,
    map_frame: &str,
) -> Result<OperatorPose, String> {
    let frame = m.header.frame_id.trim_start_matches('/');
    if !frame.is_empty() && frame != map_frame {
        return Err(format!(
            "frame `{}` is not the map frame `{map_frame}` (pose_out.map_frame)",
            m.header.frame_id
        ));
    }
    let p = &m.pose.pose;
    let theta = yaw(&p.orientation).ok_or("orientation is not a rotation")?;
    if !(p.position.x.is_finite() && p.position.y.is_finite()) {
        return Err("position is not finite".into());
    }
    let c = covariance3(&m.pose.covariance);
    let covariance = (c.iter().any(|v| *v != 0.0)).then(|| {
        let mut out = [0.0; 9];
        for (k, v) in out.iter_mut().enumerate() {
            *v = c[(k / 3, k % 3)];
        }
        out
    });
    Ok(OperatorPose {
        x: p.position.x,
        y: p.position.y,
        theta,
        covariance,
    })
}
