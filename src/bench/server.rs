//! A server for a benchmark: on a temporary SQLite file, listening on
//! ephemeral ports of 127.0.0.1, stopped gracefully when done.

use std::net::SocketAddr;

use anyhow::Context;
use asterism_server::Application;
use asterism_server::config::Config;
use tokio::sync::watch;

/// A running benchmark server.
pub struct BenchServer {
    /// REST address.
    pub http: SocketAddr,
    /// gRPC address.
    pub grpc: SocketAddr,
    /// The admin API key the fresh database created.
    pub admin_key: String,
    stop: watch::Sender<bool>,
    task: tokio::task::JoinHandle<anyhow::Result<()>>,
    _dir: tempfile::TempDir,
}

impl BenchServer {
    /// Starts a server on a fresh database.
    pub async fn start() -> anyhow::Result<Self> {
        Self::start_with(|_| ()).await
    }

    /// Starts a server on a fresh database with the default configuration changed by `edit`.
    pub async fn start_with(edit: impl FnOnce(&mut Config)) -> anyhow::Result<Self> {
        let dir = tempfile::tempdir()?;
        let any = "127.0.0.1:0".parse()?;
        let mut config = Config {
            http_addr: any,
            grpc_addr: any,
            db: dir.path().join("bench.db"),
            ..Config::default()
        };
        edit(&mut config);
        let app = Application::build(config).await?;
        let key = app.created_admin_key.clone().context("admin key")?;
        let (http, grpc) = (app.http_addr(), app.grpc_addr());
        let (stop, mut stop_rx) = watch::channel(false);
        let task = tokio::spawn(async move {
            app.run_until(async move {
                let _ = stop_rx.wait_for(|s| *s).await;
            })
            .await?;
            Ok(())
        });
        Ok(Self {
            http,
            grpc,
            admin_key: key.expose().to_owned(),
            stop,
            task,
            _dir: dir,
        })
    }

    /// The server's `asterism_relocalizations_total`, read from `GET /metrics`.
    pub async fn relocalizations(&self) -> anyhow::Result<u64> {
        let text = reqwest::Client::new()
            .get(format!("http://{}/metrics", self.http))
            .bearer_auth(&self.admin_key)
            .send()
            .await?
            .error_for_status()?
            .text()
            .await?;
        let line = text
            .lines()
            .find(|l| l.starts_with("asterism_relocalizations_total "))
            .context("no asterism_relocalizations_total in /metrics")?;
        let value = line.rsplit(' ').next().unwrap_or_default();
        value
            .parse::<f64>()
            .map(|v| v as u64)
            .with_context(|| format!("asterism_relocalizations_total `{value}`"))
    }

    /// Stops the server gracefully and waits for it.
    pub async fn stop(self) -> anyhow::Result<()> {
        let _ = self.stop.send(true);
        self.task.await?
    }
}
