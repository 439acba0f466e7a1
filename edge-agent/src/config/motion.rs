//! `[motion]`: how fast this robot can move. Sent in the hello, so the server's odometry jump
//! check holds this robot to its own limits instead of the fleet-wide `[filter]` ones: a fast
//! robot's real motion is not refused as a jump, and a slow one's glitches are.

use asterism_model::SettingError;
use serde::Deserialize;

/// Largest top speed (m/s) or turn rate (rad/s) a robot may declare.
pub const MAX_DECLARED: f64 = 100.0;

/// `[motion]`: the robot's own limits; either absent keeps the server's `[filter]` value.
#[derive(Debug, Clone, Copy, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotionConfig {
    /// Fastest the robot drives, m/s, (0, 100].
    pub max_speed_m_s: Option<f64>,
    /// Fastest the robot turns, rad/s, (0, 100].
    pub max_turn_rate_rad_s: Option<f64>,
}

impl MotionConfig {
    /// Checks both limits; the error names the field.
    pub fn validate(&self) -> Result<(), SettingError> {
        for (field, v) in [
            ("motion.max_speed_m_s", self.max_speed_m_s),
            ("motion.max_turn_rate_rad_s", self.max_turn_rate_rad_s),
        ] {
            if let Some(v) = v {
                SettingError::ensure(
                    v.is_finite() && v > 0.0 && v <= MAX_DECLARED,
                    field,
                    format!("must be in (0, {MAX_DECLARED}] (got {v})"),
                )?;
            }
        }
        Ok(())
    }

    /// The hello's `motion_limits` (0 for a limit not given: the server's default).
    pub fn message(&self) -> asterism_proto::v1::MotionLimits {
        asterism_proto::v1::MotionLimits {
            max_speed_m_s: self.max_speed_m_s.unwrap_or(0.0),
            max_turn_rate_rad_s: self.max_turn_rate_rad_s.unwrap_or(0.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits_are_checked_and_absent_ones_are_sent_as_zero() {
        let m: MotionConfig = toml::from_str("max_speed_m_s = 8.0").unwrap();
        m.validate().unwrap();
        let msg = m.message();
        assert_eq!((msg.max_speed_m_s, msg.max_turn_rate_rad_s), (8.0, 0.0));
        for bad in ["max_speed_m_s = 0.0", "max_turn_rate_rad_s = 101.0"] {
            let m: MotionConfig = toml::from_str(bad).unwrap();
            let field = bad.split(' ').next().unwrap();
            let e = m.validate().unwrap_err();
            assert_eq!(e.field, format!("motion.{field}"), "{e}");
        }
        assert!(toml::from_str::<MotionConfig>("top_speed = 3.0").is_err());
    }
}
