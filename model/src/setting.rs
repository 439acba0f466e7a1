//! A configuration setting that breaks its rule, for every `validate()` of the server's and the
//! edge's settings.

use std::fmt::Display;
use std::ops::RangeInclusive;

/// One setting out of its rule: the setting's dotted path (`edge_link.heartbeat_timeout_s`) and
/// the rule, for people (`must be in 0.05..=3600 seconds`). Shown as `{field} {rule}`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{field} {rule}")]
pub struct SettingError {
    /// The setting's dotted path, as written in the configuration file.
    pub field: String,
    /// The rule it breaks, beginning with a verb (`must be …`).
    pub rule: String,
}

impl SettingError {
    /// A setting and the rule it breaks.
    pub fn new(field: impl Into<String>, rule: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            rule: rule.into(),
        }
    }

    /// `Ok` when `holds`; otherwise `field` breaking `rule`.
    pub fn ensure(holds: bool, field: &str, rule: impl Into<String>) -> Result<(), Self> {
        if holds {
            Ok(())
        } else {
            Err(Self::new(field, rule))
        }
    }

    /// `Ok` when `value` lies in `range` (NaN never does); otherwise the error states the range
    /// and `unit` (empty for none), e.g. `must be in 1..=3600 seconds`.
    pub fn in_range<T: PartialOrd + Display>(
        field: &str,
        value: T,
        range: RangeInclusive<T>,
        unit: &str,
    ) -> Result<(), Self> {
        if range.contains(&value) {
            return Ok(());
        }
        let unit = if unit.is_empty() {
            String::new()
        } else {
            format!(" {unit}")
        };
        Err(Self::new(
            field,
            format!("must be in {}..={}{unit}", range.start(), range.end()),
        ))
    }

    /// The same error under a parent section: `prefix.field`.
    pub fn within(self, prefix: &str) -> Self {
        Self::new(format!("{prefix}.{}", self.field), self.rule)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_range_names_the_setting_its_bounds_and_unit() {
        let e = SettingError::in_range("edge_link.max_ahead_s", 0.05, 0.1..=3600.0, "seconds")
            .unwrap_err();
        assert_eq!(e.field, "edge_link.max_ahead_s");
        assert_eq!(e.rule, "must be in 0.1..=3600 seconds");
        assert_eq!(
            e.to_string(),
            "edge_link.max_ahead_s must be in 0.1..=3600 seconds"
        );
        assert_eq!(
            SettingError::in_range("n", 0u32, 1..=9, "")
                .unwrap_err()
                .rule,
            "must be in 1..=9"
        );
    }

    #[test]
    fn the_bounds_are_inside_and_nan_is_out() {
        assert!(SettingError::in_range("x", 0.1, 0.1..=3600.0, "s").is_ok());
        assert!(SettingError::in_range("x", 3600.0, 0.1..=3600.0, "s").is_ok());
        assert!(SettingError::in_range("x", f64::NAN, 0.1..=3600.0, "s").is_err());
        assert!(SettingError::in_range("x", 3600.01, 0.1..=3600.0, "s").is_err());
    }

    #[test]
    fn ensure_is_the_rule_when_it_does_not_hold() {
        assert_eq!(SettingError::ensure(true, "a", "must hold"), Ok(()));
        assert_eq!(
            SettingError::ensure(false, "a.b", "must hold"),
            Err(SettingError::new("a.b", "must hold"))
        );
    }

    #[test]
    fn within_puts_the_section_in_front() {
        let e = SettingError::new("tf_topic", "must not be empty").within("pose_out.ros2");
        assert_eq!(e.to_string(), "pose_out.ros2.tf_topic must not be empty");
    }
}
