//! What a robot's actor is given: one observation after validation at the transport boundary,
//! and the refusal of one, with a stable code.

use asterism_localize::filter::OdomReading;
use nalgebra::Vector3;

use super::visual::OdomSource;
use crate::places::PlaceEvidence;

/// An observation's visual words: vocabulary id and word → count.
pub type Words = (String, std::collections::BTreeMap<u32, u32>);

/// One observation after validation at the transport boundary.
#[derive(Debug, Clone)]
pub struct ObservationInput {
    /// Per-stream sequence number.
    pub seq: u64,
    /// Capture time, edge clock, UNIX-epoch ns.
    pub capture_ns: i64,
    /// Cumulative odometry at capture time that the filter predicts with (`source` says which).
    pub odometry: OdomReading,
    /// Where `odometry` came from.
    pub source: OdomSource,
    /// Visual odometry sent beside the wheels, fused as a measurement of the increment.
    pub visual: Option<OdomReading>,
    /// The observation's visual words, when it carried any.
    pub words: Option<Words>,
    /// Place scores of those words, filled in by the fleet from the map's place model.
    pub place: Option<PlaceEvidence>,
    /// LED detections.
    pub leds: Vec<LedInput>,
}

/// One LED detection: a unit bearing in the base frame and its colour name.
#[derive(Debug, Clone)]
pub struct LedInput {
    /// Unit direction from the camera to the LED, base frame.
    pub bearing: Vector3<f64>,
    /// Colour name from the map's palette.
    pub colour: String,
    /// Blob area, pixels.
    pub area_px: f32,
    /// One-sigma angular uncertainty, radians.
    pub sigma_rad: f64,
}

/// Why an observation was refused, as a stable code (the `code` of the edge link's `Error`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObsCode {
    /// A field broke a rule (`invalid_argument`).
    InvalidArgument,
    /// A sequence number or capture time not after the last one (`out_of_order`).
    OutOfOrder,
    /// More motion than the robot can make (`odometry_jump`).
    OdometryJump,
    /// An LED colour not in the map's palette (`unknown_colour`).
    UnknownColour,
    /// Another stream of the robot took over (`superseded`); the stream ends.
    Superseded,
    /// The robot actor is gone (`unavailable`); the stream ends.
    Unavailable,
}

impl ObsCode {
    /// The code on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            ObsCode::InvalidArgument => "invalid_argument",
            ObsCode::OutOfOrder => "out_of_order",
            ObsCode::OdometryJump => "odometry_jump",
            ObsCode::UnknownColour => "unknown_colour",
            ObsCode::Superseded => "superseded",
            ObsCode::Unavailable => "unavailable",
        }
    }
}

impl std::fmt::Display for ObsCode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Why an observation was refused; the stream and the filter stay as they were.
#[derive(Debug, Clone, PartialEq)]
pub struct ObsError {
    /// Stable code.
    pub code: ObsCode,
    /// Field path (`seq`, `leds[2].colour`).
    pub field: String,
    /// For people.
    pub message: String,
}

impl ObsError {
    /// A refusal with its code, field path and message.
    pub fn new(code: ObsCode, field: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            code,
            field: field.into(),
            message: message.into(),
        }
    }

    /// A field that broke a rule.
    pub fn invalid(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self::new(ObsCode::InvalidArgument, field, message)
    }

    /// The refusal of an observation that came on a stream another stream of the same robot has
    /// replaced.
    pub fn superseded() -> Self {
        Self::new(
            ObsCode::Superseded,
            "",
            "another stream of this robot took over; this one is closed",
        )
    }

    /// The robot actor is gone (robot deleted or server stopping).
    pub fn unavailable() -> Self {
        Self::new(ObsCode::Unavailable, "", "robot actor stopped")
    }

    /// Whether the stream must end after this refusal.
    pub fn ends_stream(&self) -> bool {
        matches!(self.code, ObsCode::Superseded | ObsCode::Unavailable)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_keep_their_wire_strings() {
        let all = [
            (ObsCode::InvalidArgument, "invalid_argument"),
            (ObsCode::OutOfOrder, "out_of_order"),
            (ObsCode::OdometryJump, "odometry_jump"),
            (ObsCode::UnknownColour, "unknown_colour"),
            (ObsCode::Superseded, "superseded"),
            (ObsCode::Unavailable, "unavailable"),
        ];
        for (code, s) in all {
            assert_eq!(code.as_str(), s);
        }
        assert!(ObsError::superseded().ends_stream());
        assert!(!ObsError::invalid("seq", "must be ≥ 1").ends_stream());
    }
}
