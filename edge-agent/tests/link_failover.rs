//! The edge link against fake servers that share one "database" (the highest stored sequence
//! number): a server that refuses the robot with UNAVAILABLE (another holds its lease) hands it to
//! the next address at once, and a server that dies under an open stream costs no back-off — the
//! next server acknowledges the replayed observations within 3 s; a server that hangs behind a
//! network that silently stops carrying anything (a frozen TCP relay) is given up when its HTTP/2
//! ping goes unanswered, and the next server gets the replay. The back-off is set to 30 s, so any
//! wait would fail the tests.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use asterism_edge::link::{EdgeLink, LinkConfig};
use asterism_proto::v1 as pb;
use pb::edge_link_server::{EdgeLink as EdgeLinkService, EdgeLinkServer};
use tokio::sync::mpsc;
use tokio_stream::wrappers::{ReceiverStream, TcpListenerStream};
use tonic::{Request, Response, Status, Streaming};

/// A fake server: it acknowledges every observation, or refuses every stream.
#[derive(Clone, Default)]
struct Fake {
    /// Refuse every stream with UNAVAILABLE and this message.
    refuse: Option<String>,
    /// The database the servers share: the highest sequence number stored.
    progress: Arc<AtomicU64>,
    /// The sequence numbers this server received, in order.
    seen: Arc<Mutex<Vec<u64>>>,
    /// Streams asked of this server.
    streams: Arc<AtomicUsize>,
}

fn ack(seq: u64) -> Result<pb::ServerMessage, Status> {
    Ok(pb::ServerMessage {
        body: Some(pb::server_message::Body::Ack(pb::Ack { seq })),
    })
}

#[tonic::async_trait]
impl EdgeLinkService for Fake {
    type LinkStream = ReceiverStream<Result<pb::ServerMessage, Status>>;

    async fn link(
        &self,
        request: Request<Streaming<pb::EdgeMessage>>,
    ) -> Result<Response<Self::LinkStream>, Status> {
        self.streams.fetch_add(1, Ordering::SeqCst);
        if let Some(message) = &self.refuse {
            return Err(Status::unavailable(message.clone()));
        }
        let mut inbound = request.into_inner();
        let first = inbound.message().await?;
        assert!(matches!(
            first.and_then(|m| m.body),
            Some(pb::edge_message::Body::Hello(_))
        ));
        let (tx, rx) = mpsc::channel(64);
        let _ = tx.send(ack(self.progress.load(Ordering::SeqCst))).await;
        let fake = self.clone();
        tokio::spawn(async move {
            while let Ok(Some(m)) = inbound.message().await {
                if let Some(pb::edge_message::Body::Observation(o)) = m.body {
                    fake.seen.lock().unwrap().push(o.seq);
                    fake.progress.fetch_max(o.seq, Ordering::SeqCst);
                    let _ = tx.send(ack(o.seq)).await;
                }
            }
        });
        Ok(Response::new(ReceiverStream::new(rx)))
    }
}

/// A std listener on 127.0.0.1 with a free port, ready for tokio.
fn listener() -> (std::net::TcpListener, String) {
    let l = std::net::TcpListener::bind(SocketAddr::from(([127, 0, 0, 1], 0))).unwrap();
    l.set_nonblocking(true).unwrap();
    let address = format!("http://{}", l.local_addr().unwrap());
    (l, address)
}

async fn serve(fake: Fake, listener: std::net::TcpListener) {
    let listener = tokio::net::TcpListener::from_std(listener).unwrap();
    tonic::transport::Server::builder()
        .add_service(EdgeLinkServer::new(fake))
        .serve_with_incoming(TcpListenerStream::new(listener))
        .await
        .unwrap();
}

/// Serves `fake` on the test's runtime; returns its address.
fn spawn(fake: Fake) -> String {
    let (l, address) = listener();
    tokio::spawn(serve(fake, l));
    address
}

/// Serves `fake` on a runtime of its own, so the test can kill the server, connections and all
/// (as `kill -9` would), by shutting that runtime down.
fn spawn_killable(fake: Fake) -> (String, tokio::runtime::Runtime) {
    let (l, address) = listener();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    rt.spawn(serve(fake, l));
    (address, rt)
}

/// Two fake servers that acknowledge everything and share one "database".
fn two_sharing_a_database() -> (Fake, Fake) {
    let progress = Arc::new(AtomicU64::new(0));
    let a = Fake {
        progress: progress.clone(),
        ..Default::default()
    };
    let b = Fake {
        progress,
        ..Default::default()
    };
    (a, b)
}

fn config(servers: [&str; 2]) -> LinkConfig {
    let hello = pb::Hello {
        robot_id: "r".into(),
        ..Default::default()
    };
    let mut c = LinkConfig::with_servers(servers, "token", hello);
    c.backoff_initial = Duration::from_secs(30);
    c.backoff_max = Duration::from_secs(30);
    c
}

fn observation(seq: u64) -> pb::Observation {
    pb::Observation {
        seq,
        ..Default::default()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_server_that_refuses_the_lease_hands_the_robot_to_the_next_at_once() {
    let progress = Arc::new(AtomicU64::new(0));
    let a = Fake {
        refuse: Some("robot `r` is leased by another server".into()),
        progress: progress.clone(),
        ..Default::default()
    };
    let b = Fake {
        progress,
        ..Default::default()
    };
    let (a_addr, b_addr) = (spawn(a.clone()), spawn(b.clone()));
    let link = EdgeLink::spawn(config([&a_addr, &b_addr]));
    link.send(observation(1)).await.unwrap();
    assert!(link.wait_acked(1, Duration::from_secs(3)).await);
    let status = link.status.borrow().clone();
    assert!(status.connected, "{status:?}");
    assert_eq!(status.server.as_deref(), Some(b_addr.as_str()));
    assert_eq!(status.connects, 1);
    assert_eq!(a.streams.load(Ordering::SeqCst), 1);
    assert_eq!(*b.seen.lock().unwrap(), [1]);
    link.close(Duration::from_secs(1)).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_server_costs_no_back_off_and_the_next_gets_the_replay() {
    let (a, b) = two_sharing_a_database();
    let (a_addr, a_runtime) = spawn_killable(a.clone());
    let b_addr = spawn(b.clone());
    let link = EdgeLink::spawn(config([&a_addr, &b_addr]));
    for seq in 1..=2 {
        link.send(observation(seq)).await.unwrap();
    }
    assert!(link.wait_acked(2, Duration::from_secs(3)).await);
    assert_eq!(
        link.status.borrow().server.as_deref(),
        Some(a_addr.as_str())
    );
    // A stream that has been open a while (longer than failover::STABLE_STREAM).
    tokio::time::sleep(Duration::from_millis(1200)).await;
    a_runtime.shutdown_background();
    for seq in 3..=4 {
        link.send(observation(seq)).await.unwrap();
    }
    assert!(link.wait_acked(4, Duration::from_secs(3)).await);
    let status = link.status.borrow().clone();
    assert_eq!(
        status.server.as_deref(),
        Some(b_addr.as_str()),
        "{status:?}"
    );
    assert_eq!(status.connects, 2);
    assert_eq!(*a.seen.lock().unwrap(), [1, 2]);
    assert_eq!(
        *b.seen.lock().unwrap(),
        [3, 4],
        "the replay starts after the last ack"
    );
    link.close(Duration::from_secs(1)).await;
}

/// A TCP relay to `upstream` that can be frozen: from then on it carries nothing either way and
/// answers nothing, but keeps every connection open — a hung server, or a network that drops
/// everything silently. Returns its address and the switch.
fn freezable_relay(upstream: &str) -> (String, Arc<AtomicBool>) {
    let (l, address) = listener();
    let upstream = upstream.trim_start_matches("http://").to_owned();
    let frozen = Arc::new(AtomicBool::new(false));
    let switch = frozen.clone();
    tokio::spawn(async move {
        let l = tokio::net::TcpListener::from_std(l).unwrap();
        while let Ok((down, _)) = l.accept().await {
            let up = tokio::net::TcpStream::connect(&upstream).await.unwrap();
            let (dr, dw) = down.into_split();
            let (ur, uw) = up.into_split();
            tokio::spawn(carry(dr, uw, frozen.clone()));
            tokio::spawn(carry(ur, dw, frozen.clone()));
        }
    });
    (address, switch)
}

/// Copies `from` to `to` until either closes; once `frozen`, holds both open and copies nothing.
async fn carry(
    mut from: tokio::net::tcp::OwnedReadHalf,
    mut to: tokio::net::tcp::OwnedWriteHalf,
    frozen: Arc<AtomicBool>,
) {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut buf = vec![0u8; 16 * 1024];
    loop {
        let n = match from.read(&mut buf).await {
            Ok(0) | Err(_) => return,
            Ok(n) => n,
        };
        if frozen.load(Ordering::SeqCst) {
            // Both halves stay open, in scope, for good.
            std::future::pending::<()>().await;
        }
        if to.write_all(&buf[..n]).await.is_err() {
            return;
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_server_that_hangs_is_given_up_at_its_unanswered_ping() {
    let (a, b) = two_sharing_a_database();
    let (a_addr, frozen) = freezable_relay(&spawn(a.clone()));
    let b_addr = spawn(b.clone());
    let mut c = config([&a_addr, &b_addr]);
    c.keepalive_interval = Duration::from_millis(200);
    c.keepalive_timeout = Duration::from_millis(500);
    let link = EdgeLink::spawn(c);
    for seq in 1..=2 {
        link.send(observation(seq)).await.unwrap();
    }
    assert!(link.wait_acked(2, Duration::from_secs(3)).await);
    // Longer than failover::STABLE_STREAM, so the move costs no back-off.
    tokio::time::sleep(Duration::from_millis(1200)).await;
    frozen.store(true, Ordering::SeqCst);
    for seq in 3..=4 {
        link.send(observation(seq)).await.unwrap();
    }
    assert!(
        link.wait_acked(4, Duration::from_secs(5)).await,
        "still waiting on the hung server: {:?}",
        link.status.borrow()
    );
    let status = link.status.borrow().clone();
    assert_eq!(
        status.server.as_deref(),
        Some(b_addr.as_str()),
        "{status:?}"
    );
    assert_eq!(
        *a.seen.lock().unwrap(),
        [1, 2],
        "the hung server saw no more"
    );
    assert_eq!(
        *b.seen.lock().unwrap(),
        [3, 4],
        "the replay starts after the last ack"
    );
    link.close(Duration::from_secs(1)).await;
}
