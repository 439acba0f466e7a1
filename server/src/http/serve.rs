//! The REST server's connection loop: the router on hyper's automatic HTTP/1.1 or HTTP/2
//! connections (WebSocket upgrades included), with the deadlines `axum::serve` leaves unset.
//!
//! `axum::serve` gives hyper no timer, so hyper's HTTP/1 header read timeout never fires and a
//! client that trickles a request's headers a byte at a time (slowloris) holds its connection
//! for as long as it likes — each byte also resets the listener's idle timer. Here every
//! connection gets the timer, the configured header deadline, and a graceful shutdown.

use std::future::Future;
use std::time::Duration;

use axum::Router;
use axum::serve::Listener;
use hyper_util::rt::{TokioExecutor, TokioIo, TokioTimer};
use hyper_util::server::conn::auto::Builder;
use hyper_util::server::graceful::GracefulShutdown;
use hyper_util::service::TowerToHyperService;

use crate::tls::Incoming;

/// Serves `router` on the connections of `incoming` until `stop` completes, then waits for the
/// open connections to finish their requests (streams end when the fleet's events close).
/// `header_read_timeout` bounds the time from a request's first byte to its last header.
pub async fn serve(
    mut incoming: Incoming,
    router: Router,
    header_read_timeout: Duration,
    stop: impl Future<Output = ()>,
) -> std::io::Result<()> {
    let mut builder = Builder::new(TokioExecutor::new());
    builder
        .http1()
        .timer(TokioTimer::new())
        .header_read_timeout(header_read_timeout);
    // The CONNECT protocol carries WebSockets over HTTP/2 (RFC 8441).
    builder
        .http2()
        .timer(TokioTimer::new())
        .enable_connect_protocol();
    let graceful = GracefulShutdown::new();
    let mut stop = std::pin::pin!(stop);
    loop {
        let (io, peer) = tokio::select! {
            conn = incoming.accept() => conn,
            () = &mut stop => break,
        };
        let service = TowerToHyperService::new(router.clone());
        let conn = builder
            .serve_connection_with_upgrades(TokioIo::new(io), service)
            .into_owned();
        let conn = graceful.watch(conn);
        tokio::spawn(async move {
            if let Err(e) = conn.await {
                tracing::debug!(%peer, error = %e, "REST connection ended with an error");
            }
        });
    }
    graceful.shutdown().await;
    Ok(())
}
