//! `asterism-edge`: the robot-side agent. Reads the command line, sets up
//! logging and runs one command (`asterism_edge::cli`). A failure prints
//! `error: ` and the error with its causes on one line, then exits with
//! status 1 (2 for a bad command line).

use std::process::ExitCode;

use clap::Parser;

use asterism_edge::cli::args::Cli;

#[tokio::main]
async fn main() -> ExitCode {
    let cli = Cli::parse();
    if let Err(e) = init_logging(&cli.log_level) {
        eprintln!("error: {e:#}");
        return ExitCode::from(2);
    }
    match cli.command.run().await {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Logs to stderr through the `--log-level` filter. ros2-client's warning that `ROS_DISTRO` is
/// unset (or another distribution's) is left out: the edge needs no ROS installation, and its
/// messages are the same on the wire for every distribution.
fn init_logging(filter: &str) -> anyhow::Result<()> {
    let filter = tracing_subscriber::EnvFilter::try_new(filter)
        .map_err(|e| anyhow::anyhow!("--log-level `{filter}`: {e}"))?
        .add_directive("ros2_client::distributions=error".parse()?);
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
    Ok(())
}
