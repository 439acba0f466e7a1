//! One open stream of a robot: its messages read in turn, observations validated and applied
//! by the robot's actor, each answered with an acknowledgement and the new pose (or an error
//! naming the field), and the robot's connection state kept as the stream goes.

use std::pin::Pin;
use std::sync::Arc;
use std::time::Duration;

use asterism_proto::v1 as pb;
use tokio::sync::{mpsc, watch};
use tokio::time::{Instant, Sleep};
use tonic::{Status, Streaming};

use super::{convert, lease};
use crate::clock::Clock;
use crate::fleet::history::DurableSeq;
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
    /// Highest sequence number acknowledged (sent to the edge).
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
// A message is far larger than the other variants, but it is moved once, not boxed: one
// allocation fewer per message.
#[allow(clippy::large_enum_variant)]
enum Inbound {
    /// A message.
    Message(pb::EdgeMessage),
    /// The edge ended its half of the call.
    Closed,
    /// The call broke.
    Broken(Status),
    /// The server is shutting down.
    Stopping,
}

/// The answers to one message, in order: at most two (an error and its acknowledgement, or an
/// acknowledgement that moved and the pose).
type Answers = [Option<pb::ServerMessage>; 2];

/// Messages of one stream, for the log.
#[derive(Default)]
struct Counts {
    applied: u64,
    refused: u64,
}

/// When the stream last heard from the edge, and the timer that checks it: armed for the
/// heartbeat timeout after the last message, but moved only when it fires, not per message.
struct Quiet {
    last_message: Instant,
    timer: Pin<Box<Sleep>>,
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
        let mut counts = Counts::default();
        let mut durable = self.robot.durable.clone();
        let mut quiet = Quiet {
            last_message: Instant::now(),
            timer: Box::pin(tokio::time::sleep(self.heartbeat)),
        };
        let end = loop {
            let msg = match self.next(&mut inbound, &mut durable, &mut quiet).await {
                Inbound::Message(m) => m,
                Inbound::Closed => break Some(ConnectionState::Offline),
                Inbound::Stopping => {
                    // The edge reconnects (to another server where there is one) and replays
                    // what was not acknowledged; its state is the next server's to say.
                    tracing::info!(robot = %self.robot.record.id, "edge link closed: the server is shutting down");
                    let status = Status::unavailable("the server is shutting down");
                    let _ = self.tx.send(Err(status)).await;
                    break None;
                }
                Inbound::Broken(status) => {
                    let status = inbound_status(status);
                    tracing::warn!(robot = %self.robot.record.id, code = ?status.code(), message = status.message(), "edge link broken");
                    let _ = self.tx.send(Err(status)).await;
                    break Some(ConnectionState::ConnectionBroken);
                }
            };
            let Some(out) = self.handle(msg, &mut counts).await else {
                // Superseded or the robot is gone: the connection is not this stream's any more.
                break None;
            };
            if !self.send_all(out).await {
                tracing::info!(robot = %self.robot.record.id, applied = counts.applied, refused = counts.refused, "edge link closed by the edge");
                break Some(ConnectionState::ConnectionBroken);
            }
        };
        let id = &self.robot.record.id;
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
    /// its next message). What becomes durable meanwhile is acknowledged at once.
    async fn next(
        &mut self,
        inbound: &mut Streaming<pb::EdgeMessage>,
        durable: &mut watch::Receiver<DurableSeq>,
        quiet: &mut Quiet,
    ) -> Inbound {
        loop {
            if *self.stopping.borrow_and_update() {
                return Inbound::Stopping;
            }
            tokio::select! {
                Ok(()) = self.stopping.changed() => {}
                received = inbound.message() => {
                    quiet.last_message = Instant::now();
                    return self.received(received);
                }
                Ok(()) = durable.changed() => {
                    // Stored since the last answer: acknowledge it now, not with the next pose.
                    if let Some(a) = self.ack_if_moved()
                        && self.tx.send(Ok(a)).await.is_err()
                    {
                        return Inbound::Closed;
                    }
                }
                () = quiet.timer.as_mut() => {
                    let due = quiet.last_message + self.heartbeat;
                    let now = Instant::now();
                    if now >= due {
                        self.went_quiet();
                        quiet.timer.as_mut().reset(now + self.heartbeat);
                    } else {
                        quiet.timer.as_mut().reset(due);
                    }
                }
            }
        }
    }

    /// What a read from the stream gave.
    fn received(&self, received: Result<Option<pb::EdgeMessage>, Status>) -> Inbound {
        match received {
            Ok(Some(m)) => {
                let now = self.robot_clock.now_ns();
                if let Some(was) = connection::seen(&self.robot.connection, self.generation, now) {
                    tracing::info!(robot = %self.robot.record.id, from = was.as_str(), "edge link delivering again: online");
                    self.fleet.connection_changed(&self.robot);
                }
                Inbound::Message(m)
            }
            Ok(None) => Inbound::Closed,
            Err(status) => Inbound::Broken(status),
        }
    }

    /// No message within the heartbeat timeout: the connection counts as broken.
    fn went_quiet(&self) {
        let broken = ConnectionState::ConnectionBroken;
        if connection::set(&self.robot.connection, self.generation, broken) {
            tracing::warn!(robot = %self.robot.record.id, timeout_s = self.heartbeat.as_secs_f64(), "no message within the heartbeat timeout: connection broken");
            self.fleet.connection_changed(&self.robot);
        }
    }

    /// An acknowledgement of what may be acknowledged now, when that is more than was sent.
    fn ack_if_moved(&mut self) -> Option<pb::ServerMessage> {
        let now = ack_for(&self.robot, self.recorded);
        (now > self.acked).then(|| {
            self.acked = now;
            ack(now)
        })
    }

    /// An acknowledgement of what may be acknowledged now, sent whether it moved or not (the
    /// answer to a refused message ends with one).
    fn ack_now(&mut self) -> pb::ServerMessage {
        self.acked = self.acked.max(ack_for(&self.robot, self.recorded));
        ack(self.acked)
    }

    /// The answers to one message; `None` when the stream must end (superseded, robot gone).
    async fn handle(&mut self, msg: pb::EdgeMessage, counts: &mut Counts) -> Option<Answers> {
        let arrived = std::time::Instant::now();
        Some(match msg.body {
            Some(pb::edge_message::Body::Observation(o)) => {
                self.metrics.observations_received.inc();
                match self.apply(&o).await {
                    Ok(pose) => {
                        counts.applied += 1;
                        self.metrics
                            .applied(&self.robot_observations, arrived.elapsed());
                        // An acknowledgement goes first only when it moved: most poses carry
                        // none (acks trail the poses by the history's flush interval).
                        [self.ack_if_moved(), Some(pose)]
                    }
                    Err(e) if e.ends_stream() => {
                        self.end_stream(e).await;
                        return None;
                    }
                    Err(e) => {
                        counts.refused += 1;
                        self.metrics.refused(e.code.as_str());
                        tracing::warn!(robot = %self.robot.record.id, seq = o.seq, field = %e.field, code = %e.code, refused = counts.refused, "observation refused: {}", e.message);
                        [Some(convert::error(o.seq, &e)), Some(self.ack_now())]
                    }
                }
            }
            Some(pb::edge_message::Body::Hello(_)) => {
                counts.refused += 1;
                let only_first = "only the first message of a stream may be a hello";
                let refusal = error_message(0, "hello", only_first);
                [Some(refusal), Some(self.ack_now())]
            }
            None => {
                counts.refused += 1;
                let refusal = error_message(0, "body", "empty message");
                [Some(refusal), Some(self.ack_now())]
            }
        })
    }

    /// Ends the stream with the status the proto documents: superseded by another stream is
    /// ABORTED, the robot deleted (its actor gone) or the server stopping is UNAVAILABLE.
    async fn end_stream(&self, e: ObsError) {
        self.metrics.refused(e.code.as_str());
        tracing::info!(robot = %self.robot.record.id, reason = %e.message, "edge link closed by the server");
        let status = match e.code {
            crate::fleet::ObsCode::Superseded => Status::aborted(e.message),
            _ => Status::unavailable(e.message),
        };
        let _ = self.tx.send(Err(status)).await;
    }

    /// Sends the answers; false when the edge no longer listens.
    async fn send_all(&self, out: Answers) -> bool {
        for m in out.into_iter().flatten() {
            if self.tx.send(Ok(m)).await.is_err() {
                return false;
            }
        }
        true
    }

    /// Validates and applies one observation; returns the pose message or the refusal. Notes
    /// what the robot's session recorded (the next acknowledgement's bound).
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
