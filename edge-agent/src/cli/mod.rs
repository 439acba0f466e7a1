//! The `asterism-edge` commands. [`args`] is the command line ([`args::Cli`]); each command's
//! module holds its arguments, its `run` and the functions behind it (which the tests and the
//! benchmarks call directly): [`run`] (a robot from its `edge.toml`), [`survey`] (the same robot
//! driven into a survey of its map), [`simulate`] (`sim`: one
//! simulated robot), [`detect`], [`flow`], [`places`], [`calibrate`] (`calibrate-colors`).
//! [`api`] is the client of the server's REST API. `main.rs` only parses the command line, sets
//! up logging and runs the command.

pub mod api;
pub mod args;
pub mod calibrate;
mod camera;
pub mod detect;
pub mod flow;
pub mod places;
pub mod run;
pub mod simulate;
pub mod survey;
pub mod vo;

use std::path::Path;

use nalgebra::Vector3;

use crate::sim::scenario::Scenario;
use crate::sim::scenarios;
use crate::vision::Palette;
use asterism_model::CameraMount;

/// `--roll-deg` and `--pitch-deg` of `detect`, `flow` and `vo`.
#[derive(Debug, Clone, Copy, clap::Args)]
pub struct TiltArgs {
    /// Camera roll about the robot's x axis, degrees.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub roll_deg: f64,
    /// Camera pitch about the robot's y axis, degrees.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub pitch_deg: f64,
}

impl TiltArgs {
    /// The camera mount these give (see [`tilted_mount`]).
    pub fn mount(&self) -> CameraMount {
        tilted_mount(self.roll_deg, self.pitch_deg)
    }
}

/// A camera at the robot's origin, tilted by `roll_deg` about the robot's x axis and `pitch_deg`
/// about its y axis (the `--roll-deg`/`--pitch-deg` of [`TiltArgs`]).
pub fn tilted_mount(roll_deg: f64, pitch_deg: f64) -> CameraMount {
    CameraMount {
        offset_m: Vector3::zeros(),
        roll_rad: roll_deg.to_radians(),
        pitch_rad: pitch_deg.to_radians(),
        yaw_rad: 0.0,
    }
}

/// Reads a palette JSON file (from `calibrate-colors`); `None` without a
/// path (monochrome mode). Errors name the file.
pub fn load_palette(path: Option<&Path>) -> anyhow::Result<Option<Palette>> {
    let Some(p) = path else { return Ok(None) };
    let text =
        std::fs::read_to_string(p).map_err(|e| anyhow::anyhow!("palette {}: {e}", p.display()))?;
    let palette =
        serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("palette {}: {e}", p.display()))?;
    Ok(Some(palette))
}

/// Loads a scenario: a TOML file, or one of the built-in examples by name
/// (`abcba`, `static-lab`, `similar-lamp`, `vo-lab`, `vo-corridor`, `places`, `high-bay`,
/// `rough-floor`).
pub fn load_scenario(name_or_path: &str) -> anyhow::Result<Scenario> {
    let builtin = match name_or_path {
        "abcba" => Some(scenarios::ABCBA),
        "static-lab" => Some(scenarios::STATIC_LAB),
        "similar-lamp" => Some(scenarios::SIMILAR_LAMP),
        "vo-lab" => Some(scenarios::VO_LAB),
        "vo-corridor" => Some(scenarios::VO_CORRIDOR),
        "places" => Some(scenarios::PLACES),
        "high-bay" => Some(scenarios::HIGH_BAY),
        "rough-floor" => Some(scenarios::ROUGH_FLOOR),
        _ => None,
    };
    let scenario = match builtin {
        Some(text) => Scenario::parse(text, Path::new("."))?,
        None => Scenario::load(Path::new(name_or_path))
            .map_err(|e| anyhow::anyhow!("scenario {name_or_path}: {e}"))?,
    };
    Ok(scenario)
}
