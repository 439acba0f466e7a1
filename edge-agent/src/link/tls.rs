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
    /// The TLS of `[server]`: `None` for an `http://` URL; an `https://` URL needs `ca_file`, and
    /// `client_cert` and `client_key` come together. Errors name the setting.
    pub fn from_config(s: &ServerConfig) -> anyhow::Result<Option<Self>> {
        let https = s.url.starts_with("https://");
        let read = |field: &str, p: &std::path::Path| {
            std::fs::read(p).map_err(|e| anyhow::anyhow!("server.{field} {}: {e}", p.display()))
        };
        if !https {
            anyhow::ensure!(
                s.ca_file.is_none() && s.client_cert.is_none() && s.client_key.is_none(),
                "server.ca_file, client_cert and client_key need an https:// server.url"
            );
            return Ok(None);
        }
        let ca = match &s.ca_file {
            Some(p) => read("ca_file", p)?,
            None => anyhow::bail!("server.ca_file is required with an https:// server.url"),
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
        ServerConfig {
            url: url.into(),
            robot_id: "r".into(),
            token: None,
            ca_file: None,
            client_cert: None,
            client_key: None,
            server_name: None,
        }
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
}
