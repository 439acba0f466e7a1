//! `asterism-server`: reads the configuration, starts logging, runs the
//! application until SIGINT or SIGTERM.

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

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let config = Config::load(&cli.flags)?;
    telemetry::init(&config.log_level, config.log_format == "json");
    let app = Application::build(config).await?;
    if let Some(key) = &app.created_admin_key {
        println!(
            "First start: created the admin API key (shown only once; store it safely):\n{}",
            key.expose()
        );
    }
    app.run_until(asterism_server::app::shutdown_signal()).await
}
