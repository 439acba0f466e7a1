//! TLS on the REST and the gRPC listener (rustls with the ring provider): the certificate chain and
//! key from PEM files, optional client certificates for the edges (mutual TLS, gRPC only), and a
//! reload from the same files (SIGHUP) that later handshakes use while open connections keep
//! theirs, so robot streams stay up across a certificate renewal.

mod conn;
mod peers;

use std::path::{Path, PathBuf};
use std::sync::{Arc, RwLock};

use rustls::RootCertStore;
use rustls::crypto::CryptoProvider;
use rustls::pki_types::pem::PemObject;
use rustls::pki_types::{CertificateDer, PrivateKeyDer};
use rustls::server::WebPkiClientVerifier;
use serde::{Deserialize, Serialize};

pub use conn::{Conn, ConnLimits, Incoming, accept};

/// `[tls]`: where the certificates are. Absent, both listeners speak plain TCP.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TlsConfig {
    /// The server's certificate chain, PEM (leaf first).
    pub cert: PathBuf,
    /// Its private key, PEM (PKCS#8, PKCS#1 or SEC1).
    pub key: PathBuf,
    /// CA certificates (PEM) of the edges' client certificates; gRPC only.
    #[serde(default)]
    pub client_ca: Option<PathBuf>,
    /// With `client_ca`: refuse an edge that presents no certificate (mutual TLS). Without it, a
    /// certificate an edge presents is still verified.
    #[serde(default)]
    pub require_client_cert: bool,
}

/// Why TLS could not be set up; names the file.
#[derive(Debug, thiserror::Error)]
pub enum TlsError {
    /// A file could not be read or holds no usable PEM item.
    #[error("{field} `{}`: {why}", path.display())]
    File {
        /// The setting (`tls.cert`, `tls.key`, `tls.client_ca`, `mqtt.ca_file`).
        field: &'static str,
        /// The file.
        path: PathBuf,
        /// What was wrong.
        why: String,
    },
    /// rustls refused the combination (a key that does not match the certificate, …).
    #[error("tls: {0}")]
    Config(String),
}

/// Which listener a configuration is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// REST: HTTP/1.1, no client certificates.
    Rest,
    /// The edge link: HTTP/2, client certificates per the configuration.
    Grpc,
}

/// The live TLS configurations of both listeners, replaceable while the server runs.
#[derive(Debug)]
pub struct Tls {
    config: TlsConfig,
    rest: RwLock<Arc<rustls::ServerConfig>>,
    grpc: RwLock<Arc<rustls::ServerConfig>>,
}

impl Tls {
    /// Loads the files of `config`.
    pub fn load(config: &TlsConfig) -> Result<Self, TlsError> {
        let (rest, grpc) = build(config)?;
        Ok(Self {
            config: config.clone(),
            rest: RwLock::new(rest),
            grpc: RwLock::new(grpc),
        })
    }

    /// Reads the files again; on success new handshakes use them, on failure the old ones stay
    /// (and the error says why). Open connections are not touched either way.
    pub fn reload(&self) -> Result<(), TlsError> {
        let (rest, grpc) = build(&self.config)?;
        *self.rest.write().unwrap_or_else(|e| e.into_inner()) = rest;
        *self.grpc.write().unwrap_or_else(|e| e.into_inner()) = grpc;
        Ok(())
    }

    /// The configuration new handshakes on `side` use.
    pub fn current(&self, side: Side) -> Arc<rustls::ServerConfig> {
        let slot = match side {
            Side::Rest => &self.rest,
            Side::Grpc => &self.grpc,
        };
        slot.read().unwrap_or_else(|e| e.into_inner()).clone()
    }
}

/// Reloads `tls` on each SIGHUP (`systemctl reload`) until aborted. Without TLS a SIGHUP is only
/// logged: it must not stop the server (its default action would).
pub fn reload_on_hangup(tls: Option<Arc<Tls>>) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
        #[cfg(unix)]
        {
            use tokio::signal::unix::{SignalKind, signal};
            let mut hangups = match signal(SignalKind::hangup()) {
                Ok(s) => s,
                Err(e) => {
                    tracing::warn!(error = %e, "cannot listen for SIGHUP; certificates reload only at restart");
                    return;
                }
            };
            while hangups.recv().await.is_some() {
                match &tls {
                    None => tracing::info!("SIGHUP: no TLS configured, nothing to reload"),
                    Some(t) => match t.reload() {
                        Ok(()) => {
                            tracing::info!(cert = %t.config.cert.display(), "SIGHUP: TLS certificates reloaded; open connections keep theirs")
                        }
                        Err(e) => {
                            tracing::error!(error = %e, "SIGHUP: TLS reload failed; the previous certificates stay in use")
                        }
                    },
                }
            }
        }
        #[cfg(not(unix))]
        drop(tls);
    })
}

/// The crypto provider: ring, which builds with a C compiler alone and is what the edge's tonic
/// client uses. rustls marks it deprecated because it lacks post-quantum key exchange
/// (X25519MLKEM768, aws-lc-rs only); X25519 and the TLS 1.3 suites remain its defaults.
#[allow(deprecated)]
pub fn provider() -> Arc<CryptoProvider> {
    Arc::new(rustls::crypto::ring::default_provider())
}

fn build(
    config: &TlsConfig,
) -> Result<(Arc<rustls::ServerConfig>, Arc<rustls::ServerConfig>), TlsError> {
    let certs = certificates("tls.cert", &config.cert)?;
    let key = PrivateKeyDer::from_pem_file(&config.key).map_err(|e| TlsError::File {
        field: "tls.key",
        path: config.key.clone(),
        why: e.to_string(),
    })?;
    let builder = || {
        rustls::ServerConfig::builder_with_provider(provider())
            .with_safe_default_protocol_versions()
            .map_err(|e| TlsError::Config(e.to_string()))
    };
    let mut rest = builder()?
        .with_no_client_auth()
        .with_single_cert(certs.clone(), key.clone_key())
        .map_err(|e| TlsError::Config(e.to_string()))?;
    rest.alpn_protocols = vec![b"http/1.1".to_vec()];
    let grpc_builder = match &config.client_ca {
        None => builder()?.with_no_client_auth(),
        Some(path) => {
            builder()?.with_client_cert_verifier(client_verifier(path, config.require_client_cert)?)
        }
    };
    let mut grpc = grpc_builder
        .with_single_cert(certs, key)
        .map_err(|e| TlsError::Config(e.to_string()))?;
    grpc.alpn_protocols = vec![b"h2".to_vec()];
    Ok((Arc::new(rest), Arc::new(grpc)))
}

fn client_verifier(
    path: &Path,
    required: bool,
) -> Result<Arc<dyn rustls::server::danger::ClientCertVerifier>, TlsError> {
    let mut roots = RootCertStore::empty();
    for cert in certificates("tls.client_ca", path)? {
        roots.add(cert).map_err(|e| TlsError::File {
            field: "tls.client_ca",
            path: path.to_owned(),
            why: e.to_string(),
        })?;
    }
    let builder = WebPkiClientVerifier::builder_with_provider(Arc::new(roots), provider());
    let builder = if required {
        builder
    } else {
        builder.allow_unauthenticated()
    };
    builder
        .build()
        .map_err(|e| TlsError::Config(format!("tls.client_ca: {e}")))
}

/// Every certificate of a PEM file; at least one. Errors name the setting `field` (`tls.cert`).
pub fn certificates(
    field: &'static str,
    path: &Path,
) -> Result<Vec<CertificateDer<'static>>, TlsError> {
    let fail = |why: String| TlsError::File {
        field,
        path: path.to_owned(),
        why,
    };
    let certs = CertificateDer::pem_file_iter(path)
        .map_err(|e| fail(e.to_string()))?
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| fail(e.to_string()))?;
    if certs.is_empty() {
        return Err(fail("holds no PEM certificate".into()));
    }
    Ok(certs)
}

#[cfg(test)]
mod tests;
