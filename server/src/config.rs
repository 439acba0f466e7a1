//! Server configuration in layers: defaults, then a TOML file, then
//! `ASTERISM_…` environment variables, then command-line flags.
//!
//! Nested settings use `__` in environment variables:
//! `ASTERISM_HISTORY__RETENTION_S=86400`.

use std::net::SocketAddr;
use std::path::PathBuf;

use figment::Figment;
use figment::providers::{Env, Format, Serialized, Toml};
use serde::{Deserialize, Serialize};

use crate::fleet::FilterConfig;
use crate::secret::Secret;

/// Everything the server needs to start.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// REST listen address.
    pub http_addr: SocketAddr,
    /// gRPC (edge link) listen address.
    pub grpc_addr: SocketAddr,
    /// SQLite database file, created if missing.
    pub db: PathBuf,
    /// Log filter (`info`, `asterism_server=debug`, …; `RUST_LOG` syntax).
    pub log_level: String,
    /// Log format: `text` or `json`.
    pub log_format: String,
    /// Admin API key to install at first start instead of generating one.
    pub admin_key: Option<Secret>,
    /// Pose history settings.
    pub history: HistoryConfig,
    /// Filter and identification settings.
    pub filter: FilterConfig,
    /// Input limits.
    pub limits: Limits,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            http_addr: SocketAddr::from(([127, 0, 0, 1], 8080)),
            grpc_addr: SocketAddr::from(([127, 0, 0, 1], 50051)),
            db: PathBuf::from("asterism.db"),
            log_level: "info".into(),
            log_format: "text".into(),
            admin_key: None,
            history: HistoryConfig::default(),
            filter: FilterConfig::default(),
            limits: Limits::default(),
        }
    }
}

/// How pose history is written and kept.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HistoryConfig {
    /// Rows older than this many seconds are deleted (0 keeps everything).
    pub retention_s: u64,
    /// Rows per write batch.
    pub batch_rows: usize,
    /// Longest a row waits before being written, milliseconds.
    pub flush_interval_ms: u64,
    /// Keep one history row per robot at most this often, milliseconds
    /// (0 keeps every observation). Every pose still reaches REST and the
    /// edge at once.
    pub min_interval_ms: u64,
}

impl Default for HistoryConfig {
    fn default() -> Self {
        Self {
            retention_s: 7 * 24 * 3600,
            batch_rows: 1000,
            flush_interval_ms: 500,
            min_interval_ms: 100,
        }
    }
}

/// Limits on every input.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Limits {
    /// Largest REST request body, bytes.
    pub max_body_bytes: usize,
    /// Largest gRPC message, bytes.
    pub max_grpc_message_bytes: usize,
    /// Most LED detections in one observation.
    pub max_leds_per_observation: usize,
    /// Most rows one trajectory request returns.
    pub max_trajectory_rows: u32,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_body_bytes: 8 * 1024 * 1024,
            max_grpc_message_bytes: 64 * 1024,
            max_leds_per_observation: 64,
            max_trajectory_rows: 10_000,
        }
    }
}

/// Command-line flags (each overrides the file and the environment).
#[derive(Debug, Default, Clone, clap::Args, Serialize)]
pub struct Flags {
    /// TOML configuration file (also `ASTERISM_CONFIG`).
    #[arg(long, env = "ASTERISM_CONFIG")]
    #[serde(skip)]
    pub config: Option<PathBuf>,
    /// REST listen address [default: 127.0.0.1:8080].
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub http_addr: Option<SocketAddr>,
    /// gRPC listen address [default: 127.0.0.1:50051].
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub grpc_addr: Option<SocketAddr>,
    /// SQLite database file [default: asterism.db].
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub db: Option<PathBuf>,
    /// Log filter, e.g. `info` or `asterism_server=debug` [default: info].
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub log_level: Option<String>,
}

impl Config {
    /// Merges the layers: defaults, the file named by `flags.config`, the
    /// `ASTERISM_` environment, then the flags.
    pub fn load(flags: &Flags) -> Result<Self, Box<figment::Error>> {
        let mut figment = Figment::from(Serialized::defaults(Config::default()));
        if let Some(path) = &flags.config {
            figment = figment.merge(Toml::file_exact(path));
        }
        figment
            .merge(Env::prefixed("ASTERISM_").ignore(&["CONFIG"]).split("__"))
            .merge(Serialized::defaults(flags))
            .extract()
            .map_err(Box::new)
    }
}
