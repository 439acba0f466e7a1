//! `[trigger]`: the IR trigger controller on a serial port, and how far its IR link reaches the
//! landmarks. The reach goes to the server in the hello: a landmark flashes only when the robot's
//! receiver lies in its downward IR cone, so the server takes lone LEDs and look-alike matches
//! only for landmarks the trigger can light, and a lamp beside a dark landmark is not misread as
//! its LED.

use asterism_model::SettingError;
use serde::Deserialize;

/// Longest IR range a robot may declare, metres.
pub const MAX_IR_RANGE_M: f64 = 100.0;

/// `[trigger]`: the IR trigger controller on a serial port.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TriggerConfig {
    /// Serial device, e.g. `/dev/ttyACM0`.
    pub device: String,
    /// Bit rate, bit/s.
    #[serde(default = "baud")]
    pub baud: u32,
    /// This robot's IR trigger code.
    pub robot_code: u16,
    /// Exposure the controller strobes, seconds.
    #[serde(default = "five_ms")]
    pub exposure_s: f64,
    /// Longest request-to-shutter exchange, milliseconds (1–1000).
    #[serde(default = "fifty")]
    pub timeout_ms: u64,
    /// Slant range of the IR link, metres, (0, 100]; with `ir_cone_half_angle_deg`, sent in the
    /// hello. Absent: the server takes every landmark in view as possibly lit.
    pub ir_range_m: Option<f64>,
    /// Half-angle of each landmark's downward IR cone, degrees, (0, 90].
    pub ir_cone_half_angle_deg: Option<f64>,
}

fn baud() -> u32 {
    115_200
}

fn five_ms() -> f64 {
    0.005
}

fn fifty() -> u64 {
    50
}

impl TriggerConfig {
    /// Checks every field; the error names it.
    pub fn validate(&self) -> Result<(), SettingError> {
        let (lo, hi) = (
            crate::trigger::MIN_EXPOSURE_S,
            crate::trigger::MAX_EXPOSURE_S,
        );
        SettingError::ensure(
            (lo..=hi).contains(&self.exposure_s),
            "trigger.exposure_s",
            format!("must be in [{lo}, {hi}] s"),
        )?;
        SettingError::ensure(
            (1..=1000).contains(&self.timeout_ms),
            "trigger.timeout_ms",
            "must be in [1, 1000]",
        )?;
        if let Some(r) = self.ir_range_m {
            SettingError::ensure(
                r.is_finite() && r > 0.0 && r <= MAX_IR_RANGE_M,
                "trigger.ir_range_m",
                format!("must be in (0, {MAX_IR_RANGE_M}] m (got {r})"),
            )?;
        }
        if let Some(a) = self.ir_cone_half_angle_deg {
            SettingError::ensure(
                a.is_finite() && a > 0.0 && a <= 90.0,
                "trigger.ir_cone_half_angle_deg",
                format!("must be in (0, 90] degrees (got {a})"),
            )?;
        }
        SettingError::ensure(
            self.ir_range_m.is_some() == self.ir_cone_half_angle_deg.is_some(),
            "trigger.ir_cone_half_angle_deg",
            "goes together with trigger.ir_range_m (the reach is both)",
        )
    }

    /// The hello's `ir_reach`, when both of its fields are set.
    pub fn ir_reach(&self) -> Option<asterism_proto::v1::IrReach> {
        Some(asterism_proto::v1::IrReach {
            range_m: self.ir_range_m?,
            cone_half_angle_rad: self.ir_cone_half_angle_deg?.to_radians(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = "device = \"/dev/ttyACM0\"\nrobot_code = 7\n";

    fn parse(extra: &str) -> TriggerConfig {
        toml::from_str(&format!("{BASE}{extra}")).unwrap()
    }

    #[test]
    fn the_reach_goes_in_the_hello_in_radians() {
        let t = parse("ir_range_m = 10.0\nir_cone_half_angle_deg = 60.0\n");
        t.validate().unwrap();
        let r = t.ir_reach().unwrap();
        assert_eq!(r.range_m, 10.0);
        assert!((r.cone_half_angle_rad - std::f64::consts::FRAC_PI_3).abs() < 1e-15);
        let none = parse("");
        none.validate().unwrap();
        assert!(none.ir_reach().is_none());
    }

    #[test]
    fn a_bad_or_half_reach_is_refused_by_name() {
        for (extra, field) in [
            (
                "ir_range_m = 0.0\nir_cone_half_angle_deg = 60.0\n",
                "trigger.ir_range_m",
            ),
            (
                "ir_range_m = 101.0\nir_cone_half_angle_deg = 60.0\n",
                "trigger.ir_range_m",
            ),
            (
                "ir_range_m = 5.0\nir_cone_half_angle_deg = 91.0\n",
                "trigger.ir_cone_half_angle_deg",
            ),
            ("ir_range_m = 5.0\n", "trigger.ir_cone_half_angle_deg"),
            ("exposure_s = 0.5\n", "trigger.exposure_s"),
        ] {
            let e = parse(extra).validate().unwrap_err();
            assert_eq!(e.field, field, "{extra}: {e}");
        }
    }
}
