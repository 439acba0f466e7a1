//! `[pose_out]` in `edge.toml`: where the robot-side pose goes and how it behaves on link loss.
//!
//! ```toml
//! [pose_out]
//! udp = "127.0.0.1:9870"       # send each pose as one JSON datagram here (none without it)
//! tracking_age_s = 1.0         # a tracking server pose at most this old keeps `tracking` (0.01–60 s)
//! link_timeout_s = 3.0         # no server pose this long: `link_lost` (0.1–600 s, ≥ tracking_age_s)
//! blend_s = 1.0                # a hand-over beyond the gate is blended over this long (0–30 s)
//! gate_chi2 = 11.34            # the gate on the jump's squared Mahalanobis distance (0.1–1000)
//! history_s = 30.0             # odometry kept for late server poses (1–300 s)
//! map_frame = "map"            # frame ids carried in every pose
//! odom_frame = "odom"
//! base_frame = "base_link"
//!
//! [pose_out.ros2]              # ROS 2 topics and /tf (the section turns them on; `ros2::Ros2Config`)
//! ```

use std::net::SocketAddr;

use asterism_model::SettingError;
use serde::Deserialize;

use super::PoseOutParams;

/// Longest frame id, characters.
pub const MAX_FRAME_ID: usize = 64;

/// The `[pose_out]` section (every field optional).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PoseOutConfig {
    /// Where to send each pose as a JSON datagram; none are sent without it.
    pub udp: Option<SocketAddr>,
    /// See [`PoseOutParams::tracking_age_s`].
    pub tracking_age_s: f64,
    /// See [`PoseOutParams::link_timeout_s`].
    pub link_timeout_s: f64,
    /// See [`PoseOutParams::blend_s`].
    pub blend_s: f64,
    /// See [`PoseOutParams::gate_chi2`].
    pub gate_chi2: f64,
    /// See [`PoseOutParams::history_s`].
    pub history_s: f64,
    /// The map frame's id.
    pub map_frame: String,
    /// The odometry frame's id.
    pub odom_frame: String,
    /// The robot's base frame id.
    pub base_frame: String,
    /// ROS 2 topics (`[pose_out.ros2]`); none without the section.
    pub ros2: Option<super::ros2::Ros2Config>,
}

impl Default for PoseOutConfig {
    fn default() -> Self {
        let p = PoseOutParams::default();
        let f = FrameIds::default();
        Self {
            udp: None,
            tracking_age_s: p.tracking_age_s,
            link_timeout_s: p.link_timeout_s,
            blend_s: p.blend_s,
            gate_chi2: p.gate_chi2,
            history_s: p.history_s,
            map_frame: f.map,
            odom_frame: f.odom,
            base_frame: f.base,
            ros2: None,
        }
    }
}

/// The frame ids every pose carries (REP-105 names by default).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FrameIds {
    /// The map frame (`map`).
    pub map: String,
    /// The odometry frame (`odom`).
    pub odom: String,
    /// The robot's base frame (`base_link`).
    pub base: String,
}

impl Default for FrameIds {
    fn default() -> Self {
        Self {
            map: "map".into(),
            odom: "odom".into(),
            base: "base_link".into(),
        }
    }
}

impl PoseOutConfig {
    /// The tracker's settings.
    pub fn params(&self) -> PoseOutParams {
        PoseOutParams {
            tracking_age_s: self.tracking_age_s,
            link_timeout_s: self.link_timeout_s,
            blend_s: self.blend_s,
            gate_chi2: self.gate_chi2,
            history_s: self.history_s,
            ..PoseOutParams::default()
        }
    }

    /// The ROS 2 settings when they are on (the section is there and `enabled`).
    pub fn ros2_enabled(&self) -> Option<&super::ros2::Ros2Config> {
        self.ros2.as_ref().filter(|r| r.enabled)
    }

    /// The frame ids.
    pub fn frames(&self) -> FrameIds {
        FrameIds {
            map: self.map_frame.clone(),
            odom: self.odom_frame.clone(),
            base: self.base_frame.clone(),
        }
    }

    /// Checks every field against its range; the error names the field (`pose_out.…`).
    pub fn validate(&self) -> Result<(), SettingError> {
        let ranges = [
            ("tracking_age_s", self.tracking_age_s, 0.01, 60.0),
            ("link_timeout_s", self.link_timeout_s, 0.1, 600.0),
            ("blend_s", self.blend_s, 0.0, 30.0),
            ("gate_chi2", self.gate_chi2, 0.1, 1000.0),
            ("history_s", self.history_s, 1.0, 300.0),
        ];
        for (field, value, lo, hi) in ranges {
            if !(value.is_finite() && (lo..=hi).contains(&value)) {
                return Err(SettingError::new(
                    format!("pose_out.{field}"),
                    format!("must be in [{lo}, {hi}], got {value}"),
                ));
            }
        }
        if self.link_timeout_s < self.tracking_age_s {
            return Err(SettingError::new(
                "pose_out.link_timeout_s",
                format!(
                    "({}) must be at least pose_out.tracking_age_s ({})",
                    self.link_timeout_s, self.tracking_age_s
                ),
            ));
        }
        if let Some(addr) = self.udp
            && (addr.port() == 0 || addr.ip().is_unspecified())
        {
            return Err(SettingError::new(
                "pose_out.udp",
                format!(
                    "must be an address to send to (a host and a port other than 0), got {addr}"
                ),
            ));
        }
        for (field, id) in [
            ("map_frame", &self.map_frame),
            ("odom_frame", &self.odom_frame),
            ("base_frame", &self.base_frame),
        ] {
            frame_id(id).map_err(|rule| {
                SettingError::new(format!("pose_out.{field}"), format!("{rule}, got `{id}`"))
            })?;
        }
        if let Some(r) = &self.ros2 {
            r.validate()?;
            if r.enabled && !super::ros2::BUILT {
                return Err(SettingError::new(
                    "pose_out.ros2.enabled",
                    "needs a build with ROS 2 (the cargo feature `ros2`)",
                ));
            }
        }
        Ok(())
    }
}

/// Checks a frame id: 1–64 characters of ASCII letters, digits, `_` and `/`, not starting with a
/// digit (a ROS name).
fn frame_id(id: &str) -> Result<(), &'static str> {
    if id.is_empty() || id.len() > MAX_FRAME_ID {
        return Err("must have 1 to 64 characters");
    }
    if !id
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '/')
    {
        return Err("may hold only ASCII letters, digits, `_` and `/`");
    }
    if id.starts_with(|c: char| c.is_ascii_digit()) {
        return Err("must not start with a digit");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<PoseOutConfig, String> {
        let c: PoseOutConfig = toml::from_str(text).map_err(|e| e.to_string())?;
        c.validate().map(|()| c).map_err(|e| e.to_string())
    }

    #[test]
    fn defaults_and_a_full_section_load() {
        let c = parse("").unwrap();
        assert_eq!(c, PoseOutConfig::default());
        assert_eq!(c.params(), PoseOutParams::default());
        assert_eq!(c.frames(), FrameIds::default());
        let c = parse(
            "udp = \"127.0.0.1:9870\"\ntracking_age_s = 0.5\nlink_timeout_s = 10\nblend_s = 0\n\
             gate_chi2 = 9.0\nhistory_s = 60\nbase_frame = \"robot_0/base_link\"\n",
        )
        .unwrap();
        assert_eq!(c.udp, Some("127.0.0.1:9870".parse().unwrap()));
        assert_eq!(c.params().link_timeout_s, 10.0);
        assert_eq!(c.params().blend_s, 0.0);
        assert_eq!(c.frames().base, "robot_0/base_link");
    }

    #[test]
    fn each_bad_field_is_named() {
        let cases = [
            ("udp = \"127.0.0.1\"", "udp"),
            ("udp = \"127.0.0.1:0\"", "pose_out.udp"),
            ("udp = \"0.0.0.0:9870\"", "pose_out.udp"),
            ("tracking_age_s = 0.0", "pose_out.tracking_age_s"),
            ("link_timeout_s = 1e9", "pose_out.link_timeout_s"),
            (
                "tracking_age_s = 5.0\nlink_timeout_s = 2.0",
                "at least pose_out.tracking_age_s",
            ),
            ("blend_s = -1.0", "pose_out.blend_s"),
            ("gate_chi2 = nan", "pose_out.gate_chi2"),
            ("history_s = 0.5", "pose_out.history_s"),
            ("map_frame = \"\"", "pose_out.map_frame"),
            ("odom_frame = \"od om\"", "pose_out.odom_frame"),
            ("base_frame = \"0base\"", "pose_out.base_frame"),
            ("rate_hz = 10", "rate_hz"),
        ];
        for (body, field) in cases {
            let err = parse(body).unwrap_err();
            assert!(err.contains(field), "{body}: {err}");
        }
    }
}
