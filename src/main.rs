//! `asterism`: runs the demo — a server on a temporary embedded SQLite file
//! with simulated robots streaming to it.

use std::net::SocketAddr;

use asterism::demo::DemoOptions;
use clap::{Parser, Subcommand};

/// Asterism: ceiling-landmark localization for robot fleets.
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Option<Cmd>,
}

#[derive(Subcommand)]
enum Cmd {
    /// A server on a temporary SQLite file with simulated robots (the default).
    Demo {
        /// Number of simulated robots.
        #[arg(long, default_value_t = 3)]
        robots: usize,
        /// REST address.
        #[arg(long, default_value = "127.0.0.1:8080")]
        http_addr: SocketAddr,
        /// gRPC address.
        #[arg(long, default_value = "127.0.0.1:50051")]
        grpc_addr: SocketAddr,
        /// Seconds between the robots' starts.
        #[arg(long, default_value_t = 8.0)]
        stagger_s: f64,
    },
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    asterism_server::telemetry::init("warn,asterism_server=info", false);
    let opts = match cli.command {
        Some(Cmd::Demo {
            robots,
            http_addr,
            grpc_addr,
            stagger_s,
        }) => DemoOptions {
            robots,
            http_addr,
            grpc_addr,
            stagger_s,
            report_every_s: 5,
        },
        None => DemoOptions {
            robots: 3,
            http_addr: "127.0.0.1:8080".parse()?,
            grpc_addr: "127.0.0.1:50051".parse()?,
            stagger_s: 8.0,
            report_every_s: 5,
        },
    };
    asterism::demo::run(opts, asterism_server::app::shutdown_signal()).await
}
