//! The `asterism-edge` commands. `main.rs` only parses the command line and
//! calls one of these.

pub mod detect;
pub mod run;
pub mod sim;

use std::path::Path;

use crate::sim::scenario::Scenario;
use crate::sim::scenarios;

/// Loads a scenario: a TOML file, or one of the built-in examples by name
/// (`abcba`, `static-lab`, `similar-lamp`).
pub fn load_scenario(name_or_path: &str) -> anyhow::Result<Scenario> {
    let builtin = match name_or_path {
        "abcba" => Some(scenarios::ABCBA),
        "static-lab" => Some(scenarios::STATIC_LAB),
        "similar-lamp" => Some(scenarios::SIMILAR_LAMP),
        _ => None,
    };
    let scenario = match builtin {
        Some(text) => Scenario::parse(text, Path::new("."))?,
        None => Scenario::load(Path::new(name_or_path))
            .map_err(|e| anyhow::anyhow!("scenario {name_or_path}: {e}"))?,
    };
    Ok(scenario)
}
