//! Filter, identification and plausibility settings of the robot actors
//! (the `[filter]` section of the configuration).

use asterism_model::SettingError;
use serde::{Deserialize, Serialize};

use asterism_localize::filter::{EkfParams, RelocalizerParams, StatusPolicy};
use asterism_localize::locate::IdentifyParams;

/// Settings shared by every robot actor.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FilterConfig {
    /// Fastest a robot can drive, m/s; faster odometry increments are refused
    /// as jumps.
    pub max_speed_m_s: f64,
    /// Fastest a robot can turn, rad/s.
    pub max_turn_rate_rad_s: f64,
    /// Slack added to the jump limits for one frame: metres.
    pub jump_slack_m: f64,
    /// Slack added to the jump limits for one frame: radians.
    pub jump_slack_rad: f64,
    /// Consecutive consistent fixes that disagree with the filter before it
    /// relocalizes (a kidnapped robot).
    pub relocalize_after_fixes: usize,
    /// A robot is `tracking` while its last fix is younger than this, seconds.
    pub tracking_timeout_s: f64,
    /// A robot is `lost` when no fix came for this long, seconds.
    pub lost_after_s: f64,
    /// … or when its position standard deviation exceeds this, metres.
    pub lost_sigma_m: f64,
    /// Standard deviation given to an operator's pose when none is sent, m.
    pub operator_sigma_m: f64,
    /// Standard deviation given to an operator's heading when none is sent, rad.
    pub operator_sigma_rad: f64,
    /// Minimum process noise per metre driven, m²/m (odometry covariances are
    /// often optimistic).
    pub min_process_var_per_m: f64,
    /// Minimum process noise of the heading per radian turned, rad²/rad.
    pub min_process_var_per_rad: f64,
    /// One-σ angular error common to all bearings of a frame (residual mount tilt, rocking,
    /// residual calibration), rad: it moves a fix by the ceiling distance times it.
    pub fix_common_sigma_rad: f64,
    /// One-σ survey error of an LED's map position, per axis, m.
    pub fix_survey_sigma_m: f64,
    /// Consecutive fixes a common error is shared by: its share of a fix's covariance is counted
    /// this many times when the filter fuses the fix (≥ 1). Not used with `fix_bias_considered`.
    pub fix_correlated_fixes: f64,
    /// Carry the fixes' shared error (calibration residual, survey) in each robot's filter as a
    /// considered bias (Schmidt–Kalman, `filter::Ekf::update_pose_biased`) instead of counting it
    /// `fix_correlated_fixes` times. Off by default: its covariance is honest (the EKF's NEES
    /// falls ×2–13 on every suite), but on a moving robot it trusts a stretch's fixes to share
    /// one error and follows new fixes more slowly, so some drives lose accuracy.
    pub fix_bias_considered: bool,
    /// How far a robot drives before its fixes' shared error is another, m: the considered bias
    /// decays by e⁻¹ over this distance.
    pub fix_bias_correlation_m: f64,
    /// The same for turning on the spot, rad.
    pub fix_bias_correlation_rad: f64,
    /// Learn each robot's residual camera tilt from its own fixes and correct its bearings by it
    /// (`locate::tilt`). On by default: each frame's scale is eliminated with its pose before it
    /// teaches the tilt, so a focal-length error no longer passes for one, and over the
    /// calibration sweep (lens, mount, ceiling, error size, with and without an IMU) learning it
    /// never leaves the fixes more than 5 % worse (worst ×0.99) and helps most cases.
    pub self_calibration: bool,
}

impl Default for FilterConfig {
    fn default() -> Self {
        let ekf = EkfParams::default();
        let status = StatusPolicy::default();
        Self {
            max_speed_m_s: 3.0,
            max_turn_rate_rad_s: 2.0 * std::f64::consts::PI,
            jump_slack_m: 0.05,
            jump_slack_rad: 0.1,
            relocalize_after_fixes: 3,
            tracking_timeout_s: status.tracking_max_fix_age_s,
            lost_after_s: status.lost_fix_age_s,
            lost_sigma_m: status.lost_position_std_m,
            operator_sigma_m: 0.5,
            operator_sigma_rad: 0.2,
            min_process_var_per_m: ekf.min_var_s_per_m,
            min_process_var_per_rad: ekf.min_var_omega_per_rad,
            fix_common_sigma_rad: 0.003,
            fix_survey_sigma_m: 0.003,
            fix_correlated_fixes: 10.0,
            fix_bias_considered: false,
            fix_bias_correlation_m: ekf.bias_correlation_m,
            fix_bias_correlation_rad: ekf.bias_correlation_rad,
            self_calibration: true,
        }
    }
}

impl FilterConfig {
    /// Checks every setting; the error names the first one out of range.
    pub fn validate(&self) -> Result<(), SettingError> {
        self.validate_signs()?;
        if !(self.fix_correlated_fixes.is_finite()
            && (1.0..=1000.0).contains(&self.fix_correlated_fixes))
        {
            return Err(SettingError::new(
                "filter.fix_correlated_fixes",
                "must be in [1, 1000]",
            ));
        }
        for (name, v, hi) in [
            (
                "fix_bias_correlation_m",
                self.fix_bias_correlation_m,
                1000.0,
            ),
            (
                "fix_bias_correlation_rad",
                self.fix_bias_correlation_rad,
                100.0,
            ),
        ] {
            if !(v.is_finite() && (0.01..=hi).contains(&v)) {
                return Err(SettingError::new(
                    format!("filter.{name}"),
                    format!("must be in [0.01, {hi}] (got {v})"),
                ));
            }
        }
        if self.fix_common_sigma_rad > 0.1 {
            return Err(SettingError::new(
                "filter.fix_common_sigma_rad",
                "must be ≤ 0.1 rad",
            ));
        }
        if self.fix_survey_sigma_m > 1.0 {
            return Err(SettingError::new(
                "filter.fix_survey_sigma_m",
                "must be ≤ 1 m",
            ));
        }
        if self.relocalize_after_fixes < 2 {
            return Err(SettingError::new(
                "filter.relocalize_after_fixes",
                "must be ≥ 2",
            ));
        }
        if self.lost_after_s < self.tracking_timeout_s {
            return Err(SettingError::new(
                "filter.lost_after_s",
                "must not be shorter than filter.tracking_timeout_s",
            ));
        }
        self.ekf_params()
            .validate()
            .map_err(|e| SettingError::new("filter", e.to_string()))?;
        self.relocalizer_params()
            .validate()
            .map_err(|e| SettingError::new("filter", e.to_string()))?;
        Ok(())
    }

    /// The settings that must be finite and positive, or finite and not negative.
    fn validate_signs(&self) -> Result<(), SettingError> {
        let positive = [
            ("max_speed_m_s", self.max_speed_m_s),
            ("max_turn_rate_rad_s", self.max_turn_rate_rad_s),
            ("tracking_timeout_s", self.tracking_timeout_s),
            ("lost_after_s", self.lost_after_s),
            ("lost_sigma_m", self.lost_sigma_m),
            ("operator_sigma_m", self.operator_sigma_m),
            ("operator_sigma_rad", self.operator_sigma_rad),
        ];
        let non_negative = [
            ("jump_slack_m", self.jump_slack_m),
            ("jump_slack_rad", self.jump_slack_rad),
            ("min_process_var_per_m", self.min_process_var_per_m),
            ("min_process_var_per_rad", self.min_process_var_per_rad),
            ("fix_common_sigma_rad", self.fix_common_sigma_rad),
            ("fix_survey_sigma_m", self.fix_survey_sigma_m),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(SettingError::new(
                    format!("filter.{name}"),
                    format!("must be a finite number > 0 (got {v})"),
                ));
            }
        }
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(SettingError::new(
                    format!("filter.{name}"),
                    format!("must be a finite number ≥ 0 (got {v})"),
                ));
            }
        }
        Ok(())
    }

    /// The EKF parameters these settings imply.
    pub fn ekf_params(&self) -> EkfParams {
        EkfParams {
            min_var_s_per_m: self.min_process_var_per_m,
            min_var_lateral_per_m: self.min_process_var_per_m,
            min_var_omega_per_rad: self.min_process_var_per_rad,
            bias_correlation_m: self.fix_bias_correlation_m,
            bias_correlation_rad: self.fix_bias_correlation_rad,
            ..EkfParams::default()
        }
    }

    /// The status policy these settings imply.
    pub fn status_policy(&self) -> StatusPolicy {
        StatusPolicy {
            tracking_max_fix_age_s: self.tracking_timeout_s,
            lost_fix_age_s: self.lost_after_s,
            lost_position_std_m: self.lost_sigma_m,
        }
    }

    /// Relocalization parameters.
    pub fn relocalizer_params(&self) -> RelocalizerParams {
        RelocalizerParams {
            consistent_fixes: self.relocalize_after_fixes,
            ..RelocalizerParams::default()
        }
    }

    /// How a robot's camera tilt is learned (its rocking and the map's survey σ are set per
    /// stream and map); `None` with self-calibration off.
    pub fn tilt_params(&self) -> Option<asterism_localize::locate::tilt::TiltParams> {
        self.self_calibration
            .then(|| asterism_localize::locate::tilt::TiltParams {
                survey_sigma_m: self.fix_survey_sigma_m,
                ..Default::default()
            })
    }

    /// The error sources a fix's solver does not see.
    pub fn fix_errors(&self) -> asterism_localize::filter::FixErrors {
        asterism_localize::filter::FixErrors {
            common_sigma_rad: self.fix_common_sigma_rad,
            survey_sigma_m: self.fix_survey_sigma_m,
            correlated_fixes: self.fix_correlated_fixes,
            considered: self.fix_bias_considered,
            rocking_sigma_rad: 0.0,
            rocking_fixes: 1.0,
        }
    }

    /// Identification parameters.
    pub fn identify_params(&self) -> IdentifyParams {
        IdentifyParams::default()
    }
}
