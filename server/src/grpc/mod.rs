//! The `EdgeLink` gRPC service: one bidirectional stream per robot.
//!
//! The call is authenticated by the robot's token in its metadata; the first
//! message must be the hello of the token's robot. Each observation is
//! validated here, applied by the robot's actor, and answered with an
//! acknowledgement and the new pose — or with an `Error` naming the field,
//! after which the stream goes on.

pub mod convert;

use std::sync::Arc;
use std::time::Duration;

use asterism_proto::v1 as pb;
use pb::edge_link_server::{EdgeLink, EdgeLinkServer};
use tokio::sync::{mpsc, oneshot};
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status, Streaming};

use crate::clock::Clock;
use crate::fleet::{Command, Fleet, ObsError, RobotLink};
use crate::secret;

/// How long a new stream may take to send its hello.
const HELLO_TIMEOUT: Duration = Duration::from_secs(10);
/// Outbound messages buffered per stream.
const OUTBOUND: usize = 32;

/// The gRPC service.
#[derive(Clone)]
pub struct EdgeLinkService {
    fleet: Arc<Fleet>,
    max_leds: usize,
    max_skew_ns: i64,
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
        }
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
            Ok(Err(status)) => return Err(status),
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
        let mount = convert::mount(&hello)
            .map_err(|e| Status::invalid_argument(format!("hello.{}: {}", e.field, e.message)))?;
        let (reply, opened) = oneshot::channel();
        let session = hello.session;
        robot
            .inbox
            .send(Command::StreamOpened {
                mount,
                session,
                reply,
            })
            .await
            .map_err(|_| Status::unavailable("robot is being removed or the server is stopping"))?;
        let (generation, applied) = opened
            .await
            .map_err(|_| Status::unavailable("robot actor stopped"))?;
        let camera = hello.camera.unwrap_or_default();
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
        let (tx, rx) = mpsc::channel(OUTBOUND);
        let _ = tx.send(Ok(ack(applied))).await;
        let stream = Stream {
            robot,
            tx,
            max_leds: self.max_leds,
            max_skew_ns: self.max_skew_ns,
            robot_clock: self.fleet.clock().clone(),
            generation,
            acked: applied,
            fleet: self.fleet.clone(),
        };
        tokio::spawn(stream.serve(inbound));
        Ok(Response::new(ReceiverStream::new(rx)))
    }
}

type Outbound = mpsc::Sender<Result<pb::ServerMessage, Status>>;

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
    robot_clock: Arc<dyn Clock>,
    generation: u64,
    /// Highest sequence number acknowledged.
    acked: u64,
    fleet: Arc<Fleet>,
}

fn error_message(seq: u64, field: &str, message: &str) -> pb::ServerMessage {
    convert::error(seq, &ObsError::invalid(field, message))
}

impl Stream {
    /// Reads the stream until it ends; returns when the edge hangs up, the
    /// stream is superseded or the robot goes away.
    async fn serve(mut self, mut inbound: Streaming<pb::EdgeMessage>) {
        let id = self.robot.record.id.clone();
        let (mut applied, mut refused) = (0u64, 0u64);
        loop {
            let msg = match inbound.message().await {
                Ok(Some(m)) => m,
                Ok(None) => break,
                Err(status) => {
                    tracing::warn!(robot = %id, code = ?status.code(), message = status.message(), "edge link broken");
                    let _ = self.tx.send(Err(status)).await;
                    break;
                }
            };
            let out = match msg.body {
                Some(pb::edge_message::Body::Observation(o)) => match self.apply(&o).await {
                    Ok(pose) => {
                        applied += 1;
                        vec![ack(self.acked), pose]
                    }
                    Err(e) if e.ends_stream() => {
                        tracing::info!(robot = %id, reason = %e.message, "edge link closed by the server");
                        let _ = self.tx.send(Err(Status::aborted(e.message))).await;
                        break;
                    }
                    Err(e) => {
                        refused += 1;
                        tracing::warn!(robot = %id, seq = o.seq, field = %e.field, code = %e.code, refused, "observation refused: {}", e.message);
                        vec![convert::error(o.seq, &e), ack(self.acked)]
                    }
                },
                Some(pb::edge_message::Body::Hello(_)) => {
                    refused += 1;
                    vec![
                        error_message(
                            0,
                            "hello",
                            "only the first message of a stream may be a hello",
                        ),
                        ack(self.acked),
                    ]
                }
                None => {
                    refused += 1;
                    vec![error_message(0, "body", "empty message"), ack(self.acked)]
                }
            };
            for m in out {
                if self.tx.send(Ok(m)).await.is_err() {
                    tracing::info!(robot = %id, applied, refused, "edge link closed by the edge");
                    return;
                }
            }
        }
        tracing::info!(robot = %id, applied, refused, "edge link ended");
    }

    /// Validates and applies one observation; returns the pose message or
    /// the refusal. Acknowledges what the robot's session recorded.
    async fn apply(&mut self, o: &pb::Observation) -> Result<pb::ServerMessage, ObsError> {
        let limits = convert::ObservationLimits {
            max_leds: self.max_leds,
            latest_capture_ns: self.robot_clock.now_ns().saturating_add(self.max_skew_ns),
        };
        let obs = convert::observation(o, &limits)?;
        let observed = self
            .fleet
            .observe(&self.robot, obs, self.generation)
            .await?;
        self.acked = self.acked.max(observed.recorded_seq);
        let snapshot = observed.result?;
        Ok(pb::ServerMessage {
            body: Some(pb::server_message::Body::Pose(convert::pose(&snapshot))),
        })
    }
}
