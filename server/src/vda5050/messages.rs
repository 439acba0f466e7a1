//! The VDA 5050 messages the server publishes for each robot, in versions 2.1.0 and 3.0.0:
//! `visualization` (the pose with its localization quality, and the velocity) and `connection`
//! (the robot's link state, also the MQTT last will). Pure functions of their inputs.

use asterism_localize::filter::{deviation_range_m, localization_score};
use serde_json::{Value, json};
use time::OffsetDateTime;
use time::macros::format_description;

use crate::fleet::{ConnectionState, PoseSnapshot};

/// The VDA 5050 versions the server speaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Version {
    /// 2.1.0: `agvPosition` with `positionInitialized`; `CONNECTIONBROKEN`.
    V2_1,
    /// 3.0.0: `mobileRobotPosition` with `localized`, `referenceStateHeaderId`;
    /// `CONNECTION_BROKEN`.
    V3_0,
}

impl Version {
    /// The version from its text (`2.1.0` or `3.0.0`).
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "2.1.0" => Some(Self::V2_1),
            "3.0.0" => Some(Self::V3_0),
            _ => None,
        }
    }

    /// `[Major].[Minor].[Patch]`, as the header's `version`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::V2_1 => "2.1.0",
            Self::V3_0 => "3.0.0",
        }
    }

    /// The topic's version level: `v2`, `v3`.
    pub fn major(self) -> &'static str {
        match self {
            Self::V2_1 => "v2",
            Self::V3_0 => "v3",
        }
    }
}

/// The header fields every message carries.
#[derive(Debug, Clone)]
pub struct Header<'a> {
    /// Per topic, growing by 1 with each message sent.
    pub header_id: u64,
    /// When the message was made, UNIX-epoch ns.
    pub now_ns: i64,
    /// The protocol version.
    pub version: Version,
    /// The robots' manufacturer (configured).
    pub manufacturer: &'a str,
    /// The robot's serial number: its id.
    pub serial_number: &'a str,
}

impl Header<'_> {
    fn json(&self) -> Value {
        json!({
            "headerId": self.header_id,
            "timestamp": timestamp(self.now_ns),
            "version": self.version.as_str(),
            "manufacturer": self.manufacturer,
            "serialNumber": self.serial_number,
        })
    }
}

/// ISO 8601 in UTC with milliseconds (`1991-03-11T11:40:03.123Z`), as the standard shows.
pub fn timestamp(ns: i64) -> String {
    let fmt =
        format_description!("[year]-[month]-[day]T[hour]:[minute]:[second].[subsecond digits:3]Z");
    OffsetDateTime::from_unix_timestamp_nanos(i128::from(ns))
        .ok()
        .and_then(|t| t.format(&fmt).ok())
        .unwrap_or_else(|| "1970-01-01T00:00:00.000Z".to_owned())
}

/// The topic `{interface}/{major}/{manufacturer}/{serial}/{leaf}`.
pub fn topic(interface: &str, h: &Header<'_>, leaf: &str) -> String {
    format!(
        "{interface}/{}/{}/{}/{leaf}",
        h.version.major(),
        h.manufacturer,
        h.serial_number
    )
}

/// The `visualization` message of a pose; `velocity` is (vx m/s, vy m/s, ω rad/s) in the robot's
/// frame, when known. An uninitialized pose is reported at the origin, not initialized.
pub fn visualization(h: &Header<'_>, pose: &PoseSnapshot, velocity: Option<[f64; 3]>) -> Value {
    let init = pose.initialized;
    let (x, y, theta) = if init {
        (pose.pose.x, pose.pose.y, pose.pose.theta)
    } else {
        (0.0, 0.0, 0.0)
    };
    let (score, deviation) = if init {
        (localization_score(&pose.cov), deviation_range_m(&pose.cov))
    } else {
        (0.0, 0.0)
    };
    let mut position = json!({
        "x": x, "y": y, "theta": theta, "mapId": &*pose.map_id,
        "localizationScore": score, "deviationRange": deviation,
    });
    let mut msg = h.json();
    match h.version {
        Version::V2_1 => {
            position["positionInitialized"] = init.into();
            msg["agvPosition"] = position;
        }
        Version::V3_0 => {
            position["localized"] = init.into();
            msg["mobileRobotPosition"] = position;
            // The server publishes no `state` messages for this to refer to.
            msg["referenceStateHeaderId"] = 0.into();
        }
    }
    if let Some([vx, vy, omega]) = velocity {
        msg["velocity"] = json!({ "vx": vx, "vy": vy, "omega": omega });
    }
    msg
}

/// The `connection` message of a link state.
pub fn connection(h: &Header<'_>, state: ConnectionState) -> Value {
    let state = match (state, h.version) {
        (ConnectionState::Online, _) => "ONLINE",
        (ConnectionState::Offline, _) => "OFFLINE",
        (ConnectionState::ConnectionBroken, Version::V2_1) => "CONNECTIONBROKEN",
        (ConnectionState::ConnectionBroken, Version::V3_0) => "CONNECTION_BROKEN",
    };
    let mut msg = h.json();
    msg["connectionState"] = state.into();
    msg
}

/// The velocity between two poses `dt_s` apart, in the frame of the later one: (vx, vy, ω).
pub fn velocity(
    before: &asterism_model::Pose2,
    after: &asterism_model::Pose2,
    dt_s: f64,
) -> [f64; 3] {
    let (dx, dy) = (after.x - before.x, after.y - before.y);
    let (s, c) = after.theta.sin_cos();
    let dtheta = asterism_model::wrap_angle(after.theta - before.theta);
    [
        (c * dx + s * dy) / dt_s,
        (-s * dx + c * dy) / dt_s,
        dtheta / dt_s,
    ]
}

#[cfg(test)]
mod tests;
