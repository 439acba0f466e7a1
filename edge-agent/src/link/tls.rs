//! TLS of the edge link: the server is verified against the CA file of `edge.toml`, and the
//! robot presents its client certificate when one is configured (mutual TLS).

use crate::config::ServerConfig;

/// TLS settings of the edge link, PEM contents.
#[derive(Debug, Clone)]
pub struct LinkTls {
    /// CA certificates the server's certificate must chain to.
    pub ca: Vec<u8>,
    /// This edge's client certificate and key (mutual TLS), if the server asks for one.
    pub identity: Option<(Vec<u8>, Vec<u8>)>,
    /// The name the server's certificate carries, when it is not the address's host.
    pub server_name: Option<String>,
}

impl LinkTls {
    /// The TLS of `[server]`: `None` when every address is `http://`; an `https://` address
    /// needs `ca_file`, and `client_cert` and `client_key` come together. The settings serve
    /// every address, so with any of them set every address must be `https://` (a list never
    /// mixes the two). Errors name the setting and, for a list, the address (`server.urls[i]`).
    pub fn from_config(s: &ServerConfig) -> anyhow::Result<Option<Self>> {
        let addresses = s.addresses();
        let https = |a: &String| a.starts_with("https://");
        let read = |field: &str, p: &std::path::Path| {
            std::fs::read(p).map_err(|e| anyhow::anyhow!("server.{field} {}: {e}", p.display()))
        };
        let tls_set = s.ca_file.is_some() || s.client_cert.is_some() || s.client_key.is_some();
        if tls_set && let Some(i) = addresses.iter().position(|a| !https(a)) {
            anyhow::bail!(
                "server.ca_file, client_cert and client_key need an https:// {}",
                s.address_field(i)
            );
        }
        let Some(first) = addresses.iter().position(https) else {
            return Ok(None);
        };
        let ca = match &s.ca_file {
            Some(p) => read("ca_file", p)?,
            None => anyhow::bail!(
                "server.ca_file is required with an https:// {}",
                s.address_field(first)
            ),
        };
        let identity = match (&s.client_cert, &s.client_key) {
            (Some(c), Some(k)) => Some((read("client_cert", c)?, read("client_key", k)?)),
            (None, None) => None,
            _ => anyhow::bail!("server.client_cert and server.client_key come together"),
        };
        Ok(Some(Self {
            ca,
            identity,
            server_name: s.server_name.clone(),
        }))
    }

    /// tonic's client TLS settings.
    pub(super) fn client_config(&self) -> tonic::transport::ClientTlsConfig {
        use tonic::transport::{Certificate, ClientTlsConfig, Identity};
        let mut c = ClientTlsConfig::new().ca_certificate(Certificate::from_pem(&self.ca));
        if let Some((cert, key)) = &self.identity {
            c = c.identity(Identity::from_pem(cert, key));
        }
        if let Some(name) = &self.server_name {
            c = c.domain_name(name.clone());
        }
        c
    }
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    use super::*;

    fn server(url: &str) -> ServerConfig {
        ServerConfig::with_url(url, "r")
    }

    fn servers(urls: &[&str]) -> ServerConfig {
        let mut s = server("http://unused:1");
        s.url = None;
        s.urls = Some(urls.iter().map(|u| u.to_string()).collect());
        s
    }

    fn error(s: &ServerConfig) -> String {
        LinkTls::from_config(s).unwrap_err().to_string()
    }

    #[test]
    fn plain_urls_take_no_tls_and_https_needs_its_ca() {
        assert!(
            LinkTls::from_config(&server("http://h:1"))
                .unwrap()
                .is_none()
        );
        let mut s = server("http://h:1");
        s.ca_file = Some("ca.crt".into());
        assert!(error(&s).contains("need an https://"));
        assert!(error(&server("https://h:1")).contains("server.ca_file is required"));
    }

    #[test]
    fn files_are_read_and_the_client_pair_comes_together() {
        let dir = tempfile::tempdir().unwrap();
        let ca: PathBuf = dir.path().join("ca.crt");
        std::fs::write(&ca, "CA PEM").unwrap();
        let mut s = server("https://h:1");
        s.ca_file = Some(ca.clone());
        s.client_cert = Some(ca.clone());
        assert!(error(&s).contains("come together"));
        s.client_key = Some(dir.path().join("missing.key"));
        assert!(error(&s).contains("server.client_key"));
        s.client_key = Some(ca);
        let tls = LinkTls::from_config(&s).unwrap().unwrap();
        assert_eq!(tls.ca, b"CA PEM");
        assert!(tls.identity.is_some());
    }

    #[test]
    fn every_https_address_of_a_list_follows_the_rules() {
        assert!(
            LinkTls::from_config(&servers(&["http://a:1", "http://b:1"]))
                .unwrap()
                .is_none()
        );
        let err = error(&servers(&["http://a:1", "https://b:1"]));
        assert!(err.contains("server.ca_file is required with an https:// server.urls[1]"));
        let dir = tempfile::tempdir().unwrap();
        let ca = dir.path().join("ca.crt");
        std::fs::write(&ca, "CA PEM").unwrap();
        let mut s = servers(&["https://a:1", "http://b:1"]);
        s.ca_file = Some(ca.clone());
        assert!(error(&s).contains("need an https:// server.urls[1]"));
        let mut s = servers(&["https://a:1", "https://b:1"]);
        s.ca_file = Some(ca);
        s.client_key = Some(dir.path().join("robot.key"));
        assert!(error(&s).contains("come together"));
        s.client_key = None;
        assert!(LinkTls::from_config(&s).unwrap().is_some());
    }
}
