//! The `asterism-edge` commands. `main.rs` only parses the command line and
//! calls one of these.

pub mod calibrate;
pub mod detect;
pub mod flow;
pub mod places;
pub mod run;
pub mod sim;

use std::path::Path;

use crate::sim::scenario::Scenario;
use crate::sim::scenarios;
use crate::vision::Palette;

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
/// (`abcba`, `static-lab`, `similar-lamp`, `vo-lab`, `vo-corridor`, `places`).
pub fn load_scenario(name_or_path: &str) -> anyhow::Result<Scenario> {
    let builtin = match name_or_path {
        "abcba" => Some(scenarios::ABCBA),
        "static-lab" => Some(scenarios::STATIC_LAB),
        "similar-lamp" => Some(scenarios::SIMILAR_LAMP),
        "vo-lab" => Some(scenarios::VO_LAB),
        "vo-corridor" => Some(scenarios::VO_CORRIDOR),
        "places" => Some(scenarios::PLACES),
        _ => None,
    };
    let scenario = match builtin {
        Some(text) => Scenario::parse(text, Path::new("."))?,
        None => Scenario::load(Path::new(name_or_path))
            .map_err(|e| anyhow::anyhow!("scenario {name_or_path}: {e}"))?,
    };
    Ok(scenario)
}
