//! The scenario file (TOML): everything the simulator needs to build a world, a robot and a camera.
//!
//! Every field has a default (see each struct's `Default`), so a scenario file only states what differs.
//! Unknown fields are rejected so a typo is an error, not a silently ignored setting. Field docs give the
//! unit, the default and why the default was chosen. Sections:
//!
//! | section | struct | what |
//! |---|---|---|
//! | top level | [`Scenario`] | name, seed, frame rate, duration |
//! | `[map]` | [`MapSource`] | the server's map JSON (inline or a path) and the LED survey error |
//! | `[ceiling]`, `[[ceiling.regions]]`, `[ceiling.texture]`, `[[ceiling.vents]]` | [`Ceiling`] | heights and texture |
//! | `[lighting]`, `[[lamps]]` | [`Lighting`], [`Lamp`] | fluorescent lamps and ambient light |
//! | `[leds]`, `[leds.flash]` | [`Leds`], [`Flash`] | LED radiance, size, colours, flash timing |
//! | `[camera]`, `[camera.mount]`, `[camera.calibration_error]` | [`Camera`] | sensor, optics, mounting |
//! | `[robot]`, `[odometry]` | [`Robot`], [`Odometry`] | path following and wheel odometry errors |

mod devices;
mod imu;
mod motion;
mod world;

pub use devices::{CalibrationError, Camera, DistortionModel, Flash, Leds, Mount};
pub use imu::Imu;
pub use motion::{Odometry, OdometryAllowance, Robot, SteeringMode};
pub use world::{Ceiling, CeilingRegion, Lamp, Lighting, MapSource, Texture, Vent};

use asterism_model::map::MapDocument;
use serde::Deserialize;
use std::path::Path;

/// Why a scenario could not be loaded; names the field and the rule it broke.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("cannot read scenario file {path}: {source}")]
    Io {
        /// The path that failed.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The TOML did not parse or had unknown/mistyped fields.
    #[error("scenario TOML: {0}")]
    Toml(#[from] toml::de::Error),
    /// The embedded or referenced map JSON did not parse.
    #[error("map JSON ({origin}): {source}")]
    MapJson {
        /// Where the JSON came from (`map.json` or a path).
        origin: String,
        /// The parse error.
        source: serde_json::Error,
    },
    /// A field has a value outside its allowed range.
    #[error("scenario field `{field}`: {rule}")]
    Invalid {
        /// Dotted path of the field (`camera.fx`).
        field: String,
        /// The rule it broke.
        rule: String,
    },
}

/// A whole simulated experiment. Top-level fields of the TOML file.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Scenario {
    /// Scenario name for reports. Default `"unnamed"`.
    pub name: String,
    /// Seed of every random process (noise, tilt, slip, survey error). Default 1: runs are reproducible.
    pub seed: u64,
    /// Camera frame rate (Hz). Default 30: a common machine-vision rate and the target rate.
    pub frame_rate_hz: f64,
    /// Simulated duration (s); 0 = until the robot finished its path, plus one second. Default 0.
    pub duration_s: f64,
    /// The landmark map. Default: an empty inline map.
    pub map: MapSource,
    /// Ceiling geometry and texture; defaults in [`Ceiling`].
    pub ceiling: Ceiling,
    /// Ambient light and the lamp switch; defaults in [`Lighting`].
    pub lighting: Lighting,
    /// Fluorescent lamps flush with the ceiling. Default none.
    pub lamps: Vec<Lamp>,
    /// LED appearance and flash timing; defaults in [`Leds`].
    pub leds: Leds,
    /// The camera and its mounting; defaults in [`Camera`].
    pub camera: Camera,
    /// The robot's drive and path; defaults in [`Robot`].
    pub robot: Robot,
    /// Wheel odometry and its errors; defaults in [`Odometry`].
    pub odometry: Odometry,
    /// An IMU measuring the body's rocking, for the edge's tilt compensation. Default none.
    pub imu: Option<Imu>,
    /// The parsed map document (filled by [`Scenario::parse`] from `[map]`; not a TOML field).
    #[serde(skip)]
    pub map_document: MapDocument,
}

impl Default for Scenario {
    fn default() -> Self {
        Self {
            name: "unnamed".into(),
            seed: 1,
            frame_rate_hz: 30.0,
            duration_s: 0.0,
            map: MapSource::default(),
            ceiling: Ceiling::default(),
            lighting: Lighting::default(),
            lamps: Vec::new(),
            leds: Leds::default(),
            camera: Camera::default(),
            robot: Robot::default(),
            odometry: Odometry::default(),
            imu: None,
            map_document: no_map(),
        }
    }
}

/// The map of a scenario without `[map]`: no landmarks (a visual-odometry-only world).
pub(crate) fn no_map() -> MapDocument {
    MapDocument {
        id: "sim".into(),
        name: "No landmarks".into(),
        palette: Vec::new(),
        max_led_spread_m: asterism_model::map::DEFAULT_MAX_LED_SPREAD_M,
        survey_sigma_m: None,
        landmarks: Vec::new(),
    }
}

impl Scenario {
    /// Parses scenario TOML text. A relative `map.path` is resolved against `base_dir`.
    /// The map document (LED positions as surveyed) ends up in `map_document`.
    pub fn parse(text: &str, base_dir: &Path) -> Result<Scenario, ScenarioError> {
        let mut scenario: Scenario = toml::from_str(text)?;
        scenario.map_document = scenario.map.load(base_dir)?;
        scenario.validate()?;
        Ok(scenario)
    }

    /// Reads and parses a scenario file.
    pub fn load(path: &Path) -> Result<Scenario, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse(&text, path.parent().unwrap_or(Path::new(".")))
    }

    /// Checks every range rule; the first broken one is returned with its field path.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        let map = &self.map_document;
        positive("frame_rate_hz", self.frame_rate_hz)?;
        non_negative("duration_s", self.duration_s)?;
        if self.map.json.is_some() || self.map.path.is_some() {
            // The server's own rules: a scenario's map is what `sim` creates on the server.
            if let Err(errors) = asterism_model::map::validate_map(map) {
                let first = &errors[0];
                return Err(ScenarioError::Invalid {
                    field: format!("map.{}", first.field),
                    rule: first.rule.clone(),
                });
            }
        }
        for lm in &map.landmarks {
            for led in &lm.leds {
                if !self.leds.colours.contains_key(&led.colour) {
                    return Err(invalid(
                        "leds.colours",
                        &format!("no RGB response for map colour `{}`", led.colour),
                    ));
                }
            }
        }
        self.map.validate()?;
        self.ceiling.validate()?;
        self.lighting.validate()?;
        for (i, lamp) in self.lamps.iter().enumerate() {
            lamp.validate(i)?;
        }
        self.leds.validate()?;
        self.camera.validate()?;
        if self.leds.flash.synchronized && self.camera.exposure_s > crate::trigger::MAX_EXPOSURE_S {
            return Err(invalid(
                "camera.exposure_s",
                "must be ≤ 0.1 s when leds.flash.synchronized (the trigger's longest exposure)",
            ));
        }
        self.robot.validate()?;
        if let Some(imu) = &self.imu {
            imu.validate()?;
        }
        self.odometry.validate()
    }
}

/// Builds an [`ScenarioError::Invalid`].
pub(crate) fn invalid(field: &str, rule: &str) -> ScenarioError {
    ScenarioError::Invalid {
        field: field.to_string(),
        rule: rule.to_string(),
    }
}

/// Requires a finite value > 0.
pub(crate) fn positive(field: &str, v: f64) -> Result<(), ScenarioError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(field, "must be finite and > 0"))
    }
}

/// Requires a finite value ≥ 0.
pub(crate) fn non_negative(field: &str, v: f64) -> Result<(), ScenarioError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(invalid(field, "must be finite and >= 0"))
    }
}

/// Requires a finite value in `[lo, hi]`.
pub(crate) fn in_range(field: &str, v: f64, lo: f64, hi: f64) -> Result<(), ScenarioError> {
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(invalid(field, &format!("must be within [{lo}, {hi}]")))
    }
}

/// Requires every value finite.
pub(crate) fn finite(field: &str, vs: &[f64]) -> Result<(), ScenarioError> {
    if vs.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(invalid(field, "must be finite"))
    }
}

#[cfg(test)]
mod tests;
