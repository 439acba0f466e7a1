//! The streaming client: one task per robot that keeps the edge link to the
//! server open, streams an observation per frame, trims the replay buffer on
//! acknowledgements, reconnects — to the next of its servers when there are
//! several, with exponential back-off and jitter once each has failed (the rule
//! is in [`super::failover`]) — and replays what the server has not
//! acknowledged, in order.

use std::time::Duration;

use asterism_proto::v1 as pb;
use pb::edge_link_client::EdgeLinkClient;
use tokio::sync::{mpsc, watch};
use tokio::task::JoinHandle;
use tokio::time::Instant;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Code, Request, Status, Streaming};

use super::buffer::{BufferStats, ReplayBuffer};
use super::failover::{Backoff, Outcome, Rotation};

/// How to reach the server and how to behave when it is away.
#[derive(Debug, Clone)]
pub struct LinkConfig {
    /// Server gRPC addresses, e.g. `http://127.0.0.1:50051`, of servers that share one
    /// database: the link starts with the first and moves on in turn when one fails
    /// ([`super::failover`]). An empty list stops the link at once.
    pub servers: Vec<String>,
    /// The robot's token (from its registration).
    pub token: String,
    /// The hello sent at the start of every stream (its `session` should be
    /// fixed for the agent's lifetime so reconnects continue the session).
    pub hello: pb::Hello,
    /// Replay buffer bound, bytes.
    pub buffer_bytes: usize,
    /// First reconnect delay.
    pub backoff_initial: Duration,
    /// Longest reconnect delay.
    pub backoff_max: Duration,
    /// Seed of the jitter.
    pub seed: u64,
    /// TLS to the server (an `https://` address needs it).
    pub tls: Option<super::LinkTls>,
    /// Stamp each hello's `sent_time` with the host clock when it is sent, so the server can
    /// estimate this edge's clock offset (true for robots whose capture times are the host
    /// clock; simulations and fast replays leave it off).
    pub stamp_hello: bool,
    /// Time between HTTP/2 pings on the connection, open stream or not.
    pub keepalive_interval: Duration,
    /// How long a ping may go unanswered before the connection, and its stream, is given up: a
    /// server that hangs or a network that drops everything silently ends the stream here, and
    /// the link moves to the next address.
    pub keepalive_timeout: Duration,
}

impl LinkConfig {
    /// Settings for one server with the defaults: 4 MiB buffer, back-off 0.2 s
    /// doubling up to 10 s, a ping every 10 s that must be answered within 20 s.
    pub fn new(server: impl Into<String>, token: impl Into<String>, hello: pb::Hello) -> Self {
        Self::with_servers([server], token, hello)
    }

    /// Settings for several servers that share one database, tried in this order, with the
    /// defaults of [`Self::new`].
    pub fn with_servers<S: Into<String>>(
        servers: impl IntoIterator<Item = S>,
        token: impl Into<String>,
        hello: pb::Hello,
    ) -> Self {
        Self {
            servers: servers.into_iter().map(Into::into).collect(),
            token: token.into(),
            hello,
            buffer_bytes: 4 << 20,
            backoff_initial: Duration::from_millis(200),
            backoff_max: Duration::from_secs(10),
            seed: 1,
            tls: None,
            stamp_hello: false,
            keepalive_interval: Duration::from_secs(10),
            keepalive_timeout: Duration::from_secs(20),
        }
    }
}

/// What the link is doing, for the robot's own software and for logs.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LinkStatus {
    /// Whether a stream is open.
    pub connected: bool,
    /// Connections made so far.
    pub connects: u64,
    /// The address of the open stream, or while there is none the one last tried (`None`
    /// before the first attempt).
    pub server: Option<String>,
    /// Observations waiting for an acknowledgement.
    pub unacked: usize,
    /// Highest sequence number acknowledged.
    pub acked: u64,
    /// The last failure, for people.
    pub last_error: Option<String>,
    /// What the buffer bound cost.
    pub buffer: BufferStats,
}

/// The running link.
pub struct EdgeLink {
    tx: mpsc::Sender<pb::Observation>,
    /// The latest pose the server sent back.
    pub poses: watch::Receiver<Option<pb::PoseEstimate>>,
    /// The link's state.
    pub status: watch::Receiver<LinkStatus>,
    task: JoinHandle<()>,
}

impl EdgeLink {
    /// Starts the link task.
    pub fn spawn(config: LinkConfig) -> Self {
        let (tx, rx) = mpsc::channel(256);
        let (pose_tx, poses) = watch::channel(None);
        let (status_tx, status) = watch::channel(LinkStatus::default());
        let task = tokio::spawn(run(config, rx, pose_tx, status_tx));
        Self {
            tx,
            poses,
            status,
            task,
        }
    }

    /// Queues an observation for sending (waits only if the link task is
    /// 256 observations behind).
    pub async fn send(&self, obs: pb::Observation) -> Result<(), Status> {
        self.tx
            .send(obs)
            .await
            .map_err(|_| Status::unavailable("edge link task stopped"))
    }

    /// Waits until the server has acknowledged `seq`, at most `within`;
    /// returns whether it did.
    pub async fn wait_acked(&self, seq: u64, within: Duration) -> bool {
        let mut status = self.status.clone();
        tokio::time::timeout(within, status.wait_for(|s| s.acked >= seq))
            .await
            .is_ok_and(|r| r.is_ok())
    }

    /// Stops the link after sending what is queued; waits up to `grace` for
    /// the server to acknowledge it.
    pub async fn close(self, grace: Duration) {
        drop(self.tx);
        let abort = self.task.abort_handle();
        if tokio::time::timeout(grace, self.task).await.is_err() {
            abort.abort();
        }
    }
}

struct Task {
    config: LinkConfig,
    rx: mpsc::Receiver<pb::Observation>,
    pose_tx: watch::Sender<Option<pb::PoseEstimate>>,
    status_tx: watch::Sender<LinkStatus>,
    buffer: ReplayBuffer,
    status: LinkStatus,
    /// The producer is gone: finish once the buffer is acknowledged.
    closing: bool,
}

async fn run(
    config: LinkConfig,
    rx: mpsc::Receiver<pb::Observation>,
    pose_tx: watch::Sender<Option<pb::PoseEstimate>>,
    status_tx: watch::Sender<LinkStatus>,
) {
    let mut backoff = Backoff::new(config.backoff_initial, config.backoff_max, config.seed);
    let mut rotation = Rotation::new(config.servers.len());
    let buffer = ReplayBuffer::new(config.buffer_bytes);
    let mut task = Task {
        config,
        rx,
        pose_tx,
        status_tx,
        buffer,
        status: LinkStatus::default(),
        closing: false,
    };
    if task.config.servers.is_empty() {
        tracing::error!("the edge link has no server address; it stops");
        task.status.last_error = Some("no server address to connect to".into());
        task.publish();
        return;
    }
    loop {
        let from = rotation.index();
        let (outcome, reason) = match task.connect(from).await {
            Ok((out, inbound)) => {
                rotation.opened();
                let opened = Instant::now();
                let Some(status) = task.stream(out, inbound).await else {
                    return;
                };
                let lasted = opened.elapsed();
                (
                    Outcome::of(status.code(), Some(lasted)),
                    task.failed(&status),
                )
            }
            Err(status) => (Outcome::of(status.code(), None), task.failed(&status)),
        };
        if task.closing && task.buffer.is_empty() {
            return;
        }
        let next = rotation.after(outcome);
        let delay = next
            .backoff_step
            .map_or(Duration::ZERO, |step| backoff.delay(step));
        if next.index != from {
            task.switching(from, next.index, &reason, delay);
        }
        if !delay.is_zero() {
            task.wait(delay).await;
        }
    }
}

impl Task {
    fn publish(&mut self) {
        self.status.unacked = self.buffer.len();
        self.status.buffer = self.buffer.stats();
        self.status_tx.send_replace(self.status.clone());
    }

    /// Logs a move from address `from` to address `to`, after `delay`, and why.
    fn switching(&self, from: usize, to: usize, reason: &str, delay: Duration) {
        let servers = &self.config.servers;
        tracing::warn!(
            from = %servers[from],
            to = %servers[to],
            reason,
            delay_ms = delay.as_millis(),
            "edge link switches to the next server"
        );
    }

    /// Records a failed attempt or a broken stream; returns the reason, for people.
    fn failed(&mut self, status: &Status) -> String {
        let what = match status.code() {
            Code::Unauthenticated | Code::PermissionDenied => {
                "the server refused the robot's token"
            }
            Code::Unavailable if status.message().contains("lease") => {
                "another server holds the robot's lease"
            }
            Code::Unavailable if status.message().contains("shutting down") => {
                "the server is shutting down"
            }
            Code::Unavailable => "cannot reach the server",
            _ => "the server ended the stream",
        };
        let server = self.status.server.as_deref().unwrap_or_default();
        tracing::warn!(server, code = ?status.code(), message = status.message(), "{what}; retrying");
        let reason = format!("{what}: {}", status.message());
        self.status.connected = false;
        self.status.last_error = Some(reason.clone());
        self.publish();
        reason
    }

    /// Opens a stream to address `index` and sends the hello; returns the
    /// outbound sender and the inbound stream after the session's first ack.
    async fn connect(
        &mut self,
        index: usize,
    ) -> Result<(mpsc::Sender<pb::EdgeMessage>, Streaming<pb::ServerMessage>), Status> {
        let address = self.config.servers[index].clone();
        self.status.server = Some(address.clone());
        self.publish();
        let mut endpoint = tonic::transport::Endpoint::from_shared(address.clone())
            .map_err(|e| Status::invalid_argument(format!("server address: {e}")))?
            .connect_timeout(Duration::from_secs(5))
            .http2_keep_alive_interval(self.config.keepalive_interval)
            .keep_alive_timeout(self.config.keepalive_timeout)
            .keep_alive_while_idle(true)
            .tcp_keepalive(Some(self.config.keepalive_interval));
        if let Some(tls) = &self.config.tls {
            endpoint = endpoint
                .tls_config(tls.client_config())
                .map_err(|e| Status::invalid_argument(format!("TLS settings: {e}")))?;
        }
        let channel = endpoint
            .connect()
            .await
            .map_err(|e| Status::unavailable(e.to_string()))?;
        let (out, out_rx) = mpsc::channel(64);
        let mut hello = self.config.hello.clone();
        if self.config.stamp_hello {
            let now = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX));
            hello.sent_time = Some(asterism_proto::timestamp_from_ns(now));
        }
        let hello = pb::EdgeMessage {
            body: Some(pb::edge_message::Body::Hello(hello)),
        };
        let _ = out.send(hello).await;
        let mut request = Request::new(ReceiverStream::new(out_rx));
        let auth = format!("Bearer {}", self.config.token)
            .parse()
            .map_err(|_| {
                Status::invalid_argument("token has characters not allowed in metadata")
            })?;
        request.metadata_mut().insert("authorization", auth);
        let mut inbound = EdgeLinkClient::new(channel)
            .link(request)
            .await?
            .into_inner();
        match inbound.message().await? {
            Some(pb::ServerMessage {
                body: Some(pb::server_message::Body::Ack(a)),
            }) => self.acked(a.seq),
            other => {
                return Err(Status::internal(format!(
                    "expected the session's ack first, got {other:?}"
                )));
            }
        }
        self.status.connected = true;
        self.status.connects += 1;
        self.status.last_error = None;
        tracing::info!(server = %address, acked = self.status.acked, replay = self.buffer.len(), "edge link connected");
        self.publish();
        Ok((out, inbound))
    }

    fn acked(&mut self, seq: u64) {
        self.status.acked = self.status.acked.max(seq);
        self.buffer.ack(seq);
    }

    /// Replays the buffer, then streams until the stream breaks (returns
    /// how: reconnect) or the producer is gone and everything is
    /// acknowledged (returns `None`: done).
    async fn stream(
        &mut self,
        out: mpsc::Sender<pb::EdgeMessage>,
        mut inbound: Streaming<pb::ServerMessage>,
    ) -> Option<Status> {
        let closed = || Some(Status::unavailable("the server closed the stream"));
        let wrap = |o: pb::Observation| pb::EdgeMessage {
            body: Some(pb::edge_message::Body::Observation(o)),
        };
        let replay: Vec<pb::Observation> = self.buffer.iter().cloned().collect();
        for o in replay {
            if out.send(wrap(o)).await.is_err() {
                return closed();
            }
        }
        loop {
            if self.closing && self.buffer.is_empty() {
                return None;
            }
            tokio::select! {
                o = self.rx.recv(), if !self.closing => match o {
                    Some(o) => {
                        self.buffer.push(o.clone());
                        self.publish();
                        if out.send(wrap(o)).await.is_err() {
                            return closed();
                        }
                    }
                    None => self.closing = true,
                },
                m = inbound.message() => match m {
                    Ok(Some(m)) => self.handle(m),
                    Ok(None) => return Some(Status::unavailable("the server ended the stream")),
                    Err(status) => return Some(status),
                },
            }
        }
    }

    fn handle(&mut self, m: pb::ServerMessage) {
        match m.body {
            Some(pb::server_message::Body::Ack(a)) => {
                self.acked(a.seq);
                self.publish();
            }
            Some(pb::server_message::Body::Pose(p)) => {
                tracing::debug!(
                    seq = p.seq,
                    x = p.x,
                    y = p.y,
                    theta = p.theta,
                    "pose from the server"
                );
                self.pose_tx.send_replace(Some(p));
            }
            Some(pb::server_message::Body::Error(e)) => {
                tracing::warn!(seq = e.seq, field = %e.field, code = %e.code, "the server refused an observation: {}", e.message);
            }
            None => {}
        }
    }

    /// Waits `delay` before the next attempt, still buffering observations.
    async fn wait(&mut self, delay: Duration) {
        let until = tokio::time::sleep(delay);
        tokio::pin!(until);
        loop {
            tokio::select! {
                _ = &mut until => return,
                o = self.rx.recv(), if !self.closing => match o {
                    Some(o) => {
                        self.buffer.push(o);
                        self.publish();
                    }
                    None => self.closing = true,
                },
            }
        }
    }
}
