//! One open stream of a robot: its messages read in turn, observations validated and applied
//! by the robot's actor, each answered with an acknowledgement and the new pose (or an error
//! naming the field), and the robot's connection state kept as the stream goes.

use std::sync::Arc;
use std::time::Duration;

use asterism_proto::v1 as pb;
use tokio::sync::{mpsc, watch};
use tonic::{Status, Streaming};

use super::{convert, lease};
use crate::clock::Clock;
use crate::fleet::{ConnectionState, Fleet, ObsError, RobotLink, connection};

pub(super) type Outbound = mpsc::Sender<Result<pb::ServerMessage, Status>>;

/// What may be acknowledged of `recorded`: for a robot with a pose, no more than its stored
/// pose's sequence number (the edge drops what is acknowledged, so it must survive a crash);
/// before the robot has a pose there is nothing to lose, and all of it.
pub(super) fn ack_for(robot: &RobotLink, recorded: u64) -> u64 {
    if robot.pose.borrow().initialized {
        recorded.min(robot.durable.borrow().seq)
    } else {
        recorded
    }
}

/// An acknowledgement of everything up to `seq`.
pub(super) fn ack(seq: u64) -> pb::ServerMessage {
    pb::ServerMessage {
        body: Some(pb::server_message::Body::Ack(pb::Ack { seq })),
    }
}

/// One open stream of a robot.
pub(super) struct Stream {
    pub(super) robot: RobotLink,
    pub(super) tx: Outbound,
    pub(super) max_leds: usize,
    pub(super) max_skew_ns: i64,
    /// The edge clock's offset from the server's, estimated at the hello, plus the allowed lead
    /// (`[edge_link] max_ahead_s`), ns; `None` without the hello's `sent_time`.
    pub(super) edge_ahead_ns: Option<i64>,
    pub(super) robot_clock: Arc<dyn Clock>,
    pub(super) generation: u64,
    /// Highest sequence number acknowledged.
    pub(super) acked: u64,
    /// Highest sequence number the robot's session has recorded.
    pub(super) recorded: u64,
    pub(super) fleet: Arc<Fleet>,
    /// Longest silence before the connection counts as broken.
    pub(super) heartbeat: Duration,
    /// Turns true when the server starts shutting down.
    pub(super) stopping: watch::Receiver<bool>,
    /// The server's metrics.
    pub(super) metrics: Arc<crate::metrics::Metrics>,
    /// This robot's series of `asterism_robot_observations_total`, looked up once per stream.
    pub(super) robot_observations: prometheus_client::metrics::counter::Counter,
    /// The robot's lease, held for the stream's life.
    pub(super) _lease: Option<lease::LeaseGuard>,
}

/// What the stream read next.
enum Inbound {
    /// A message (boxed: a message is far larger than the other variants).
    Message(Box<pb::EdgeMessage>),
    /// The edge ended its half of the call.
    Closed,
    /// The call broke.
    Broken(Status),
    /// The server is shutting down.
    Stopping,
}

/// Messages of one stream, for the log.
#[derive(Default)]
struct Counts {
    applied: u64,
    refused: u64,
}

/// The status a broken inbound stream ends with: bytes that do not decode as the protocol's
/// messages are the edge's fault (INVALID_ARGUMENT), not the server's (tonic says INTERNAL).
pub(super) fn inbound_status(status: Status) -> Status {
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
    pub(super) async fn serve(mut self, mut inbound: Streaming<pb::EdgeMessage>) {
        let id = self.robot.record.id.clone();
        let mut counts = Counts::default();
        let end = loop {
            let msg = match self.next(&mut inbound).await {
                Inbound::Message(m) => m,
                Inbound::Closed => break Some(ConnectionState::Offline),
                Inbound::Stopping => {
                    // The edge reconnects (to another server where there is one) and replays
                    // what was not acknowledged; its state is the next server's to say.
                    tracing::info!(robot = %id, "edge link closed: the server is shutting down");
                    let status = Status::unavailable("the server is shutting down");
                    let _ = self.tx.send(Err(status)).await;
                    break None;
                }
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
            if *self.stopping.borrow_and_update() {
                return Inbound::Stopping;
            }
            let received = tokio::select! {
                Ok(()) = self.stopping.changed() => continue,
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
}
