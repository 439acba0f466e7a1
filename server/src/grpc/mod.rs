//! The `EdgeLink` gRPC service: one bidirectional stream per robot.
//!
//! The call is authenticated by the robot's token in its metadata; the first
//! message must be the hello of the token's robot. Each observation is
//! validated here, applied by the robot's actor, and answered with an
//! acknowledgement and the new pose — or with an `Error` naming the field,
//! after which the stream goes on.

pub mod convert;
mod lease;

use std::sync::Arc;
use std::time::Duration;

use asterism_proto::v1 as pb;
use pb::edge_link_server::{EdgeLink, EdgeLinkServer};
use tokio::sync::{mpsc, oneshot};
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status, Streaming};

use crate::clock::Clock;
use crate::cluster::Cluster;
use crate::fleet::{Command, ConnectionState, Fleet, ObsError, RobotLink, connection};
use crate::secret;

/// How long a new stream may take to send its hello.
const HELLO_TIMEOUT: Duration = Duration::from_secs(10);
/// Outbound messages buffered per stream.
const OUTBOUND: usize = 32;

/// `[edge_link]`: how the server watches the robots' streams.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EdgeLinkConfig {
    /// A robot whose stream delivers nothing for this long is `connection_broken`, seconds
    /// (0.05–3600, default 5; a robot streams at its camera's frame rate).
    pub heartbeat_timeout_s: f64,
    /// Furthest an observation may be stamped ahead of its edge's clock as estimated from the
    /// hello's `sent_time`, seconds (0.1–3600, default 5: the network delay and the clock's drift
    /// over a long stream, not a stamp minutes ahead, which would block every later one).
    pub max_ahead_s: f64,
    /// Interval of the server's HTTP/2 pings on an edge connection, seconds (1–3600, default 10).
    pub keepalive_interval_s: f64,
    /// A ping unanswered for this long closes the connection, seconds (1–3600, default 20).
    pub keepalive_timeout_s: f64,
}

impl Default for EdgeLinkConfig {
    fn default() -> Self {
        Self {
            heartbeat_timeout_s: 5.0,
            max_ahead_s: 5.0,
            keepalive_interval_s: 10.0,
            keepalive_timeout_s: 20.0,
        }
    }
}

impl EdgeLinkConfig {
    /// Checks the ranges; the error names the setting.
    pub fn validate(&self) -> Result<(), String> {
        if !(0.05..=3600.0).contains(&self.heartbeat_timeout_s) {
            return Err("edge_link.heartbeat_timeout_s must be in 0.05..=3600 seconds".into());
        }
        if !(0.1..=3600.0).contains(&self.max_ahead_s) {
            return Err("edge_link.max_ahead_s must be in 0.1..=3600 seconds".into());
        }
        for (name, v) in [
            ("keepalive_interval_s", self.keepalive_interval_s),
            ("keepalive_timeout_s", self.keepalive_timeout_s),
        ] {
            if !(1.0..=3600.0).contains(&v) {
                return Err(format!("edge_link.{name} must be in 1..=3600 seconds"));
            }
        }
        Ok(())
    }

    /// The HTTP/2 ping interval.
    pub fn keepalive_interval(&self) -> Duration {
        Duration::from_secs_f64(self.keepalive_interval_s.clamp(1.0, 3600.0))
    }

    /// How long a ping may go unanswered.
    pub fn keepalive_timeout(&self) -> Duration {
        Duration::from_secs_f64(self.keepalive_timeout_s.clamp(1.0, 3600.0))
    }

    fn heartbeat(&self) -> Duration {
        Duration::from_secs_f64(self.heartbeat_timeout_s.clamp(0.05, 3600.0))
    }
}

/// The gRPC service.
#[derive(Clone)]
pub struct EdgeLinkService {
    fleet: Arc<Fleet>,
    max_leds: usize,
    max_skew_ns: i64,
    heartbeat: Duration,
    max_ahead_ns: i64,
    /// The servers sharing the database: a stream runs its robot only with the robot's lease.
    cluster: Option<Arc<Cluster>>,
}

impl EdgeLinkService {
    /// A service over `fleet`, refusing observations with more than
    /// `max_leds` detections or stamped more than `max_skew_s` ahead of the
    /// server clock.
    pub fn new(fleet: Arc<Fleet>, max_leds: usize, max_skew_s: u64) -> Self {
        let max_skew_ns = asterism_model::time::whole_s_to_ns(max_skew_s);
        Self {
            fleet,
            max_leds,
            max_skew_ns,
            heartbeat: EdgeLinkConfig::default().heartbeat(),
            max_ahead_ns: asterism_model::time::s_to_ns(EdgeLinkConfig::default().max_ahead_s),
            cluster: None,
        }
    }

    /// Runs a robot's stream only while this server holds the robot's lease in `cluster`.
    pub fn with_cluster(mut self, cluster: Arc<Cluster>) -> Self {
        self.cluster = Some(cluster);
        self
    }

    /// Counts a robot's connection broken after `config.heartbeat_timeout_s` without a message.
    pub fn with_config(mut self, config: &EdgeLinkConfig) -> Self {
        self.heartbeat = config.heartbeat();
        self.max_ahead_ns = asterism_model::time::s_to_ns(config.max_ahead_s);
        self
    }

    /// The tonic server, refusing messages larger than `max_message_bytes`.
    pub fn into_server(self, max_message_bytes: usize) -> EdgeLinkServer<Self> {
        EdgeLinkServer::new(self)
            .max_decoding_message_size(max_message_bytes)
            .max_encoding_message_size(max_message_bytes)
    }

    fn authenticate(&self, metadata: &tonic::metadata::MetadataMap) -> Result<RobotLink, Status> {
        let value = metadata
            .get("authorization")
            .and_then(|v| v.to_str().ok())
            .ok_or_else(|| {
                Status::unauthenticated("missing `authorization: Bearer <robot token>` metadata")
            })?;
        let token = value.strip_prefix("Bearer ").ok_or_else(|| {
            Status::unauthenticated("authorization metadata must be `Bearer <robot token>`")
        })?;
        self.fleet
            .robot_by_token_hash(&secret::hash(token.trim()))
            .ok_or_else(|| {
                tracing::warn!("edge link refused: unknown robot token");
                Status::unauthenticated("unknown robot token")
            })
    }
}

#[tonic::async_trait]
impl EdgeLink for EdgeLinkService {
    type LinkStream = ReceiverStream<Result<pb::ServerMessage, Status>>;

    async fn link(
        &self,
        request: Request<Streaming<pb::EdgeMessage>>,
    ) -> Result<Response<Self::LinkStream>, Status> {
        let robot = self.authenticate(request.metadata())?;
        let mut inbound = request.into_inner();
        let hello = match tokio::time::timeout(HELLO_TIMEOUT, inbound.message()).await {
            Err(_) => return Err(Status::deadline_exceeded("no hello within 10 s")),
            Ok(Err(status)) => return Err(inbound_status(status)),
            Ok(Ok(None)) => return Err(Status::invalid_argument("stream ended before the hello")),
            Ok(Ok(Some(pb::EdgeMessage {
                body: Some(pb::edge_message::Body::Hello(h)),
            }))) => h,
            Ok(Ok(Some(_))) => {
                return Err(Status::invalid_argument(
                    "hello: the first message must be a hello",
                ));
            }
        };
        if hello.robot_id != robot.record.id {
            tracing::warn!(robot = %robot.record.id, claimed = %hello.robot_id, "edge link refused: robot streams as another");
            return Err(Status::permission_denied(format!(
                "hello.robot_id: this token belongs to robot `{}`, not `{}`",
                robot.record.id, hello.robot_id
            )));
        }
        let refuse = |e: crate::fleet::ObsError| {
            Status::invalid_argument(format!("hello.{}: {}", e.field, e.message))
        };
        let mount = convert::mount(&hello).map_err(refuse)?;
        let errors = convert::bearing_errors(&hello).map_err(refuse)?;
        let lease = self.claim(&robot).await?;
        let (reply, opened) = oneshot::channel();
        let session = hello.session;
        robot
            .inbox
            .send(Command::StreamOpened {
                mount,
                errors,
                session,
                reply,
            })
            .await
            .map_err(|_| Status::unavailable("robot is being removed or the server is stopping"))?;
        let (generation, applied) = opened
            .await
            .map_err(|_| Status::unavailable("robot actor stopped"))?;
        let camera = hello.camera.clone().unwrap_or_default();
        let tilt = hello.mounting.unwrap_or_default();
        tracing::info!(
            robot = %robot.record.id,
            version = %hello.software_version,
            session,
            applied,
            camera = %format!("{}x{} {} fx={:.1} {:.1} Hz", camera.width_px, camera.height_px, camera.distortion_model, camera.fx_px, camera.frame_rate_hz),
            roll = tilt.roll,
            pitch = tilt.pitch,
            "edge link opened"
        );
        let now = self.fleet.clock().now_ns();
        connection::opened(
            &robot.connection,
            generation,
            &hello.software_version,
            session,
            now,
        );
        self.fleet.connection_changed(&robot);
        let (tx, rx) = mpsc::channel(OUTBOUND);
        let first_ack = ack_for(&robot, applied);
        let _ = tx.send(Ok(ack(first_ack))).await;
        let stream = Stream {
            robot: robot.clone(),
            tx,
            max_leds: self.max_leds,
            max_skew_ns: self.max_skew_ns,
            edge_ahead_ns: edge_offset_ns(&hello, now).map(|o| o.saturating_add(self.max_ahead_ns)),
            robot_clock: self.fleet.clock().clone(),
            generation,
            acked: first_ack,
            recorded: applied,
            fleet: self.fleet.clone(),
            heartbeat: self.heartbeat,
            metrics: self.fleet.metrics().clone(),
            robot_observations: self.fleet.metrics().robot_counter(&robot.record.id),
            _lease: lease,
        };
        tokio::spawn(stream.serve(inbound));
        Ok(Response::new(ReceiverStream::new(rx)))
    }
}

type Outbound = mpsc::Sender<Result<pb::ServerMessage, Status>>;

/// The edge clock minus the server clock at the hello (ns), from its `sent_time`; `None` without
/// one (or with a time that does not convert).
fn edge_offset_ns(hello: &pb::Hello, server_now_ns: i64) -> Option<i64> {
    let sent = asterism_proto::ns_from_timestamp(hello.sent_time.as_ref()?)?;
    Some(sent.saturating_sub(server_now_ns))
}

/// What may be acknowledged of `recorded`: for a robot with a pose, no more than its stored
/// pose's sequence number (the edge drops what is acknowledged, so it must survive a crash);
/// before the robot has a pose there is nothing to lose, and all of it.
fn ack_for(robot: &RobotLink, recorded: u64) -> u64 {
    if robot.pose.borrow().initialized {
        recorded.min(*robot.durable.borrow())
    } else {
        recorded
    }
}

fn ack(seq: u64) -> pb::ServerMessage {
    pb::ServerMessage {
        body: Some(pb::server_message::Body::Ack(pb::Ack { seq })),
    }
}

/// One open stream of a robot.
struct Stream {
    robot: RobotLink,
    tx: Outbound,
    max_leds: usize,
    max_skew_ns: i64,
    /// The edge clock's offset from the server's, estimated at the hello, plus the allowed lead
    /// (`[edge_link] max_ahead_s`), ns; `None` without the hello's `sent_time`.
    edge_ahead_ns: Option<i64>,
    robot_clock: Arc<dyn Clock>,
    generation: u64,
    /// Highest sequence number acknowledged.
    acked: u64,
    /// Highest sequence number the robot's session has recorded.
    recorded: u64,
    fleet: Arc<Fleet>,
    /// Longest silence before the connection counts as broken.
    heartbeat: Duration,
    /// The server's metrics.
    metrics: Arc<crate::metrics::Metrics>,
    /// This robot's series of `asterism_robot_observations_total`, looked up once per stream.
    robot_observations: prometheus_client::metrics::counter::Counter,
    /// The robot's lease, held for the stream's life.
    _lease: Option<lease::LeaseGuard>,
}

/// What the stream read next.
enum Inbound {
    /// A message (boxed: a message is far larger than the other variants).
    Message(Box<pb::EdgeMessage>),
    /// The edge ended its half of the call.
    Closed,
    /// The call broke.
    Broken(Status),
}

/// Messages of one stream, for the log.
#[derive(Default)]
struct Counts {
    applied: u64,
    refused: u64,
}

/// The status a broken inbound stream ends with: bytes that do not decode as the protocol's
/// messages are the edge's fault (INVALID_ARGUMENT), not the server's (tonic says INTERNAL).
fn inbound_status(status: Status) -> Status {
    // tonic reports what the edge framed wrong as INTERNAL: a message that does not decode, a
    // truncated one ("Unexpected EOF decoding stream"), a compression flag without (or with an
    // unknown) `grpc-encoding`.
    let framing = ["decod", "compress", "grpc-encoding"];
    let message = status.message().to_ascii_lowercase();
    if status.code() == tonic::Code::Internal && framing.iter().any(|f| message.contains(f)) {
        Status::invalid_argument(format!("a message does not decode: {}", status.message()))
    } else {
        status
    }
}

fn error_message(seq: u64, field: &str, message: &str) -> pb::ServerMessage {
    convert::error(seq, &ObsError::invalid(field, message))
}

impl Stream {
    /// Reads the stream until it ends; returns when the edge hangs up, the stream breaks, is
    /// superseded or the robot goes away, and leaves the robot's connection state as it ended.
    async fn serve(mut self, mut inbound: Streaming<pb::EdgeMessage>) {
        let id = self.robot.record.id.clone();
        let mut counts = Counts::default();
        let end = loop {
            let msg = match self.next(&mut inbound).await {
                Inbound::Message(m) => m,
                Inbound::Closed => break Some(ConnectionState::Offline),
                Inbound::Broken(status) => {
                    let status = inbound_status(status);
                    tracing::warn!(robot = %id, code = ?status.code(), message = status.message(), "edge link broken");
                    let _ = self.tx.send(Err(status)).await;
                    break Some(ConnectionState::ConnectionBroken);
                }
            };
            let Some(out) = self.handle(msg, &mut counts).await else {
                // Superseded or the robot is gone: the connection is not this stream's any more.
                break None;
            };
            if !self.send_all(out).await {
                tracing::info!(robot = %id, applied = counts.applied, refused = counts.refused, "edge link closed by the edge");
                break Some(ConnectionState::ConnectionBroken);
            }
        };
        if let Some(state) = end
            && connection::set(&self.robot.connection, self.generation, state)
        {
            tracing::info!(robot = %id, state = state.as_str(), "connection state changed");
            self.fleet.connection_changed(&self.robot);
        }
        tracing::info!(robot = %id, applied = counts.applied, refused = counts.refused, "edge link ended");
    }

    /// The next message of the stream. Each one marks the robot as seen; a silence longer than
    /// the heartbeat timeout marks its connection broken (the stream stays open and recovers with
    /// its next message).
    async fn next(&mut self, inbound: &mut Streaming<pb::EdgeMessage>) -> Inbound {
        let mut durable = self.robot.durable.clone();
        loop {
            let received = tokio::select! {
                r = tokio::time::timeout(self.heartbeat, inbound.message()) => r,
                Ok(()) = durable.changed() => {
                    // Stored since the last answer: acknowledge it now, not with the next pose.
                    let now = self.acked.max(ack_for(&self.robot, self.recorded));
                    if now > self.acked {
                        self.acked = now;
                        if self.tx.send(Ok(ack(now))).await.is_err() {
                            return Inbound::Closed;
                        }
                    }
                    continue;
                }
            };
            match received {
                Err(_) => {
                    let broken = ConnectionState::ConnectionBroken;
                    if connection::set(&self.robot.connection, self.generation, broken) {
                        tracing::warn!(robot = %self.robot.record.id, timeout_s = self.heartbeat.as_secs_f64(), "no message within the heartbeat timeout: connection broken");
                        self.fleet.connection_changed(&self.robot);
                    }
                }
                Ok(Ok(Some(m))) => {
                    let now = self.robot_clock.now_ns();
                    if let Some(was) =
                        connection::seen(&self.robot.connection, self.generation, now)
                    {
                        tracing::info!(robot = %self.robot.record.id, from = was.as_str(), "edge link delivering again: online");
                        self.fleet.connection_changed(&self.robot);
                    }
                    return Inbound::Message(Box::new(m));
                }
                Ok(Ok(None)) => return Inbound::Closed,
                Ok(Err(status)) => return Inbound::Broken(status),
            }
        }
    }

    /// The answers to one message; `None` when the stream must end (superseded, robot gone).
    async fn handle(
        &mut self,
        msg: Box<pb::EdgeMessage>,
        counts: &mut Counts,
    ) -> Option<Vec<pb::ServerMessage>> {
        let id = self.robot.record.id.clone();
        let metrics = self.metrics.clone();
        let arrived = std::time::Instant::now();
        if matches!(msg.body, Some(pb::edge_message::Body::Observation(_))) {
            metrics.observations_received.inc();
        }
        Some(match msg.body {
            Some(pb::edge_message::Body::Observation(o)) => match self.apply(&o).await {
                Ok(pose) => {
                    counts.applied += 1;
                    metrics.applied(&self.robot_observations, arrived.elapsed());
                    vec![ack(self.acked), pose]
                }
                Err(e) if e.ends_stream() => {
                    metrics.refused(e.code.as_str());
                    tracing::info!(robot = %id, reason = %e.message, "edge link closed by the server");
                    // As the proto documents: superseded by another stream is ABORTED, the robot
                    // deleted (its actor gone) or the server stopping is UNAVAILABLE.
                    let status = match e.code {
                        crate::fleet::ObsCode::Superseded => Status::aborted(e.message),
                        _ => Status::unavailable(e.message),
                    };
                    let _ = self.tx.send(Err(status)).await;
                    return None;
                }
                Err(e) => {
                    counts.refused += 1;
                    metrics.refused(e.code.as_str());
                    tracing::warn!(robot = %id, seq = o.seq, field = %e.field, code = %e.code, refused = counts.refused, "observation refused: {}", e.message);
                    vec![convert::error(o.seq, &e), ack(self.acked)]
                }
            },
            Some(pb::edge_message::Body::Hello(_)) => {
                counts.refused += 1;
                let only_first = "only the first message of a stream may be a hello";
                vec![error_message(0, "hello", only_first), ack(self.acked)]
            }
            None => {
                counts.refused += 1;
                vec![error_message(0, "body", "empty message"), ack(self.acked)]
            }
        })
    }

    /// Sends the answers; false when the edge no longer listens.
    async fn send_all(&self, out: Vec<pb::ServerMessage>) -> bool {
        for m in out {
            if self.tx.send(Ok(m)).await.is_err() {
                return false;
            }
        }
        true
    }

    /// Validates and applies one observation; returns the pose message or
    /// the refusal. Acknowledges what the robot's session recorded.
    async fn apply(&mut self, o: &pb::Observation) -> Result<pb::ServerMessage, ObsError> {
        let now = self.robot_clock.now_ns();
        let mut limits = convert::ObservationLimits {
            max_leds: self.max_leds,
            latest_capture_ns: now.saturating_add(self.max_skew_ns),
            ahead_rule: convert::AHEAD_OF_SERVER,
        };
        if let Some(ahead) = self.edge_ahead_ns
            && now.saturating_add(ahead) < limits.latest_capture_ns
        {
            limits.latest_capture_ns = now.saturating_add(ahead);
            limits.ahead_rule = convert::AHEAD_OF_EDGE;
        }
        let obs = convert::observation(o, &limits)?;
        let observed = self
            .fleet
            .observe(&self.robot, obs, self.generation)
            .await?;
        self.recorded = self.recorded.max(observed.recorded_seq);
        self.acked = self.acked.max(ack_for(&self.robot, self.recorded));
        let snapshot = observed.result?;
        Ok(pb::ServerMessage {
            body: Some(pb::server_message::Body::Pose(convert::pose(&snapshot))),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn undecodable_messages_are_the_edges_fault_and_other_statuses_pass() {
        let s = inbound_status(Status::internal(
            "failed to decode Protobuf message: invalid wire type",
        ));
        assert_eq!(s.code(), tonic::Code::InvalidArgument);
        assert!(s.message().contains("invalid wire type"));
        let s = inbound_status(Status::internal("h2 protocol error"));
        assert_eq!(s.code(), tonic::Code::Internal);
        let s = inbound_status(Status::cancelled("gone"));
        assert_eq!(s.code(), tonic::Code::Cancelled);
    }

    #[test]
    fn the_edge_offset_comes_from_the_hellos_sent_time() {
        let mut hello = pb::Hello::default();
        assert_eq!(edge_offset_ns(&hello, 5_000_000_000), None);
        hello.sent_time = Some(asterism_proto::timestamp_from_ns(7_000_000_000));
        assert_eq!(edge_offset_ns(&hello, 5_000_000_000), Some(2_000_000_000));
    }
}
