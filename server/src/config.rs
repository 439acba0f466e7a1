//! Server configuration in layers: defaults, then a TOML file, then
//! `ASTERISM_…` environment variables, then command-line flags.
//!
//! Nested settings use `__` in environment variables:
//! `ASTERISM_HISTORY__RETENTION_S=86400`.

use std::net::SocketAddr;
use std::path::PathBuf;

use asterism_model::SettingError;
use figment::Figment;
use figment::providers::{Env, Format, Serialized, Toml};
use serde::{Deserialize, Serialize};

use crate::fleet::{FilterConfig, HistoryConfig};
use crate::grpc::EdgeLinkConfig;
use crate::secret::Secret;

/// Everything the server needs to start.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// REST listen address.
    pub http_addr: SocketAddr,
    /// gRPC (edge link) listen address.
    pub grpc_addr: SocketAddr,
    /// The database: a SQLite file (created if missing; a plain path or `sqlite://PATH`) or a
    /// PostgreSQL URL (`postgres://USER:PASSWORD@HOST:PORT/DATABASE`), which several servers
    /// may share (see `docs/scaling.md`).
    pub db: PathBuf,
    /// How long requests wait on the database.
    pub storage: crate::store::StorageConfig,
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
    /// How the robots' streams are watched.
    pub edge_link: EdgeLinkConfig,
    /// `GET /metrics`.
    pub metrics: MetricsConfig,
    /// TLS on both listeners; plain TCP without it.
    pub tls: Option<crate::tls::TlsConfig>,
    /// VDA 5050 over MQTT.
    pub mqtt: crate::vda5050::MqttConfig,
    /// Several servers on one database: robot leases and the following of other servers' edits.
    pub cluster: crate::cluster::ClusterConfig,
}

/// `[metrics]`: the Prometheus endpoint.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MetricsConfig {
    /// Whether `GET /metrics` needs an API key (a viewer key is enough; Prometheus sends it as
    /// `authorization: Bearer`). Off only where the REST port is reachable by trusted hosts alone.
    pub require_key: bool,
}

impl Default for MetricsConfig {
    fn default() -> Self {
        Self { require_key: true }
    }
}

impl Default for Config {
    fn default() -> Self {
        Self {
            http_addr: SocketAddr::from(([127, 0, 0, 1], 8080)),
            grpc_addr: SocketAddr::from(([127, 0, 0, 1], 50051)),
            db: PathBuf::from("asterism.db"),
            storage: crate::store::StorageConfig::default(),
            log_level: "info".into(),
            log_format: "text".into(),
            admin_key: None,
            history: HistoryConfig::default(),
            filter: FilterConfig::default(),
            limits: Limits::default(),
            edge_link: EdgeLinkConfig::default(),
            metrics: MetricsConfig::default(),
            tls: None,
            mqtt: crate::vda5050::MqttConfig::default(),
            cluster: crate::cluster::ClusterConfig::default(),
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
    /// Furthest an observation's capture time may be ahead of the server
    /// clock, seconds (edge clocks drift; a stamp years ahead would block
    /// every later observation).
    pub max_clock_skew_s: u64,
    /// Most open connections per listener (REST and gRPC each, 1..=100000, default 4096); beyond
    /// it new connections wait in the kernel's backlog. A streaming robot holds one gRPC
    /// connection, so this is also the most robots one server streams from. Keep both listeners'
    /// caps under the process's file-descriptor limit.
    pub max_connections: usize,
    /// Most open connections of one client address per listener (1..=100000, default 256):
    /// beyond it the address's newest connection is closed at once, so one client cannot take
    /// the file descriptors of all (raise it for many robots behind one NAT address).
    pub max_connections_per_address: usize,
    /// Most TLS handshakes in progress from one client address (1..=256, default 64, of the 256
    /// the server runs at once): beyond it the address's newest connection is closed at once, so
    /// silent TLS clients of one address cannot stall everybody's handshakes.
    pub max_handshakes_per_address: usize,
    /// A connection that moves no byte either way for this long is closed, seconds (1..=86400,
    /// default 120). Pose streams send keep-alives every 15 s, so subscribers stay.
    pub idle_timeout_s: u64,
    /// Longest a REST client may take to send a request's headers, seconds (1..=3600, default
    /// 20): a client that trickles header bytes (slowloris) keeps its connection busy but is
    /// closed at this deadline. Keep-alive connections between requests fall under
    /// `idle_timeout_s`.
    pub header_read_timeout_s: u64,
    /// Most live stream tokens one API key holds (1..=100000, default 100); beyond it that key's
    /// minting is refused (409) until one expires, while other keys still mint.
    pub max_stream_tokens_per_key: usize,
    /// Most live stream tokens of all keys together (1..=1000000, default 10000, at least
    /// `max_stream_tokens_per_key`).
    pub max_stream_tokens: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_body_bytes: 8 * 1024 * 1024,
            max_grpc_message_bytes: 64 * 1024,
            max_leds_per_observation: 64,
            max_trajectory_rows: 10_000,
            max_clock_skew_s: 3600,
            max_connections: 4096,
            max_connections_per_address: 256,
            max_handshakes_per_address: 64,
            idle_timeout_s: 120,
            header_read_timeout_s: 20,
            max_stream_tokens_per_key: 100,
            max_stream_tokens: 10_000,
        }
    }
}

impl Limits {
    /// Checks the stream-token caps; the error names the setting.
    fn validate_stream_tokens(&self) -> Result<(), SettingError> {
        SettingError::in_range(
            "limits.max_stream_tokens_per_key",
            self.max_stream_tokens_per_key,
            1..=100_000,
            "",
        )?;
        SettingError::in_range(
            "limits.max_stream_tokens",
            self.max_stream_tokens,
            1..=1_000_000,
            "",
        )?;
        if self.max_stream_tokens < self.max_stream_tokens_per_key {
            return Err(SettingError::new(
                "limits.max_stream_tokens",
                format!(
                    "({}) must be at least limits.max_stream_tokens_per_key ({})",
                    self.max_stream_tokens, self.max_stream_tokens_per_key
                ),
            ));
        }
        Ok(())
    }

    /// Checks the limits; the error names the setting.
    fn validate(&self) -> Result<(), SettingError> {
        let l = self;
        for (field, v) in [
            ("limits.max_body_bytes", l.max_body_bytes),
            ("limits.max_grpc_message_bytes", l.max_grpc_message_bytes),
        ] {
            if v < 1024 {
                return Err(SettingError::new(field, "must be ≥ 1024 bytes"));
            }
        }
        SettingError::in_range(
            "limits.max_leds_per_observation",
            l.max_leds_per_observation,
            1..=1024,
            "",
        )?;
        if l.max_trajectory_rows == 0 {
            return Err(SettingError::new(
                "limits.max_trajectory_rows",
                "must be ≥ 1",
            ));
        }
        SettingError::in_range("limits.max_connections", l.max_connections, 1..=100_000, "")?;
        SettingError::in_range(
            "limits.idle_timeout_s",
            l.idle_timeout_s,
            1..=86_400,
            "seconds",
        )?;
        SettingError::in_range(
            "limits.header_read_timeout_s",
            l.header_read_timeout_s,
            1..=3600,
            "seconds",
        )?;
        l.validate_stream_tokens()?;
        SettingError::in_range(
            "limits.max_connections_per_address",
            l.max_connections_per_address,
            1..=100_000,
            "",
        )?;
        SettingError::in_range(
            "limits.max_handshakes_per_address",
            l.max_handshakes_per_address,
            1..=256,
            "",
        )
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
    /// Database: a SQLite file or a postgres:// URL [default: asterism.db].
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub db: Option<PathBuf>,
    /// Log filter, e.g. `info` or `asterism_server=debug` [default: info].
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub log_level: Option<String>,
}

impl Config {
    /// Checks the settings that defaults and types cannot; the error names
    /// the setting.
    pub fn validate(&self) -> Result<(), SettingError> {
        self.filter.validate()?;
        self.edge_link.validate()?;
        self.mqtt.validate()?;
        self.cluster.validate()?;
        self.storage.validate()?;
        crate::store::Location::parse(&self.db)
            .map_err(|e| SettingError::new("db", format!("is not usable: {e}")))?;
        let h = &self.history;
        SettingError::in_range("history.batch_rows", h.batch_rows, 1..=100_000, "")?;
        SettingError::in_range(
            "history.flush_interval_ms",
            h.flush_interval_ms,
            10..=60_000,
            "milliseconds",
        )?;
        self.limits.validate()?;
        if !matches!(self.log_format.as_str(), "text" | "json") {
            return Err(SettingError::new(
                "log_format",
                format!("must be `text` or `json` (got `{}`)", self.log_format),
            ));
        }
        if let Some(k) = &self.admin_key
            && k.expose().len() < 16
        {
            return Err(SettingError::new(
                "admin_key",
                "must be at least 16 characters",
            ));
        }
        Ok(())
    }

    /// Merges the layers: defaults, the file named by `flags.config`, the
    /// `ASTERISM_` environment, then the flags.
    pub fn load(flags: &Flags) -> Result<Self, Box<figment::Error>> {
        let mut figment = Figment::from(Serialized::defaults(Config::default()));
        if let Some(path) = &flags.config {
            figment = figment.merge(Toml::file_exact(path));
        }
        figment
            .merge(server_env())
            .merge(Serialized::defaults(flags))
            .extract()
            .map_err(Box::new)
    }

    /// The `ASTERISM_…` variables of the process environment that name no server setting and
    /// are therefore ignored (the edge's `ASTERISM_API_KEY`, `ASTERISM_ROBOT_TOKEN`, or a typo),
    /// for the server to warn about once logging runs.
    pub fn ignored_env_vars() -> Vec<String> {
        let mut names: Vec<String> = std::env::vars_os()
            .filter_map(|(k, _)| k.into_string().ok())
            .filter(|k| {
                k.strip_prefix(ENV_PREFIX)
                    .is_some_and(|rest| rest != "CONFIG" && !is_setting(rest))
            })
            .collect();
        names.sort();
        names
    }
}

/// The prefix of the server's environment variables.
const ENV_PREFIX: &str = "ASTERISM_";

/// Whether an environment key (after the prefix; nested keys joined by `__`) starts with a
/// top-level setting of [`Config`].
fn is_setting(key: &str) -> bool {
    let top = key
        .split("__")
        .next()
        .unwrap_or_default()
        .to_ascii_lowercase();
    TOP_LEVEL_SETTINGS.contains(&top.as_str())
}

/// The top-level keys of [`Config`] (a test checks the list against the struct).
const TOP_LEVEL_SETTINGS: [&str; 15] = [
    "cluster",
    "http_addr",
    "grpc_addr",
    "db",
    "storage",
    "log_level",
    "log_format",
    "admin_key",
    "history",
    "filter",
    "limits",
    "edge_link",
    "metrics",
    "tls",
    "mqtt",
];

/// The `ASTERISM_` environment layer: only variables that name a server setting, so one shell can
/// hold the edge's variables too (they are warned about, see [`Config::ignored_env_vars`]).
fn server_env() -> Env {
    Env::prefixed(ENV_PREFIX)
        .filter(|k| is_setting(k.as_str()))
        .split("__")
}

#[cfg(test)]
// figment's Jail closures return its own (large) error type.
#[allow(clippy::result_large_err)]
mod tests {
    use std::path::Path;

    use super::*;

    #[test]
    fn the_setting_list_matches_the_config() {
        let value = serde_json::to_value(Config::default()).unwrap();
        let mut keys: Vec<&str> = value
            .as_object()
            .unwrap()
            .keys()
            .map(String::as_str)
            .collect();
        keys.sort_unstable();
        let mut listed = TOP_LEVEL_SETTINGS.to_vec();
        listed.sort_unstable();
        assert_eq!(keys, listed);
    }

    #[test]
    fn the_edge_s_variables_are_ignored_not_refused() {
        figment::Jail::expect_with(|jail| {
            jail.set_env("ASTERISM_API_KEY", "ak_from_the_edge_cli");
            jail.set_env("ASTERISM_ROBOT_TOKEN", "rt_from_the_edge_cli");
            jail.set_env("ASTERISM_DB", "from-env.db");
            let c = Config::load(&Flags::default()).map_err(|e| e.to_string())?;
            assert_eq!(c.db, PathBuf::from("from-env.db"));
            let ignored = Config::ignored_env_vars();
            assert!(
                ignored.contains(&"ASTERISM_API_KEY".to_string()),
                "{ignored:?}"
            );
            assert!(
                ignored.contains(&"ASTERISM_ROBOT_TOKEN".to_string()),
                "{ignored:?}"
            );
            assert!(!ignored.iter().any(|k| k == "ASTERISM_DB"), "{ignored:?}");
            Ok(())
        });
    }

    #[test]
    fn the_example_site_configuration_loads_and_validates() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/server.toml");
        let flags = Flags {
            config: Some(path),
            ..Flags::default()
        };
        figment::Jail::expect_with(|_| {
            let c = Config::load(&flags).map_err(|e| e.to_string())?;
            assert_eq!(c.validate(), Ok(()));
            assert!(c.mqtt.enabled && c.tls.as_ref().is_some_and(|t| t.require_client_cert));
            assert_eq!(c.http_addr.to_string(), "0.0.0.0:8443");
            Ok(())
        });
    }

    #[test]
    fn defaults_are_valid_and_documented_addresses() {
        let c = Config::default();
        assert_eq!(c.validate(), Ok(()));
        assert_eq!(c.http_addr.to_string(), "127.0.0.1:8080");
        assert_eq!(c.grpc_addr.to_string(), "127.0.0.1:50051");
        assert_eq!(c.db, PathBuf::from("asterism.db"));
    }

    #[test]
    fn layers_apply_file_then_environment_then_flags() {
        figment::Jail::expect_with(|jail| {
            jail.create_file(
                "asterism.toml",
                "db = \"from-file.db\"\nlog_level = \"debug\"\n[history]\nretention_s = 60\n",
            )?;
            jail.set_env("ASTERISM_DB", "from-env.db");
            jail.set_env("ASTERISM_HISTORY__BATCH_ROWS", "7");
            let mut flags = Flags {
                config: Some("asterism.toml".into()),
                ..Flags::default()
            };
            let c = Config::load(&flags).map_err(|e| e.to_string())?;
            assert_eq!(c.db, PathBuf::from("from-env.db"));
            assert_eq!(c.log_level, "debug");
            assert_eq!(c.history.retention_s, 60);
            assert_eq!(c.history.batch_rows, 7);
            flags.db = Some("from-flag.db".into());
            let c = Config::load(&flags).map_err(|e| e.to_string())?;
            assert_eq!(c.db, PathBuf::from("from-flag.db"));
            Ok(())
        });
    }

    #[test]
    fn unknown_settings_and_bad_values_are_refused_by_name() {
        figment::Jail::expect_with(|jail| {
            jail.create_file("bad.toml", "htp_addr = \"127.0.0.1:1\"\n")?;
            let flags = Flags {
                config: Some("bad.toml".into()),
                ..Flags::default()
            };
            let err = Config::load(&flags).expect_err("unknown key").to_string();
            assert!(err.contains("htp_addr"), "{err}");
            Ok(())
        });
        let refused = |c: &Config| c.validate().expect_err("refused").field;
        let mut c = Config::default();
        c.filter.max_speed_m_s = f64::NAN;
        assert_eq!(refused(&c), "filter.max_speed_m_s");
        let mut c = Config::default();
        c.history.batch_rows = 0;
        assert_eq!(refused(&c), "history.batch_rows");
        let c = Config {
            admin_key: Some(Secret::new("short")),
            ..Config::default()
        };
        assert_eq!(refused(&c), "admin_key");
        let mut c = Config::default();
        c.limits.max_stream_tokens_per_key = 0;
        assert_eq!(refused(&c), "limits.max_stream_tokens_per_key");
        c.limits.max_stream_tokens_per_key = 50;
        c.limits.max_stream_tokens = 10;
        let err = c.validate().unwrap_err();
        assert_eq!(err.field, "limits.max_stream_tokens");
        assert!(
            err.rule.contains("limits.max_stream_tokens_per_key"),
            "{err}"
        );
        let mut c = Config::default();
        c.limits.max_handshakes_per_address = 257;
        assert_eq!(
            c.validate().unwrap_err().to_string(),
            "limits.max_handshakes_per_address must be in 1..=256"
        );
        let mut c = Config::default();
        c.limits.max_grpc_message_bytes = 1023;
        assert_eq!(refused(&c), "limits.max_grpc_message_bytes");
        let mut c = Config::default();
        c.storage.timeout_ms = 10;
        assert_eq!(refused(&c), "storage.timeout_ms");
        let mut c = Config::default();
        c.filter.fix_bias_correlation_m = 0.0;
        assert_eq!(refused(&c), "filter.fix_bias_correlation_m");
        let mut c = Config::default();
        c.filter.fix_bias_correlation_rad = f64::INFINITY;
        assert_eq!(refused(&c), "filter.fix_bias_correlation_rad");
        let mut c = Config::default();
        c.filter.fix_survey_sigma_m = 2.0;
        assert_eq!(refused(&c), "filter.fix_survey_sigma_m");
        let mut c = Config::default();
        c.edge_link.keepalive_timeout_s = 0.5;
        assert_eq!(
            c.validate().unwrap_err().to_string(),
            "edge_link.keepalive_timeout_s must be in 1..=3600 seconds"
        );
    }

    #[test]
    fn secrets_do_not_reach_debug_output() {
        let c = Config {
            admin_key: Some(Secret::new("ak_very_secret_value")),
            ..Config::default()
        };
        assert!(!format!("{c:?}").contains("very_secret"));
    }
}
