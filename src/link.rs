//! A minimal edge-link client: opens the robot's stream with its token and
//! hello, sends observations and reads the server's answers. The simulated
//! robots of the demo and the end-to-end tests use it.

use std::net::SocketAddr;

use asterism_proto::v1 as pb;
use pb::edge_link_client::EdgeLinkClient;
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Status, Streaming};

/// An open stream of one robot.
pub struct LinkSession {
    tx: mpsc::Sender<pb::EdgeMessage>,
    /// The server's messages.
    pub rx: Streaming<pb::ServerMessage>,
    /// What the server acknowledged first: the session's progress that is stored.
    pub applied: u64,
    /// Highest acknowledgement read so far.
    pub acked: u64,
}

/// Opens the stream: connects to `addr`, authenticates with `token` and sends
/// `hello` first.
pub async fn open(addr: SocketAddr, token: &str, hello: pb::Hello) -> Result<LinkSession, Status> {
    let channel = tonic::transport::Endpoint::from_shared(format!("http://{addr}"))
        .map_err(|e| Status::invalid_argument(e.to_string()))?
        .connect()
        .await
        .map_err(|e| Status::unavailable(format!("connecting to {addr}: {e}")))?;
    let mut client = EdgeLinkClient::new(channel);
    let (tx, rx) = mpsc::channel(64);
    let hello = pb::EdgeMessage {
        body: Some(pb::edge_message::Body::Hello(hello)),
    };
    tx.send(hello)
        .await
        .map_err(|_| Status::internal("stream closed"))?;
    let mut request = Request::new(ReceiverStream::new(rx));
    let value = format!("Bearer {token}")
        .parse()
        .map_err(|_| Status::invalid_argument("token has characters not allowed in metadata"))?;
    request.metadata_mut().insert("authorization", value);
    let mut rx = client.link(request).await?.into_inner();
    let applied = match rx.message().await? {
        Some(pb::ServerMessage {
            body: Some(pb::server_message::Body::Ack(a)),
        }) => a.seq,
        other => {
            return Err(Status::internal(format!(
                "expected the session's ack first, got {other:?}"
            )));
        }
    };
    Ok(LinkSession {
        tx,
        rx,
        applied,
        acked: applied,
    })
}

impl LinkSession {
    /// Sends one message.
    pub async fn send(&self, msg: pb::EdgeMessage) -> Result<(), Status> {
        self.tx
            .send(msg)
            .await
            .map_err(|_| Status::unavailable("stream closed"))
    }

    /// Sends an observation.
    pub async fn observe(&self, o: pb::Observation) -> Result<(), Status> {
        self.send(pb::EdgeMessage {
            body: Some(pb::edge_message::Body::Observation(o)),
        })
        .await
    }

    /// Reads messages until the answer to an observation: the pose (after its
    /// ack), or an error and the ack that follows it. Returns every message
    /// read.
    pub async fn answers(&mut self) -> Result<Vec<pb::ServerMessage>, Status> {
        let mut out = Vec::new();
        let mut after_error = false;
        while let Some(m) = self.rx.message().await? {
            let (is_pose, is_error) = match &m.body {
                Some(pb::server_message::Body::Pose(_)) => (true, false),
                Some(pb::server_message::Body::Error(_)) => (false, true),
                _ => (false, false),
            };
            let is_ack = !is_pose && !is_error;
            if let Some(pb::server_message::Body::Ack(a)) = &m.body {
                self.acked = self.acked.max(a.seq);
            }
            out.push(m);
            if is_pose || (after_error && is_ack) {
                return Ok(out);
            }
            after_error |= is_error;
        }
        Err(Status::unavailable("stream ended"))
    }

    /// Reads the stream until the server has acknowledged `seq` (acknowledgements trail what is
    /// stored, by up to the history's flush interval), at most `within`; returns the highest
    /// acknowledgement.
    pub async fn acked_up_to(
        &mut self,
        seq: u64,
        within: std::time::Duration,
    ) -> Result<u64, Status> {
        let deadline = tokio::time::Instant::now() + within;
        while self.acked < seq {
            let m = tokio::time::timeout_at(deadline, self.rx.message())
                .await
                .map_err(|_| Status::deadline_exceeded(format!("ack {} of {seq}", self.acked)))??
                .ok_or_else(|| Status::unavailable("stream ended"))?;
            if let Some(pb::server_message::Body::Ack(a)) = m.body {
                self.acked = self.acked.max(a.seq);
            }
        }
        Ok(self.acked)
    }
}
