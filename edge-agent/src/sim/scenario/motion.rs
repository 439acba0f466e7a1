//! Scenario sections for the robot's path following and its wheel odometry.

use super::{ScenarioError, finite, in_range, invalid, non_negative, positive};
use serde::Deserialize;

/// How the robot steers between waypoints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SteeringMode {
    /// Turn in place towards the next waypoint, then drive straight to it (how the paper's wheelchair
    /// runs A-B-C-B-A).
    TurnThenDrive,
    /// Pure pursuit: drive at constant speed along a curvature towards a look-ahead point on the path;
    /// turns in place only when the target is more than 90° off the heading.
    Smooth,
}

/// `[robot]`: a differential-drive robot following waypoints.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Robot {
    /// Start pose `[x, y, θ]` (m, m, rad) in the map frame. Default `[0, 0, 0]`.
    pub start: [f64; 3],
    /// Waypoints `[[x, y], ...]` (m, map frame), visited in order. Default none: the robot stands still.
    pub waypoints: Vec<[f64; 2]>,
    /// Times the robot drives its waypoints, each lap from the last waypoint back to the first;
    /// 0 drives them until the run is stopped (a demo's robots). Default 1.
    pub laps: u32,
    /// Cruise speed (m/s). Default 0.5: a wheelchair at a slow walking pace.
    pub speed_m_per_s: f64,
    /// Turn rate when turning in place, and the limit otherwise (rad/s). Default 0.8.
    pub turn_rate_rad_per_s: f64,
    /// Steering mode. Default `turn_then_drive`.
    pub mode: SteeringMode,
    /// Pure-pursuit look-ahead distance (m), `smooth` mode only. Default 0.5.
    pub lookahead_m: f64,
    /// Distance (m) at which a waypoint counts as reached in `smooth` mode (`turn_then_drive` stops
    /// exactly on it). Default 0.01.
    pub goal_tolerance_m: f64,
    /// Wait at each waypoint (s), e.g. the person boarding at C. Default 0.
    pub pause_s: f64,
    /// Nominal wheel radius (m), the value the odometry believes. Default 0.3: a wheelchair's drive wheel.
    pub wheel_radius_m: f64,
    /// Nominal track width (m), wheel contact to wheel contact. Default 0.56.
    pub track_m: f64,
    /// Kinematic integration step (s). Default 0.001: the motor controller's 1 kHz loop.
    pub step_s: f64,
}

impl Default for Robot {
    fn default() -> Self {
        Self {
            start: [0.0, 0.0, 0.0],
            waypoints: Vec::new(),
            laps: 1,
            speed_m_per_s: 0.5,
            turn_rate_rad_per_s: 0.8,
            mode: SteeringMode::TurnThenDrive,
            lookahead_m: 0.5,
            goal_tolerance_m: 0.01,
            pause_s: 0.0,
            wheel_radius_m: 0.3,
            track_m: 0.56,
            step_s: 0.001,
        }
    }
}

impl Robot {
    pub(crate) fn validate(&self) -> Result<(), ScenarioError> {
        finite("robot.start", &self.start)?;
        for (i, w) in self.waypoints.iter().enumerate() {
            finite(&format!("robot.waypoints[{i}]"), w)?;
        }
        in_range("robot.speed_m_per_s", self.speed_m_per_s, 1e-3, 10.0)?;
        in_range(
            "robot.turn_rate_rad_per_s",
            self.turn_rate_rad_per_s,
            1e-3,
            20.0,
        )?;
        positive("robot.lookahead_m", self.lookahead_m)?;
        in_range("robot.goal_tolerance_m", self.goal_tolerance_m, 1e-4, 1.0)?;
        non_negative("robot.pause_s", self.pause_s)?;
        positive("robot.wheel_radius_m", self.wheel_radius_m)?;
        positive("robot.track_m", self.track_m)?;
        in_range("robot.step_s", self.step_s, 1e-5, 0.01)
    }
}

/// `[odometry]`: wheel encoders and the errors between the robot's real wheels and the nominal ones.
///
/// Systematic errors change the real robot (the wheels the ground sees); odometry integrates with the
/// nominal `robot.wheel_radius_m` and `robot.track_m`. Random errors are slip on each wheel.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Odometry {
    /// Encoder ticks per wheel revolution; 0 = ideal encoder (no quantization). Default 4096.
    pub ticks_per_rev: u32,
    /// Left wheel's real radius relative to nominal, minus 1 (fraction). Default 0.
    pub left_radius_error: f64,
    /// Right wheel's real radius relative to nominal, minus 1 (fraction). Default 0.
    pub right_radius_error: f64,
    /// Real track width relative to nominal, minus 1 (fraction). Default 0.
    pub track_error: f64,
    /// σ of each wheel's slip (m of ground distance the encoder does not see) after 1 m of that wheel's
    /// travel; grows with √distance (m/√m). Default 0.003.
    pub slip_sigma_m_per_sqrt_m: f64,
    /// Yaw the chassis makes per metre travelled without the encoders seeing it (rad/m, CCW positive):
    /// an occupant sitting off-centre drags the casters. Default 0.
    pub load_yaw_bias_rad_per_m: f64,
    /// The covariance's allowance for systematic errors the robot does not know; defaults in
    /// [`OdometryAllowance`].
    pub allowance: OdometryAllowance,
}

impl Default for Odometry {
    fn default() -> Self {
        Self {
            ticks_per_rev: 4096,
            left_radius_error: 0.0,
            right_radius_error: 0.0,
            track_error: 0.0,
            slip_sigma_m_per_sqrt_m: 0.003,
            load_yaw_bias_rad_per_m: 0.0,
            allowance: OdometryAllowance::default(),
        }
    }
}

impl Odometry {
    pub(crate) fn validate(&self) -> Result<(), ScenarioError> {
        if self.ticks_per_rev > 10_000_000 {
            return Err(invalid(
                "odometry.ticks_per_rev",
                "must be at most 10 000 000",
            ));
        }
        in_range(
            "odometry.left_radius_error",
            self.left_radius_error,
            -0.2,
            0.2,
        )?;
        in_range(
            "odometry.right_radius_error",
            self.right_radius_error,
            -0.2,
            0.2,
        )?;
        in_range("odometry.track_error", self.track_error, -0.2, 0.2)?;
        in_range(
            "odometry.slip_sigma_m_per_sqrt_m",
            self.slip_sigma_m_per_sqrt_m,
            0.0,
            0.5,
        )?;
        in_range(
            "odometry.load_yaw_bias_rad_per_m",
            self.load_yaw_bias_rad_per_m,
            -0.5,
            0.5,
        )?;
        self.allowance.validate()
    }
}

/// `[odometry.allowance]`: 1-σ sizes of the systematic errors a calibrated robot still has. The
/// covariance carries them through the exact sensitivity of the pose to each (they grow with distance,
/// not with its square root). They are independent of the true errors above, so the covariance does not
/// peek at the simulation's truth.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OdometryAllowance {
    /// σ of each wheel's radius error (fraction). Default 0.002: tyre wear and pressure after calibration.
    pub radius_sigma: f64,
    /// σ of the track-width error (fraction). Default 0.005: tyre contact patch width.
    pub track_sigma: f64,
    /// σ of the unseen yaw bias (rad/m). Default 0.005: a load shifted off-centre.
    pub yaw_bias_sigma_rad_per_m: f64,
}

impl Default for OdometryAllowance {
    fn default() -> Self {
        Self {
            radius_sigma: 0.002,
            track_sigma: 0.005,
            yaw_bias_sigma_rad_per_m: 0.005,
        }
    }
}

impl OdometryAllowance {
    pub(crate) fn validate(&self) -> Result<(), ScenarioError> {
        in_range(
            "odometry.allowance.radius_sigma",
            self.radius_sigma,
            0.0,
            0.2,
        )?;
        in_range("odometry.allowance.track_sigma", self.track_sigma, 0.0, 0.2)?;
        in_range(
            "odometry.allowance.yaw_bias_sigma_rad_per_m",
            self.yaw_bias_sigma_rad_per_m,
            0.0,
            0.5,
        )
    }
}
