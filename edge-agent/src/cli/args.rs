//! The command line of `asterism-edge`: [`Cli`] and its [`Command`]s. Each command's arguments
//! and its `run` live in the command's own module; [`Command::run`] dispatches to them.

use clap::{Parser, Subcommand};

use super::{calibrate, detect, flow, places, run, simulate, survey, vo};

/// Asterism edge agent: trigger, camera, LED detection, streaming to the server.
#[derive(Debug, Parser)]
#[command(name = "asterism-edge", version, about)]
pub struct Cli {
    /// Log filter (`RUST_LOG` syntax).
    #[arg(long, default_value = "info", global = true)]
    pub log_level: String,
    /// The command to run.
    #[command(subcommand)]
    pub command: Command,
}

/// The commands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run a robot from its configuration file (camera, calibration,
    /// mounting, palette, odometry, server).
    Run(run::RunArgs),
    /// Drive the robot of a configuration into a survey of its map (the server builds the
    /// landmark map from its detections); optionally solve and apply it.
    Survey(survey::SurveyArgs),
    /// Drive one simulated robot against a server.
    Sim(simulate::SimArgs),
    /// Print the LED detections of still images.
    Detect(detect::DetectArgs),
    /// Track the ceiling between two images: corners, Lucas–Kanade tracks and the motion.
    Flow(flow::FlowArgs),
    /// Run the visual odometry over a recorded sequence: each step and the cumulative pose.
    Vo(vo::VoArgs),
    /// Visual words for place recognition (descriptors, training samples, recognition).
    Places(places::PlacesArgs),
    /// Learn the colour palette from frames of known landmarks and write it
    /// as JSON; with --config, point the robot's edge.toml at it.
    CalibrateColors(calibrate::CalibrateArgs),
}

impl Command {
    /// Runs the command to its end.
    pub async fn run(self) -> anyhow::Result<()> {
        match self {
            Command::Run(args) => run::run(args).await,
            Command::Survey(args) => survey::run(args).await,
            Command::Sim(args) => simulate::run(args).await,
            Command::Detect(args) => detect::run(args),
            Command::Flow(args) => flow::run(args),
            Command::Vo(args) => vo::run(args),
            Command::Places(args) => places::run(args).await,
            Command::CalibrateColors(args) => calibrate::run(args),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn the_command_line_is_consistent() {
        Cli::command().debug_assert();
    }
}
