//! `asterism-server`: reads the configuration, starts logging, runs the
//! application until SIGINT or SIGTERM.

use std::process::ExitCode;

use clap::Parser;

use asterism_server::config::{Config, Flags};
use asterism_server::{Application, telemetry};

/// Asterism fleet server: landmark maps, per-robot EKF, poses over REST and gRPC.
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    #[command(flatten)]
    flags: Flags,
}

/// Runs the server; a failure prints one line with its causes (no backtrace) and exits 1.
#[tokio::main]
async fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli).await {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("asterism-server: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

async fn run(cli: Cli) -> anyhow::Result<()> {
    let config = Config::load(&cli.flags).map_err(|e| anyhow::anyhow!("configuration: {e}"))?;
    telemetry::init(&config.log_level, config.log_format == "json");
    let ignored = Config::ignored_env_vars();
    if !ignored.is_empty() {
        tracing::warn!(variables = ?ignored, "environment variables ignored: they name no server setting (the edge's own, or a typo)");
    }
    let app = Application::build(config).await?;
    if let Some(key) = &app.created_admin_key {
        println!(
            "First start: created the admin API key (shown only once; store it safely):\n{}",
            key.expose()
        );
    }
    app.run_until(asterism_server::app::shutdown_signal()).await
}
