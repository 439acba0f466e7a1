//! The landmark map document: the JSON that fleet managers import and export.
//!
//! Positions are in the map frame (metres): x, y on the floor, z up, floor at
//! z = 0, so an LED's z is its height above the floor.

use serde::{Deserialize, Serialize};

/// Default for [`MapDocument::max_led_spread_m`]: SCL clusters are a few
/// decimetres across, landmarks are metres apart.
pub const DEFAULT_MAX_LED_SPREAD_M: f64 = 0.6;

/// A whole landmark map, as one JSON document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct MapDocument {
    /// Short id chosen by the user (`lab-2f`).
    pub id: String,
    /// Human-readable name.
    pub name: String,
    /// The colour classes LEDs may use (`["red", "green", "blue"]`). The edge's
    /// colour calibration uses the same names. 1–32 distinct names, each an id.
    #[cfg_attr(feature = "openapi", schema(min_items = 1, max_items = 32))]
    pub palette: Vec<String>,
    /// Largest distance between two LEDs of one landmark, metres. Detections
    /// farther apart belong to different landmarks.
    #[serde(default = "default_spread")]
    #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0, maximum = 5))]
    pub max_led_spread_m: f64,
    /// One-σ survey error of this map's LED positions, per axis, metres (0 < σ ≤ 0.5): how well
    /// they were measured (a tape and laser survey: a few millimetres). Absent: the server's
    /// `[filter] fix_survey_sigma_m`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0, maximum = 0.5))]
    pub survey_sigma_m: Option<f64>,
    /// The landmarks (SCL clusters) of the map, at most 10,000.
    #[serde(default)]
    #[cfg_attr(feature = "openapi", schema(max_items = 10000))]
    pub landmarks: Vec<Landmark>,
}

fn default_spread() -> f64 {
    DEFAULT_MAX_LED_SPREAD_M
}

/// One Synchronized Color Landmark: a cluster of at least two LEDs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Landmark {
    /// Id unique within the map (`scl-07`).
    pub id: String,
    /// Its LEDs, in a fixed order: 2–8.
    #[cfg_attr(feature = "openapi", schema(min_items = 2, max_items = 8))]
    pub leds: Vec<Led>,
}

/// One LED of a landmark.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Led {
    /// Colour name from the map's palette.
    pub colour: String,
    /// Position in the map frame, metres, within ±100,000.
    #[cfg_attr(feature = "openapi", schema(minimum = -100000, maximum = 100000))]
    pub x: f64,
    /// Position in the map frame, metres, within ±100,000.
    #[cfg_attr(feature = "openapi", schema(minimum = -100000, maximum = 100000))]
    pub y: f64,
    /// Height above the floor, metres: (0, 50].
    #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0, maximum = 50))]
    pub z: f64,
}

/// Summary of a map for listings.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct MapSummary {
    /// Map id.
    pub id: String,
    /// Human-readable name.
    pub name: String,
    /// Number of landmarks.
    pub landmarks: usize,
    /// Grows on every change.
    pub version: i64,
}

/// A finding that does not stop a map from being stored.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Warning {
    /// Field path the warning is about.
    pub field: String,
    /// What to know.
    pub message: String,
}
