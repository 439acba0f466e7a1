//! Accepted connections, plain or TLS, for both servers. The accept loop hands each TCP
//! connection's TLS handshake to a task of its own (with a deadline), so a slow or silent client
//! cannot hold up the others; finished connections reach the server through a channel.
//!
//! Every listener holds at most [`ConnLimits::max_connections`] connections (the loop stops
//! accepting at the cap, leaving newcomers in the kernel's backlog), and a connection that moves
//! no byte either way for [`ConnLimits::idle_timeout`] is closed: a raw TCP connection, a bare
//! HTTP/2 preface or an abandoned keep-alive cannot pin a file descriptor for ever. Server-sent
//! event and WebSocket streams send keep-alives, so idle subscribers stay.
//!
//! Each client address holds at most [`ConnLimits::max_per_address`] of those connections and
//! [`ConnLimits::max_handshakes_per_address`] of the TLS handshakes in progress; a connection
//! beyond its address's share is closed as soon as it is accepted. So one address flooding the
//! port with half-open or silent TLS connections exhausts neither the file descriptors nor the
//! handshake slots, and the loop keeps accepting everybody else's connections at once.

use std::io;
use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};
use std::time::Duration;

use std::future::Future;

use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{OwnedSemaphorePermit, Semaphore, mpsc};
use tokio::task::JoinHandle;
use tokio::time::{Instant, Sleep};
use tokio_rustls::TlsAcceptor;
use tokio_rustls::server::TlsStream;

use super::peers::{AddressSlot, PerAddress};
use super::{Side, Tls};

/// A connection's places: under the listener's cap and under its address's share.
type Admitted = (OwnedSemaphorePermit, AddressSlot);

/// Longest a TLS handshake may take.
const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(10);
/// Most handshakes in progress at once; further connections wait to be accepted.
const MAX_HANDSHAKES: usize = 256;
/// Connections accepted but not yet taken by the server.
const BACKLOG: usize = 128;

/// Limits on the connections of one listener (`[limits]` settings).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConnLimits {
    /// Most open connections at once.
    pub max_connections: usize,
    /// A connection with no byte read or written for this long is closed.
    pub idle_timeout: Duration,
    /// Most open connections of one client address.
    pub max_per_address: usize,
    /// Most TLS handshakes in progress of one client address.
    pub max_handshakes_per_address: usize,
}

/// The transport of an accepted connection.
enum Io {
    /// Plain TCP.
    Plain(TcpStream),
    /// TLS over TCP.
    Tls(Box<TlsStream<TcpStream>>),
}

/// One accepted connection: its transport, its place under the listener's cap and its idle timer.
pub struct Conn {
    io: Io,
    _permit: OwnedSemaphorePermit,
    _address: AddressSlot,
    idle: Pin<Box<Sleep>>,
    timeout: Duration,
    /// When the idle timer was last pushed back (it is pushed back at most every 1/8 of the
    /// timeout, not on every read).
    pushed: Instant,
}

impl Conn {
    fn new(io: Io, (permit, address): Admitted, timeout: Duration) -> Self {
        let now = Instant::now();
        Self {
            io,
            _permit: permit,
            _address: address,
            idle: Box::pin(tokio::time::sleep_until(now + timeout)),
            timeout,
            pushed: now,
        }
    }

    /// Fails once the connection has been idle for its timeout (registering the timer's waker
    /// otherwise).
    fn check_idle(&mut self, cx: &mut Context<'_>) -> io::Result<()> {
        if self.idle.as_mut().poll(cx).is_ready() {
            return Err(io::Error::new(
                io::ErrorKind::TimedOut,
                "connection idle too long",
            ));
        }
        Ok(())
    }

    /// Bytes moved: push the idle deadline back.
    fn active(&mut self) {
        let now = Instant::now();
        if now.duration_since(self.pushed) >= self.timeout / 8 {
            self.pushed = now;
            self.idle.as_mut().reset(now + self.timeout);
        }
    }
}

impl AsyncRead for Conn {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        this.check_idle(cx)?;
        let before = buf.filled().len();
        let r = match &mut this.io {
            Io::Plain(s) => Pin::new(s).poll_read(cx, buf),
            Io::Tls(s) => Pin::new(s.as_mut()).poll_read(cx, buf),
        };
        if matches!(r, Poll::Ready(Ok(()))) && buf.filled().len() > before {
            this.active();
        }
        r
    }
}

impl AsyncWrite for Conn {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        let this = self.get_mut();
        this.check_idle(cx)?;
        let r = match &mut this.io {
            Io::Plain(s) => Pin::new(s).poll_write(cx, buf),
            Io::Tls(s) => Pin::new(s.as_mut()).poll_write(cx, buf),
        };
        if matches!(r, Poll::Ready(Ok(n)) if n > 0) {
            this.active();
        }
        r
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        match &mut self.get_mut().io {
            Io::Plain(s) => Pin::new(s).poll_flush(cx),
            Io::Tls(s) => Pin::new(s.as_mut()).poll_flush(cx),
        }
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        match &mut self.get_mut().io {
            Io::Plain(s) => Pin::new(s).poll_shutdown(cx),
            Io::Tls(s) => Pin::new(s.as_mut()).poll_shutdown(cx),
        }
    }

    fn poll_write_vectored(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        let this = self.get_mut();
        this.check_idle(cx)?;
        let r = match &mut this.io {
            Io::Plain(s) => Pin::new(s).poll_write_vectored(cx, bufs),
            Io::Tls(s) => Pin::new(s.as_mut()).poll_write_vectored(cx, bufs),
        };
        if matches!(r, Poll::Ready(Ok(n)) if n > 0) {
            this.active();
        }
        r
    }

    fn is_write_vectored(&self) -> bool {
        match &self.io {
            Io::Plain(s) => s.is_write_vectored(),
            Io::Tls(s) => s.is_write_vectored(),
        }
    }
}

impl Conn {
    fn tcp(&self) -> &TcpStream {
        match &self.io {
            Io::Plain(s) => s,
            Io::Tls(s) => s.get_ref().0,
        }
    }
}

impl tonic::transport::server::Connected for Conn {
    type ConnectInfo = tonic::transport::server::TcpConnectInfo;

    fn connect_info(&self) -> Self::ConnectInfo {
        tonic::transport::server::TcpConnectInfo {
            local_addr: self.tcp().local_addr().ok(),
            remote_addr: self.tcp().peer_addr().ok(),
        }
    }
}

/// The connections of one listener, as axum's [`Listener`](axum::serve::Listener) and as a
/// stream for tonic.
pub struct Incoming {
    rx: mpsc::Receiver<(Conn, SocketAddr)>,
    local: SocketAddr,
}

impl Incoming {
    /// The connections as a stream (for tonic's `serve_with_incoming`).
    pub fn into_stream(self) -> impl tokio_stream::Stream<Item = io::Result<Conn>> {
        tokio_stream::StreamExt::map(
            tokio_stream::wrappers::ReceiverStream::new(self.rx),
            |(c, _)| Ok(c),
        )
    }
}

impl axum::serve::Listener for Incoming {
    type Io = Conn;
    type Addr = SocketAddr;

    async fn accept(&mut self) -> (Conn, SocketAddr) {
        match self.rx.recv().await {
            Some(c) => c,
            // The accept loop ended (shutdown): accept nothing more.
            None => std::future::pending().await,
        }
    }

    fn local_addr(&self) -> io::Result<SocketAddr> {
        Ok(self.local)
    }
}

/// Starts accepting on `listener`: plain TCP, or TLS with `tls`'s current configuration for
/// `side`. `no_delay` turns Nagle's algorithm off. The task ends when the server stops taking
/// connections; abort it to close the port at once.
pub fn accept(
    listener: TcpListener,
    tls: Option<Arc<Tls>>,
    (side, no_delay): (Side, bool),
    limits: ConnLimits,
) -> io::Result<(Incoming, JoinHandle<()>)> {
    let local = listener.local_addr()?;
    let (tx, rx) = mpsc::channel(BACKLOG);
    let task = tokio::spawn(accept_loop(listener, tls, (side, no_delay), limits, tx));
    Ok((Incoming { rx, local }, task))
}

/// A permit under the listener's cap, waiting (and saying so once) while the cap is reached.
async fn slot(
    open: &Arc<Semaphore>,
    limits: &ConnLimits,
    side: Side,
) -> Option<OwnedSemaphorePermit> {
    if let Ok(p) = open.clone().try_acquire_owned() {
        return Some(p);
    }
    tracing::warn!(
        ?side,
        max = limits.max_connections,
        "connection cap reached; new connections wait (limits.max_connections)"
    );
    open.clone().acquire_owned().await.ok()
}

/// The listener's caps: open connections, handshakes, and each address's share of both.
struct Caps {
    open: Arc<Semaphore>,
    handshakes: Arc<Semaphore>,
    per_address: Arc<PerAddress>,
    handshakes_per_address: Arc<PerAddress>,
}

impl Caps {
    fn new(limits: &ConnLimits) -> Self {
        Self {
            open: Arc::new(Semaphore::new(limits.max_connections.max(1))),
            handshakes: Arc::new(Semaphore::new(MAX_HANDSHAKES)),
            per_address: PerAddress::new(
                "connections",
                "limits.max_connections_per_address",
                limits.max_per_address,
            ),
            handshakes_per_address: PerAddress::new(
                "TLS handshakes",
                "limits.max_handshakes_per_address",
                limits.max_handshakes_per_address,
            ),
        }
    }
}

/// The next connection whose address is within its share, with its places; the connections of
/// addresses beyond theirs are closed on the way. `None` once the listener is closed.
async fn admit(
    listener: &TcpListener,
    caps: &Caps,
    limits: &ConnLimits,
    side: Side,
) -> Option<(TcpStream, SocketAddr, Admitted)> {
    let permit = slot(&caps.open, limits, side).await?;
    loop {
        let (tcp, peer) = match listener.accept().await {
            Ok(c) => c,
            Err(e) => {
                // Out of file descriptors and the like: wait instead of spinning.
                tracing::warn!(error = %e, "accepting a connection failed");
                tokio::time::sleep(Duration::from_millis(100)).await;
                continue;
            }
        };
        match caps.per_address.try_take(peer.ip()) {
            Some(address) => return Some((tcp, peer, (permit, address))),
            // Closed at once: its descriptor is free again for the next client.
            None => drop(tcp),
        }
    }
}

async fn accept_loop(
    listener: TcpListener,
    tls: Option<Arc<Tls>>,
    (side, no_delay): (Side, bool),
    limits: ConnLimits,
    tx: mpsc::Sender<(Conn, SocketAddr)>,
) {
    let caps = Caps::new(&limits);
    loop {
        let Some((tcp, peer, admitted)) = admit(&listener, &caps, &limits, side).await else {
            return;
        };
        if no_delay && let Err(e) = tcp.set_nodelay(true) {
            tracing::warn!(error = %e, "cannot disable Nagle's algorithm on a connection");
        }
        let Some(tls) = &tls else {
            let conn = Conn::new(Io::Plain(tcp), admitted, limits.idle_timeout);
            if tx.send((conn, peer)).await.is_err() {
                return;
            }
            continue;
        };
        // An address that holds its share of handshakes waits for none: its newest is closed.
        let Some(own) = caps.handshakes_per_address.try_take(peer.ip()) else {
            continue;
        };
        let Ok(handshake) = caps.handshakes.clone().acquire_owned().await else {
            return;
        };
        let acceptor = TlsAcceptor::from(tls.current(side));
        tokio::spawn(handshake_then_hand_over(
            (acceptor, tcp, peer),
            (handshake, own),
            admitted,
            limits.idle_timeout,
            tx.clone(),
        ));
        if tx.is_closed() {
            return;
        }
    }
}

/// Runs one TLS handshake (within [`HANDSHAKE_TIMEOUT`], holding its handshake slots) and hands
/// the connection to the server.
async fn handshake_then_hand_over(
    (acceptor, tcp, peer): (TlsAcceptor, TcpStream, SocketAddr),
    slots: (OwnedSemaphorePermit, AddressSlot),
    admitted: Admitted,
    idle: Duration,
    done: mpsc::Sender<(Conn, SocketAddr)>,
) {
    let handshake = tokio::time::timeout(HANDSHAKE_TIMEOUT, acceptor.accept(tcp)).await;
    drop(slots);
    match handshake {
        Ok(Ok(stream)) => {
            let conn = Conn::new(Io::Tls(Box::new(stream)), admitted, idle);
            let _ = done.send((conn, peer)).await;
        }
        Ok(Err(e)) => tracing::info!(%peer, error = %e, "TLS handshake refused"),
        Err(_) => tracing::info!(%peer, "TLS handshake timed out"),
    }
}
