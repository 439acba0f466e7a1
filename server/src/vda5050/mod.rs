//! VDA 5050 over MQTT (optional, off by default): for each robot, the standard's `visualization`
//! message at a configured rate on `{interface}/{major}/{manufacturer}/{robot}/visualization`, and
//! its `connection` topic following the robot's edge-link state, with the broker's last will for
//! when the server itself goes away. One MQTT client per robot (a last will belongs to a client).

pub mod messages;
mod robot;

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use asterism_model::SettingError;
use rumqttc::{LastWill, MqttOptions, TlsConfiguration, Transport};
use serde::{Deserialize, Serialize};
use tokio::sync::watch;
use tokio::task::JoinHandle;

pub use messages::Version;

use crate::clock::Clock;
use crate::fleet::Fleet;
use crate::secret::Secret;

/// `[mqtt]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MqttConfig {
    /// Publish at all.
    pub enabled: bool,
    /// Broker host name or address.
    pub host: String,
    /// Broker port (1883 plain, 8883 TLS by convention).
    pub port: u16,
    /// User name, if the broker wants one.
    pub username: Option<String>,
    /// Its password (`ASTERISM_MQTT__PASSWORD`).
    pub password: Option<Secret>,
    /// CA certificate(s), PEM, of the broker: TLS to the broker when set.
    pub ca_file: Option<PathBuf>,
    /// The topics' first level (`uagv`).
    pub interface_name: String,
    /// The robots' `manufacturer` in topics and headers.
    pub manufacturer: String,
    /// VDA 5050 version: `2.1.0` or `3.0.0`.
    pub version: String,
    /// `visualization` messages per robot per second, in (0, 50].
    pub visualization_hz: f64,
    /// MQTT keep-alive, seconds: the broker sends the last will after 1.5 of them of silence.
    pub keep_alive_s: u64,
    /// Prefix of the client ids (`{prefix}-{robot}`); distinct per server sharing a broker.
    pub client_id_prefix: String,
}

impl Default for MqttConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            host: "127.0.0.1".into(),
            port: 1883,
            username: None,
            password: None,
            ca_file: None,
            interface_name: "uagv".into(),
            manufacturer: "Asterism".into(),
            version: "2.1.0".into(),
            visualization_hz: 1.0,
            keep_alive_s: 10,
            client_id_prefix: "asterism".into(),
        }
    }
}

/// A topic level: no MQTT wildcard or separator, not empty.
fn check_level(field: &str, v: &str) -> Result<(), SettingError> {
    if v.is_empty() || v.len() > 128 || v.contains(['/', '+', '#', '\0']) {
        return Err(SettingError::new(
            format!("mqtt.{field}"),
            format!("must be 1–128 characters without `/`, `+`, `#` (got `{v}`)"),
        ));
    }
    Ok(())
}

impl MqttConfig {
    /// Checks the settings; the error names the field.
    pub fn validate(&self) -> Result<(), SettingError> {
        if !self.enabled {
            return Ok(());
        }
        Version::parse(&self.version).ok_or_else(|| {
            SettingError::new(
                "mqtt.version",
                format!("must be `2.1.0` or `3.0.0` (got `{}`)", self.version),
            )
        })?;
        check_level("interface_name", &self.interface_name)?;
        check_level("manufacturer", &self.manufacturer)?;
        check_level("client_id_prefix", &self.client_id_prefix)?;
        if self.host.is_empty() {
            return Err(SettingError::new("mqtt.host", "must not be empty"));
        }
        if !(self.visualization_hz > 0.0 && self.visualization_hz <= 50.0) {
            return Err(SettingError::new(
                "mqtt.visualization_hz",
                "must be in (0, 50]",
            ));
        }
        SettingError::in_range("mqtt.keep_alive_s", self.keep_alive_s, 1..=3600, "")?;
        if self.password.is_some() && self.username.is_none() {
            return Err(SettingError::new("mqtt.password", "needs mqtt.username"));
        }
        Ok(())
    }
}

/// The checked settings every robot's session uses.
pub struct Settings {
    /// The validated configuration (topic levels, broker, credentials).
    pub config: MqttConfig,
    tls: Option<Arc<rustls::ClientConfig>>,
    /// The protocol version, parsed from `config.version`.
    pub version: Version,
    /// Time between two visualization messages of one robot.
    pub visualization_period: Duration,
}

impl Settings {
    /// Settings from a validated configuration; reads the broker's CA file.
    pub fn new(config: &MqttConfig) -> Result<Self, String> {
        config.validate().map_err(|e| e.to_string())?;
        let tls = match &config.ca_file {
            None => None,
            Some(path) => Some(Arc::new(broker_tls(path)?)),
        };
        Ok(Self {
            version: Version::parse(&config.version).unwrap_or(Version::V2_1),
            visualization_period: Duration::from_secs_f64(1.0 / config.visualization_hz),
            tls,
            config: config.clone(),
        })
    }

    /// The MQTT options of `robot`'s client.
    fn options(&self, robot: &str, will: LastWill) -> MqttOptions {
        let c = &self.config;
        let mut o = MqttOptions::new(format!("{}-{robot}", c.client_id_prefix), &c.host, c.port);
        o.set_keep_alive(Duration::from_secs(c.keep_alive_s));
        o.set_last_will(will);
        if let Some(user) = &c.username {
            let password = c.password.as_ref().map_or("", |p| p.expose());
            o.set_credentials(user, password);
        }
        if let Some(tls) = &self.tls {
            o.set_transport(Transport::tls_with_config(TlsConfiguration::Rustls(
                tls.clone(),
            )));
        }
        o
    }
}

/// A TLS client configuration trusting the CA certificates in `path`.
fn broker_tls(path: &std::path::Path) -> Result<rustls::ClientConfig, String> {
    let mut roots = rustls::RootCertStore::empty();
    for cert in crate::tls::certificates("mqtt.ca_file", path).map_err(|e| e.to_string())? {
        roots
            .add(cert)
            .map_err(|e| format!("mqtt.ca_file `{}`: {e}", path.display()))?;
    }
    Ok(
        rustls::ClientConfig::builder_with_provider(crate::tls::provider())
            .with_safe_default_protocol_versions()
            .map_err(|e| format!("mqtt.ca_file: {e}"))?
            .with_root_certificates(roots)
            .with_no_client_auth(),
    )
}

/// Starts a session for every robot of `fleet`, and for robots registered later (checked every
/// second), until `stop` turns true; sessions of deleted robots end.
pub fn spawn(
    fleet: Arc<Fleet>,
    settings: Settings,
    clock: Arc<dyn Clock>,
    mut stop: watch::Receiver<bool>,
) -> JoinHandle<()> {
    let settings = Arc::new(settings);
    tokio::spawn(async move {
        let mut sessions: HashMap<String, (watch::Sender<bool>, JoinHandle<()>)> = HashMap::new();
        let mut tick = tokio::time::interval(Duration::from_secs(1));
        loop {
            tokio::select! {
                _ = tick.tick() => {}
                _ = stop.changed() => break,
            }
            let robots = fleet.robots();
            sessions.retain(|id, (end, _)| {
                let keep = robots.iter().any(|r| &r.record.id == id);
                if !keep {
                    let _ = end.send(true);
                }
                keep
            });
            for link in robots {
                if sessions.contains_key(&link.record.id) {
                    continue;
                }
                let (end, ended) = watch::channel(false);
                let id = link.record.id.clone();
                let task = tokio::spawn(robot::run(link, settings.clone(), clock.clone(), ended));
                sessions.insert(id, (end, task));
            }
        }
        // Every robot is reported offline, then the clients disconnect, all at once.
        let deadline = tokio::time::Instant::now() + Duration::from_secs(3);
        for (end, _) in sessions.values() {
            let _ = end.send(true);
        }
        for (_, (_, task)) in sessions {
            let _ = tokio::time::timeout_at(deadline, task).await;
        }
    })
}
