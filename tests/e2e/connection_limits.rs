//! Connection caps that hold against one client address: 1,100 half-open connections from
//! 127.0.0.1 against a server with 1,024 file descriptors (`prlimit --nofile=1024`), and 300
//! silent TLS connections from 127.0.0.1, while a client from 127.0.0.2 (another loopback
//! address) keeps being served at once (`limits.max_connections_per_address`,
//! `limits.max_handshakes_per_address`).

use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use asterism::bench::child::{ChildArgs, ChildServer};
use asterism_server::tls::TlsConfig;
use rustls::pki_types::ServerName;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::net::{TcpSocket, TcpStream};

use crate::harness::spawn_app_with_config;
use crate::tls::{ca, client_config, leaf, write};

/// The flooding address and the address of everybody else.
const FLOODER: &str = "127.0.0.1";
const OTHER: &str = "127.0.0.2";

/// A TCP connection to `server` from `source` (any port).
async fn connect_from(source: &str, server: SocketAddr) -> std::io::Result<TcpStream> {
    let socket = TcpSocket::new_v4()?;
    socket.bind(SocketAddr::new(source.parse::<IpAddr>().unwrap(), 0))?;
    socket.connect(server).await
}

/// `GET /healthz` over `io`; true when the answer is `ok`.
async fn healthz(mut io: impl AsyncRead + AsyncWrite + Unpin) -> bool {
    let request = "GET /healthz HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n";
    if io.write_all(request.as_bytes()).await.is_err() {
        return false;
    }
    let mut out = Vec::new();
    let _ = io.read_to_end(&mut out).await;
    let text = String::from_utf8_lossy(&out);
    text.starts_with("HTTP/1.1 200") && text.ends_with("ok")
}

/// `n` connections from [`FLOODER`] that never send a byte.
async fn flood(server: SocketAddr, n: usize) -> Vec<TcpStream> {
    let mut held = Vec::with_capacity(n);
    for i in 0..n {
        let c = tokio::time::timeout(Duration::from_secs(5), connect_from(FLOODER, server))
            .await
            .unwrap_or_else(|_| panic!("connection {i} of the flood was not taken within 5 s"))
            .unwrap();
        held.push(c);
    }
    held
}

/// How many of `conns` the server has closed (each read ends or fails instead of waiting).
async fn closed(conns: &[TcpStream]) -> usize {
    let mut n = 0;
    for c in conns {
        let ready = tokio::time::timeout(Duration::from_millis(2), c.readable()).await;
        let mut byte = [0u8; 1];
        let waiting =
            matches!(c.try_read(&mut byte), Err(e) if e.kind() == std::io::ErrorKind::WouldBlock);
        if ready.is_ok() && !waiting {
            n += 1;
        }
    }
    n
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn half_open_connections_from_one_address_delay_no_other_client() {
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_asterism"));
    let server = ChildServer::spawn_with(&exe, &ChildArgs::default())
        .await
        .expect("a server child starts");
    let limited = std::process::Command::new("prlimit")
        .args(["--pid", &server.pid().to_string(), "--nofile=1024:1024"])
        .status()
        .expect("prlimit runs");
    assert!(limited.success(), "the server gets 1,024 file descriptors");

    let held = flood(server.http, 1100).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let mut slowest = Duration::ZERO;
    for _ in 0..10 {
        let start = Instant::now();
        let answered = tokio::time::timeout(Duration::from_secs(5), async {
            healthz(connect_from(OTHER, server.http).await.unwrap()).await
        })
        .await;
        assert_eq!(answered, Ok(true), "the other client is served");
        slowest = slowest.max(start.elapsed());
    }
    let shut = closed(&held).await;
    eprintln!(
        "half-open flood: {shut} of 1100 flooding connections closed at once; \
         the other address's slowest request took {} ms",
        slowest.as_millis()
    );
    assert!(
        slowest < Duration::from_millis(100),
        "{} ms",
        slowest.as_millis()
    );
    assert!(shut >= 1100 - 256, "only the address's share stays open");
    drop(held);
    server.stop().await.expect("the server stops cleanly");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn silent_tls_connections_from_one_address_do_not_stall_new_clients() {
    let dir = tempfile::tempdir().unwrap();
    let ca = ca("Asterism test CA");
    let (cert_pem, key_pem) = leaf(&ca, &["localhost"]);
    let tls = TlsConfig {
        cert: write(dir.path(), "server.crt", &cert_pem),
        key: write(dir.path(), "server.key", &key_pem),
        client_ca: None,
        require_client_cert: false,
    };
    let app = spawn_app_with_config(move |c| c.tls = Some(tls)).await;
    let connector = tokio_rustls::TlsConnector::from(Arc::new(client_config(&ca.pem)));
    let held = flood(app.http, 300).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let mut slowest = Duration::ZERO;
    for _ in 0..10 {
        let start = Instant::now();
        let answered = tokio::time::timeout(Duration::from_secs(5), async {
            let tcp = connect_from(OTHER, app.http).await.unwrap();
            let name = ServerName::try_from("localhost").unwrap();
            healthz(connector.connect(name, tcp).await.unwrap()).await
        })
        .await;
        assert_eq!(
            answered,
            Ok(true),
            "the other client's handshake runs at once"
        );
        slowest = slowest.max(start.elapsed());
    }
    let shut = closed(&held).await;
    eprintln!(
        "silent TLS flood: {shut} of 300 silent connections closed at once; \
         the other address's slowest handshake and request took {} ms",
        slowest.as_millis()
    );
    assert!(
        slowest < Duration::from_millis(500),
        "{} ms",
        slowest.as_millis()
    );
    assert!(
        shut >= 300 - 64,
        "only the address's share of handshakes waits"
    );
    drop(held);
    app.stop().await;
}
