//! Serde mirror of the server's landmark map JSON document, so a scenario carries exactly what the server
//! imports: `{"id","name","palette":[..],"max_led_spread_m","landmarks":[{"id","leds":[{"colour","x","y","z"}]}]}`.

use serde::{Deserialize, Serialize};

/// A whole landmark map as the server imports and exports it. Coordinates are in the map frame (m).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapDocument {
    /// Map id, a short user-chosen string (`lab-2f`).
    pub id: String,
    /// Human-readable map name.
    pub name: String,
    /// Colour names the LEDs of this map may use (`"red"`, `"green"`, ...).
    pub palette: Vec<String>,
    /// Largest distance (m) allowed between two LEDs of one landmark.
    pub max_led_spread_m: f64,
    /// The landmarks (SCLs) of the map.
    pub landmarks: Vec<LandmarkDocument>,
}

/// One Synchronized Colour Landmark: a cluster of at least two coloured LEDs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LandmarkDocument {
    /// Landmark id (`scl-07`).
    pub id: String,
    /// The landmark's LEDs, in the order their indices refer to.
    pub leds: Vec<LedDocument>,
}

/// One LED of a landmark, in the map frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LedDocument {
    /// Colour name, one of the map's palette.
    pub colour: String,
    /// Map-frame x (m).
    pub x: f64,
    /// Map-frame y (m).
    pub y: f64,
    /// Height above the floor (m).
    pub z: f64,
}

impl MapDocument {
    /// A map with no landmarks (id `sim`).
    pub fn empty() -> Self {
        Self {
            id: "sim".into(),
            name: "empty".into(),
            palette: Vec::new(),
            max_led_spread_m: 1.0,
            landmarks: Vec::new(),
        }
    }

    /// Checks the rules the server's import enforces (ids unique and non-empty, at least two LEDs per
    /// landmark, finite coordinates, palette colours, spread within `max_led_spread_m`). Returns the
    /// offending field path and the rule broken.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let err = |f: String, r: &str| Err((f, r.to_string()));
        if self.id.is_empty() {
            return err("map.id".into(), "must not be empty");
        }
        if !(self.max_led_spread_m.is_finite() && self.max_led_spread_m > 0.0) {
            return err("map.max_led_spread_m".into(), "must be finite and > 0");
        }
        let mut ids = std::collections::HashSet::new();
        for (i, lm) in self.landmarks.iter().enumerate() {
            let f = format!("map.landmarks[{i}]");
            if lm.id.is_empty() || !ids.insert(lm.id.as_str()) {
                return err(format!("{f}.id"), "must be non-empty and unique");
            }
            if lm.leds.len() < 2 {
                return err(format!("{f}.leds"), "a landmark needs at least two LEDs");
            }
            for (j, led) in lm.leds.iter().enumerate() {
                if ![led.x, led.y, led.z].iter().all(|v| v.is_finite()) {
                    return err(format!("{f}.leds[{j}]"), "coordinates must be finite");
                }
                if !self.palette.contains(&led.colour) {
                    return err(
                        format!("{f}.leds[{j}].colour"),
                        "colour is not in the palette",
                    );
                }
                for other in &lm.leds[..j] {
                    let d = ((led.x - other.x).powi(2)
                        + (led.y - other.y).powi(2)
                        + (led.z - other.z).powi(2))
                    .sqrt();
                    if d > self.max_led_spread_m {
                        return err(
                            format!("{f}.leds[{j}]"),
                            "LEDs spread beyond max_led_spread_m",
                        );
                    }
                }
            }
        }
        Ok(())
    }
}
