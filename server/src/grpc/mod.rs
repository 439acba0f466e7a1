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
}

impl EdgeLinkService {
    /// A service over `fleet`, refusing observations with more than
    /// `max_leds` detections.
    pub fn new(fleet: Arc<Fleet>, max_leds: usize) -> Self {
        Self { fleet, max_leds }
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
        robot
            .inbox
            .send(Command::StreamOpened { mount, reply })
            .await
            .map_err(|_| Status::unavailable("robot is being removed or the server is stopping"))?;
        opened
            .await
            .map_err(|_| Status::unavailable("robot actor stopped"))?;
        tracing::info!(robot = %robot.record.id, version = %hello.software_version, "edge link opened");
        let (tx, rx) = mpsc::channel(OUTBOUND);
        tokio::spawn(serve(robot, inbound, tx, self.max_leds));
        Ok(Response::new(ReceiverStream::new(rx)))
    }
}

type Outbound = mpsc::Sender<Result<pb::ServerMessage, Status>>;

fn ack(seq: u64) -> pb::ServerMessage {
    pb::ServerMessage {
        body: Some(pb::server_message::Body::Ack(pb::Ack { seq })),
    }
}

/// Reads one stream until it ends; returns when the edge hangs up.
async fn serve(
    robot: RobotLink,
    mut inbound: Streaming<pb::EdgeMessage>,
    tx: Outbound,
    max_leds: usize,
) {
    let id = robot.record.id.clone();
    let mut acked = 0u64;
    let (mut applied, mut refused) = (0u64, 0u64);
    loop {
        let msg = match inbound.message().await {
            Ok(Some(m)) => m,
            Ok(None) => break,
            Err(status) => {
                tracing::warn!(robot = %id, code = ?status.code(), message = status.message(), "edge link broken");
                let _ = tx.send(Err(status)).await;
                break;
            }
        };
        let out = match msg.body {
            Some(pb::edge_message::Body::Observation(o)) => {
                let (result, seq) = apply(&robot, &o, max_leds).await;
                match result {
                    Ok(pose) => {
                        applied += 1;
                        acked = acked.max(seq);
                        vec![ack(acked), pose]
                    }
                    Err(e) if e.code == "unavailable" => {
                        let _ = tx.send(Err(Status::unavailable(e.message))).await;
                        break;
                    }
                    Err(e) => {
                        refused += 1;
                        tracing::warn!(robot = %id, seq, field = %e.field, code = e.code, refused, "observation refused: {}", e.message);
                        if e.code != "out_of_order" {
                            acked = acked.max(seq);
                        }
                        vec![convert::error(seq, &e), ack(acked)]
                    }
                }
            }
            Some(pb::edge_message::Body::Hello(_)) => {
                refused += 1;
                vec![
                    convert::error(
                        0,
                        &ObsError {
                            code: "invalid_argument",
                            field: "hello".into(),
                            message: "only the first message of a stream may be a hello".into(),
                        },
                    ),
                    ack(acked),
                ]
            }
            None => {
                refused += 1;
                vec![
                    convert::error(
                        0,
                        &ObsError {
                            code: "invalid_argument",
                            field: "body".into(),
                            message: "empty message".into(),
                        },
                    ),
                    ack(acked),
                ]
            }
        };
        for m in out {
            if tx.send(Ok(m)).await.is_err() {
                tracing::info!(robot = %id, applied, refused, "edge link closed by the edge");
                return;
            }
        }
    }
    tracing::info!(robot = %id, applied, refused, "edge link ended");
}

/// Validates and applies one observation; returns the pose message or the
/// refusal, and the observation's sequence number.
async fn apply(
    robot: &RobotLink,
    o: &pb::Observation,
    max_leds: usize,
) -> (Result<pb::ServerMessage, ObsError>, u64) {
    let seq = o.seq;
    let obs = match convert::observation(o, max_leds) {
        Ok(obs) => obs,
        Err(e) => return (Err(e), seq),
    };
    let (reply, answer) = oneshot::channel();
    let sent = robot
        .inbox
        .send(Command::Observe {
            obs: Box::new(obs),
            reply,
        })
        .await;
    let stopped = ObsError {
        code: "unavailable",
        field: String::new(),
        message: "robot actor stopped".into(),
    };
    if sent.is_err() {
        return (Err(stopped), seq);
    }
    let result = match answer.await {
        Ok(Ok(snapshot)) => Ok(pb::ServerMessage {
            body: Some(pb::server_message::Body::Pose(convert::pose(&snapshot))),
        }),
        Ok(Err(e)) => Err(e),
        Err(_) => Err(stopped),
    };
    (result, seq)
}
