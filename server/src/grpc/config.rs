//! `[edge_link]`: how the server watches the robots' streams.

use std::time::Duration;

use asterism_model::SettingError;

/// `[edge_link]`: how the server watches the robots' streams.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EdgeLinkConfig {
    /// A robot whose stream delivers nothing for this long is `connection_broken`, seconds
    /// (0.05–3600, default 5; a robot streams at its camera's frame rate).
    pub heartbeat_timeout_s: f64,
    /// Furthest an observation may be stamped ahead of its edge's clock as estimated from the
    /// hello's `sent_time`, seconds (0.1–3600, default 5: the network delay and the clock's drift
    /// over a long stream, not a stamp minutes ahead, which would block every later one).
    pub max_ahead_s: f64,
    /// Interval of the server's HTTP/2 pings on an edge connection, seconds (1–3600, default 10).
    pub keepalive_interval_s: f64,
    /// A ping unanswered for this long closes the connection, seconds (1–3600, default 20).
    pub keepalive_timeout_s: f64,
}

impl Default for EdgeLinkConfig {
    fn default() -> Self {
        Self {
            heartbeat_timeout_s: 5.0,
            max_ahead_s: 5.0,
            keepalive_interval_s: 10.0,
            keepalive_timeout_s: 20.0,
        }
    }
}

impl EdgeLinkConfig {
    /// Checks the ranges; the error names the setting.
    pub fn validate(&self) -> Result<(), SettingError> {
        let s = "seconds";
        SettingError::in_range(
            "edge_link.heartbeat_timeout_s",
            self.heartbeat_timeout_s,
            0.05..=3600.0,
            s,
        )?;
        SettingError::in_range("edge_link.max_ahead_s", self.max_ahead_s, 0.1..=3600.0, s)?;
        for (name, v) in [
            ("edge_link.keepalive_interval_s", self.keepalive_interval_s),
            ("edge_link.keepalive_timeout_s", self.keepalive_timeout_s),
        ] {
            SettingError::in_range(name, v, 1.0..=3600.0, s)?;
        }
        Ok(())
    }

    /// The HTTP/2 ping interval.
    pub fn keepalive_interval(&self) -> Duration {
        Duration::from_secs_f64(self.keepalive_interval_s.clamp(1.0, 3600.0))
    }

    /// How long a ping may go unanswered.
    pub fn keepalive_timeout(&self) -> Duration {
        Duration::from_secs_f64(self.keepalive_timeout_s.clamp(1.0, 3600.0))
    }

    /// The silence after which a robot's connection counts as broken.
    pub(super) fn heartbeat(&self) -> Duration {
        Duration::from_secs_f64(self.heartbeat_timeout_s.clamp(0.05, 3600.0))
    }
}
