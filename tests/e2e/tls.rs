//! TLS on both links against a real server: certificates made for the test (rcgen); a robot
//! streams over TLS with its client certificate and REST answers over HTTPS; a client trusting
//! another CA is refused; an edge without a client certificate is refused when one is required;
//! a SIGHUP with a new certificate on disk keeps the open stream alive while new handshakes get
//! the new certificate.

use std::io;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use asterism_edge::link::{EdgeLink, LinkConfig, LinkTls};
use asterism_server::tls::TlsConfig;
use rcgen::{BasicConstraints, CertificateParams, DnType, IsCa, Issuer, KeyPair};
use rustls::pki_types::pem::PemObject;
use rustls::pki_types::{CertificateDer, ServerName};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

use asterism::synth::demo_map;
use asterism_model::map::MapDocument;

use crate::harness::{ADMIN_KEY, TestApp, spawn_app_with_config, synth_robot};

/// A certificate authority of the test.
pub(crate) struct Ca {
    pub(crate) pem: String,
    issuer: Issuer<'static, KeyPair>,
}

pub(crate) fn ca(name: &str) -> Ca {
    let key = KeyPair::generate().unwrap();
    let mut params = CertificateParams::new(Vec::<String>::new()).unwrap();
    params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    params.distinguished_name.push(DnType::CommonName, name);
    let pem = params.self_signed(&key).unwrap().pem();
    Ca {
        pem,
        issuer: Issuer::new(params, key),
    }
}

/// A certificate for `names` signed by `ca`: (certificate PEM, key PEM).
pub(crate) fn leaf(ca: &Ca, names: &[&str]) -> (String, String) {
    let key = KeyPair::generate().unwrap();
    let names: Vec<String> = names.iter().map(|s| s.to_string()).collect();
    let mut params = CertificateParams::new(names).unwrap();
    params
        .distinguished_name
        .push(DnType::CommonName, "asterism test");
    let cert = params.signed_by(&key, &ca.issuer).unwrap();
    (cert.pem(), key.serialize_pem())
}

pub(crate) fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

/// A TLS client config trusting `ca_pem`.
pub(crate) fn client_config(ca_pem: &str) -> rustls::ClientConfig {
    let mut roots = rustls::RootCertStore::empty();
    for c in CertificateDer::pem_slice_iter(ca_pem.as_bytes()) {
        roots.add(c.unwrap()).unwrap();
    }
    rustls::ClientConfig::builder_with_provider(asterism_server::tls::provider())
        .with_safe_default_protocol_versions()
        .unwrap()
        .with_root_certificates(roots)
        .with_no_client_auth()
}

/// `GET path` over HTTPS: the answer's text and the certificate the server presented.
async fn https_get(
    addr: SocketAddr,
    ca_pem: &str,
    path: &str,
) -> io::Result<(String, CertificateDer<'static>)> {
    https(addr, ca_pem, "GET", path, None).await
}

/// A request over HTTPS with the admin key and an optional JSON body: the whole answer (status
/// line, headers, body) and the certificate the server presented.
async fn https(
    addr: SocketAddr,
    ca_pem: &str,
    method: &str,
    path: &str,
    body: Option<&serde_json::Value>,
) -> io::Result<(String, CertificateDer<'static>)> {
    let connector = tokio_rustls::TlsConnector::from(Arc::new(client_config(ca_pem)));
    let tcp = TcpStream::connect(addr).await?;
    let name = ServerName::try_from("localhost").unwrap();
    let mut tls = connector.connect(name, tcp).await?;
    let presented = tls.get_ref().1.peer_certificates().unwrap()[0].clone();
    let body = body.map(|b| b.to_string()).unwrap_or_default();
    let request = format!(
        "{method} {path} HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\
         Authorization: Bearer {ADMIN_KEY}\r\nContent-Type: application/json\r\n\
         Content-Length: {}\r\n\r\n{body}",
        body.len()
    );
    tls.write_all(request.as_bytes()).await?;
    let mut out = Vec::new();
    match tls.read_to_end(&mut out).await {
        Ok(_) => {}
        Err(e) if e.kind() == io::ErrorKind::UnexpectedEof && !out.is_empty() => {}
        Err(e) => return Err(e),
    }
    Ok((String::from_utf8_lossy(&out).into_owned(), presented))
}

/// A server with TLS on both listeners, edges' client certificates required.
struct Site {
    app: TestApp,
    ca: Ca,
    dir: tempfile::TempDir,
    cert: PathBuf,
    key: PathBuf,
}

async fn site() -> Site {
    let dir = tempfile::tempdir().unwrap();
    let ca = ca("Asterism test site CA");
    let (cert_pem, key_pem) = leaf(&ca, &["localhost", "127.0.0.1"]);
    let cert = write(dir.path(), "server.crt", &cert_pem);
    let key = write(dir.path(), "server.key", &key_pem);
    let client_ca = write(dir.path(), "edge-ca.crt", &ca.pem);
    let tls = TlsConfig {
        cert: cert.clone(),
        key: key.clone(),
        client_ca: Some(client_ca),
        require_client_cert: true,
    };
    let app = spawn_app_with_config(move |c| c.tls = Some(tls)).await;
    Site {
        app,
        ca,
        dir,
        cert,
        key,
    }
}

impl Site {
    /// The demo map `hall` and the robot `amr-1` on it, over HTTPS; returns the map and the token.
    async fn robot(&self) -> (MapDocument, String) {
        let map = demo_map("hall", 4, 3, 2.0);
        let doc = serde_json::to_value(&map).unwrap();
        let (answer, _) = https(self.app.http, &self.ca.pem, "POST", "/v1/maps", Some(&doc))
            .await
            .unwrap();
        assert!(answer.starts_with("HTTP/1.1 201"), "{answer}");
        let robot = serde_json::json!({ "id": "amr-1", "name": "AMR 1", "map_id": "hall" });
        let (answer, _) = https(
            self.app.http,
            &self.ca.pem,
            "POST",
            "/v1/robots",
            Some(&robot),
        )
        .await
        .unwrap();
        assert!(answer.starts_with("HTTP/1.1 201"), "{answer}");
        let body = answer.split("\r\n\r\n").nth(1).unwrap();
        let v: serde_json::Value = serde_json::from_str(body).unwrap();
        (map, v["token"].as_str().unwrap().to_owned())
    }
}

/// The edge link of `robot_id` over TLS, with a client certificate when `identity` is set.
fn edge(site: &Site, token: &str, identity: bool, hello: asterism_proto::v1::Hello) -> EdgeLink {
    let mut config = LinkConfig::new(format!("https://{}", site.app.grpc), token, hello);
    config.backoff_initial = Duration::from_millis(50);
    config.backoff_max = Duration::from_millis(200);
    config.tls = Some(LinkTls {
        ca: site.ca.pem.clone().into_bytes(),
        identity: identity.then(|| {
            let (c, k) = leaf(&site.ca, &["robot-7"]);
            (c.into_bytes(), k.into_bytes())
        }),
        server_name: None,
    });
    EdgeLink::spawn(config)
}

#[tokio::test]
async fn rest_answers_over_https_and_a_client_trusting_another_ca_is_refused() {
    let site = site().await;
    let (answer, _) = https_get(site.app.http, &site.ca.pem, "/readyz")
        .await
        .unwrap();
    assert!(answer.starts_with("HTTP/1.1 200"), "{answer}");
    assert!(answer.ends_with("ready"), "{answer}");

    let other = ca("Somebody else's CA");
    let refused = https_get(site.app.http, &other.pem, "/readyz").await;
    let e = refused.expect_err("a certificate from an unknown CA is refused");
    assert!(e.to_string().contains("UnknownIssuer"), "{e}");

    // Plain HTTP to the TLS port gets nothing.
    let plain = reqwest::get(format!("http://{}/readyz", site.app.http)).await;
    assert!(plain.is_err(), "{plain:?}");
    site.app.stop().await;
}

#[tokio::test]
async fn a_robot_streams_over_mutual_tls_and_an_edge_without_a_certificate_is_refused() {
    let site = site().await;
    let (map, token) = site.robot().await;
    let mut robot = synth_robot(&map, 3);

    let anonymous = edge(&site, &token, false, robot.hello("amr-1"));
    anonymous.send(robot.next_observation()).await.unwrap();
    assert!(
        !anonymous.wait_acked(1, Duration::from_secs(2)).await,
        "an edge without a client certificate is refused"
    );
    assert!(!anonymous.status.borrow().connected);
    anonymous.close(Duration::ZERO).await;

    let link = edge(&site, &token, true, robot.hello("amr-1"));
    let mut last = 0;
    for _ in 0..30 {
        let o = robot.next_observation();
        last = o.seq;
        link.send(o).await.unwrap();
    }
    assert!(link.wait_acked(last, Duration::from_secs(10)).await);
    assert!(link.poses.borrow().is_some(), "poses come back over TLS");
    link.close(Duration::from_secs(1)).await;
    site.app.stop().await;
}

#[tokio::test]
async fn a_sighup_with_a_new_certificate_keeps_the_open_stream() {
    let site = site().await;
    let (map, token) = site.robot().await;
    let mut robot = synth_robot(&map, 4);
    let link = edge(&site, &token, true, robot.hello("amr-1"));
    let mut send = async |n: usize| {
        let mut last = 0;
        for _ in 0..n {
            let o = robot.next_observation();
            last = o.seq;
            link.send(o).await.unwrap();
        }
        assert!(
            link.wait_acked(last, Duration::from_secs(10)).await,
            "acked up to {last}"
        );
    };
    send(10).await;
    let (_, before) = https_get(site.app.http, &site.ca.pem, "/healthz")
        .await
        .unwrap();

    // Renew the certificate on disk, then SIGHUP the process (as `systemctl reload` does).
    let (cert_pem, key_pem) = leaf(&site.ca, &["localhost", "127.0.0.1"]);
    std::fs::write(&site.cert, cert_pem).unwrap();
    std::fs::write(&site.key, key_pem).unwrap();
    let status = std::process::Command::new("kill")
        .args(["-HUP", &std::process::id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let mut renewed = None;
    for _ in 0..50 {
        let (_, now) = https_get(site.app.http, &site.ca.pem, "/healthz")
            .await
            .unwrap();
        if now != before {
            renewed = Some(now);
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert!(
        renewed.is_some(),
        "new handshakes present the new certificate"
    );

    // The stream opened before the reload goes on, without a reconnection.
    send(10).await;
    assert_eq!(
        link.status.borrow().connects,
        1,
        "{:?}",
        link.status.borrow()
    );
    link.close(Duration::from_secs(1)).await;
    drop(site.dir);
    site.app.stop().await;
}
