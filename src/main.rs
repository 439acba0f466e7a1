//! `asterism`: runs the demo — a server on an embedded SQLite file with
//! simulated robots streaming to it.

use std::net::SocketAddr;
use std::path::PathBuf;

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
    /// A server on a fresh SQLite file with simulated robots (the default).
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
        /// Database file, recreated at every start.
        #[arg(long, default_value = "asterism-demo.db")]
        db: PathBuf,
    },
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    asterism_server::telemetry::init("warn,asterism_server=info", false);
    let (robots, http_addr, grpc_addr, db) = match cli.command {
        Some(Cmd::Demo {
            robots,
            http_addr,
            grpc_addr,
            db,
        }) => (robots, http_addr, grpc_addr, db),
        None => (
            3,
            "127.0.0.1:8080".parse()?,
            "127.0.0.1:50051".parse()?,
            "asterism-demo.db".into(),
        ),
    };
    let opts = asterism::demo::DemoOptions {
        robots,
        http_addr,
        grpc_addr,
        db,
        report_every_s: 5,
    };
    asterism::demo::run(opts, asterism_server::app::shutdown_signal()).await
}
