//! `[server]` of `edge.toml`: where the robot streams — one gRPC address (`url`) or, for failover
//! between servers that share one database, a list of them (`urls`) — and how it proves who it is.

use std::path::PathBuf;

use asterism_model::SettingError;
use serde::Deserialize;

/// The most addresses `server.urls` may list.
pub const MAX_URLS: usize = 16;

/// `[server]`: exactly one of `url` and `urls`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServerConfig {
    /// One gRPC address, e.g. `http://127.0.0.1:50051` (or `urls`).
    pub url: Option<String>,
    /// Several gRPC addresses of servers that share one database, e.g.
    /// `["http://a:50051", "http://b:50051"]` (or `url`): the link starts with the first and moves
    /// to the next one when a server cannot be reached or refuses the stream (at most
    /// [`MAX_URLS`]).
    pub urls: Option<Vec<String>>,
    /// The robot's id as registered.
    pub robot_id: String,
    /// The robot's token; `ASTERISM_ROBOT_TOKEN` when absent.
    pub token: Option<String>,
    /// CA certificate(s), PEM, that the server's certificate must chain to (`https://` addresses).
    pub ca_file: Option<PathBuf>,
    /// This robot's client certificate, PEM, for servers that ask for one (mutual TLS).
    pub client_cert: Option<PathBuf>,
    /// Its private key, PEM.
    pub client_key: Option<PathBuf>,
    /// The name in the servers' certificates, when it is not the address's host (one name for
    /// every address of `urls`).
    pub server_name: Option<String>,
    /// Seconds between HTTP/2 pings on the stream (default [`KEEPALIVE_INTERVAL_S`]): a server
    /// that hangs, or a network that drops everything silently, is noticed by an unanswered ping.
    pub keepalive_interval_s: Option<f64>,
    /// Seconds a ping may go unanswered before the stream is given up and the link moves to the
    /// next address (default [`KEEPALIVE_TIMEOUT_S`]).
    pub keepalive_timeout_s: Option<f64>,
}

/// Default `server.keepalive_interval_s`.
pub const KEEPALIVE_INTERVAL_S: f64 = 10.0;
/// Default `server.keepalive_timeout_s`.
pub const KEEPALIVE_TIMEOUT_S: f64 = 20.0;

impl ServerConfig {
    /// A section with one address (`url`) and no token or TLS, for tests and tools.
    pub fn with_url(url: impl Into<String>, robot_id: impl Into<String>) -> Self {
        Self {
            url: Some(url.into()),
            urls: None,
            robot_id: robot_id.into(),
            token: None,
            ca_file: None,
            client_cert: None,
            client_key: None,
            server_name: None,
            keepalive_interval_s: None,
            keepalive_timeout_s: None,
        }
    }

    /// The HTTP/2 ping interval and the time a ping may go unanswered (the defaults where unset).
    pub fn keepalive(&self) -> (std::time::Duration, std::time::Duration) {
        let secs = std::time::Duration::from_secs_f64;
        (
            secs(self.keepalive_interval_s.unwrap_or(KEEPALIVE_INTERVAL_S)),
            secs(self.keepalive_timeout_s.unwrap_or(KEEPALIVE_TIMEOUT_S)),
        )
    }

    /// The gRPC addresses in the order the link tries them: `url` alone, or `urls`.
    pub fn addresses(&self) -> Vec<String> {
        match (&self.url, &self.urls) {
            (Some(url), _) => vec![url.clone()],
            (None, Some(urls)) => urls.clone(),
            (None, None) => Vec::new(),
        }
    }

    /// The setting that holds address `i` of [`Self::addresses`], for errors: `server.url` or
    /// `server.urls[i]`.
    pub fn address_field(&self, i: usize) -> String {
        if self.url.is_some() {
            "server.url".into()
        } else {
            format!("server.urls[{i}]")
        }
    }

    /// Checks the addresses: exactly one of `url` and `urls`; 1 to [`MAX_URLS`] addresses, each
    /// `http://` or `https://`, a valid URI, and none twice. The error names the field.
    pub fn validate(&self) -> Result<(), SettingError> {
        match (&self.url, &self.urls) {
            (Some(_), Some(_)) => {
                return Err(SettingError::new(
                    "server.urls",
                    "must not be given with server.url: give one of them, not both",
                ));
            }
            (None, None) => {
                return Err(SettingError::new(
                    "server.url",
                    "(one address) or server.urls (a list for failover) is required",
                ));
            }
            (None, Some(urls)) => {
                SettingError::ensure(
                    !urls.is_empty(),
                    "server.urls[0]",
                    "is missing: the list is empty; give at least one address",
                )?;
                SettingError::ensure(
                    urls.len() <= MAX_URLS,
                    &format!("server.urls[{MAX_URLS}]"),
                    format!(
                        "is too many: at most {MAX_URLS} addresses, got {}",
                        urls.len()
                    ),
                )?;
            }
            (Some(_), None) => {}
        }
        for (field, value) in [
            ("server.keepalive_interval_s", self.keepalive_interval_s),
            ("server.keepalive_timeout_s", self.keepalive_timeout_s),
        ] {
            if let Some(v) = value {
                SettingError::ensure(
                    (0.1..=600.0).contains(&v),
                    field,
                    format!("must be in 0.1..=600 seconds, got {v}"),
                )?;
            }
        }
        let addresses = self.addresses();
        for (i, address) in addresses.iter().enumerate() {
            let field = self.address_field(i);
            check_address(address).map_err(|e| SettingError::new(&field, format!("{e:#}")))?;
            let key = same_address_key(address);
            if let Some(first) = addresses[..i]
                .iter()
                .position(|a| same_address_key(a) == key)
            {
                return Err(SettingError::new(
                    field,
                    format!("`{address}` is already server.urls[{first}]"),
                ));
            }
        }
        Ok(())
    }
}

/// One address's rule: `http://` or `https://`, then something tonic can connect to.
fn check_address(address: &str) -> anyhow::Result<()> {
    anyhow::ensure!(
        address.starts_with("http://") || address.starts_with("https://"),
        "`{address}` needs the http:// or https:// scheme (e.g. http://server:50051)"
    );
    let uri: tonic::transport::Uri = address
        .parse()
        .map_err(|e| anyhow::anyhow!("`{address}` is not a valid address: {e}"))?;
    anyhow::ensure!(
        uri.host().is_some_and(|h| !h.is_empty()),
        "`{address}` has no host"
    );
    Ok(())
}

/// What two spellings of one address share: the case-insensitive text without a trailing `/`.
fn same_address_key(address: &str) -> String {
    address.trim_end_matches('/').to_ascii_lowercase()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn server(body: &str) -> anyhow::Result<ServerConfig> {
        Ok(toml::from_str(&format!("{body}\nrobot_id = \"r\"\n"))?)
    }

    fn error(body: &str) -> String {
        let s = server(body).unwrap();
        format!("{:#}", s.validate().unwrap_err())
    }

    #[test]
    fn one_url_is_one_address() {
        let s = server("url = \"http://a:1\"").unwrap();
        s.validate().unwrap();
        assert_eq!(s.addresses(), ["http://a:1"]);
        assert_eq!(s.address_field(0), "server.url");
    }

    #[test]
    fn a_list_keeps_its_order() {
        let s = server("urls = [\"http://b:1\", \"https://a:1\", \"http://c:2/\"]").unwrap();
        s.validate().unwrap();
        assert_eq!(s.addresses(), ["http://b:1", "https://a:1", "http://c:2/"]);
        assert_eq!(s.address_field(2), "server.urls[2]");
    }

    #[test]
    fn both_or_neither_is_an_error_naming_the_fields() {
        let both = error("url = \"http://a:1\"\nurls = [\"http://b:1\"]");
        assert!(
            both.starts_with("server.urls must not be given with server.url"),
            "{both}"
        );
        let neither = error("");
        assert!(neither.contains("server.url") && neither.contains("server.urls"));
    }

    #[test]
    fn bad_entries_name_their_index() {
        let many: Vec<String> = (0..=MAX_URLS)
            .map(|i| format!("\"http://h{i}:1\""))
            .collect();
        let cases = [
            ("urls = []".to_string(), "server.urls[0]", "empty"),
            (
                format!("urls = [{}]", many.join(", ")),
                "server.urls[16]",
                "at most 16",
            ),
            (
                "urls = [\"http://a:1\", \"b:1\"]".into(),
                "server.urls[1]",
                "http:// or https://",
            ),
            (
                "urls = [\"http://a:1\", \"grpc://b:1\"]".into(),
                "server.urls[1]",
                "scheme",
            ),
            (
                "urls = [\"http://a:1\", \"http://b:1\", \"http://A:1/\"]".into(),
                "server.urls[2]",
                "already server.urls[0]",
            ),
            (
                "urls = [\"http://a b:1\"]".into(),
                "server.urls[0]",
                "not a valid",
            ),
            ("url = \"a:1\"".into(), "server.url", "scheme"),
        ];
        for (body, field, rule) in cases {
            let err = error(&body);
            assert!(
                err.starts_with(field) && err.contains(rule),
                "{body}: {err}"
            );
        }
    }

    #[test]
    fn keepalive_defaults_and_limits() {
        let s = server("url = \"http://a:1\"").unwrap();
        let secs = std::time::Duration::from_secs_f64;
        assert_eq!(s.keepalive(), (secs(10.0), secs(20.0)));
        let s = server("url = \"http://a:1\"\nkeepalive_interval_s = 2.5\nkeepalive_timeout_s = 4")
            .unwrap();
        s.validate().unwrap();
        assert_eq!(s.keepalive(), (secs(2.5), secs(4.0)));
        for (body, field) in [
            ("keepalive_interval_s = 0.0", "server.keepalive_interval_s"),
            ("keepalive_timeout_s = 601", "server.keepalive_timeout_s"),
            ("keepalive_timeout_s = nan", "server.keepalive_timeout_s"),
        ] {
            let err = error(&format!("url = \"http://a:1\"\n{body}"));
            assert!(
                err.starts_with(field) && err.contains("0.1..=600"),
                "{body}: {err}"
            );
        }
    }

    #[test]
    fn a_list_of_one_is_allowed_and_unknown_keys_are_not() {
        server("urls = [\"http://a:1\"]")
            .unwrap()
            .validate()
            .unwrap();
        assert!(server("address = \"http://a:1\"").is_err());
    }
}
