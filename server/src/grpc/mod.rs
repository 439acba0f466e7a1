//! The `EdgeLink` gRPC service: one bidirectional stream per robot.
//!
//! The call is authenticated by the robot's token in its metadata; the first
//! message must be the hello of the token's robot. Each observation is
//! validated here, applied by the robot's actor, and answered with an
//! acknowledgement and the new pose — or with an `Error` naming the field,
//! after which the stream goes on.

mod config;
pub mod convert;
mod lease;
mod stream;

use std::sync::Arc;
use std::time::Duration;

use asterism_proto::v1 as pb;
use pb::edge_link_server::{EdgeLink, EdgeLinkServer};
use tokio::sync::{mpsc, oneshot};
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status, Streaming};

use crate::cluster::Cluster;
use crate::fleet::{Command, Fleet, RobotLink, connection};
use crate::secret;
pub use config::EdgeLinkConfig;
use stream::{Stream, ack, ack_for, inbound_status};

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
        let hello = read_hello(&robot, &mut inbound).await?;
        let refuse = |e: crate::fleet::ObsError| {
            Status::invalid_argument(format!("hello.{}: {}", e.field, e.message))
        };
        let mount = convert::mount(&hello).map_err(refuse)?;
        let errors = convert::bearing_errors(&hello).map_err(refuse)?;
        let limits = convert::motion_limits(&hello).map_err(refuse)?;
        let reach = convert::ir_reach(&hello).map_err(refuse)?;
        let lease = self.claim(&robot).await?;
        let (reply, opened) = oneshot::channel();
        let session = hello.session;
        robot
            .inbox
            .send(Command::StreamOpened {
                mount,
                errors,
                limits,
                reach,
                session,
                reply,
            })
            .await
            .map_err(|_| Status::unavailable("robot is being removed or the server is stopping"))?;
        let (generation, applied) = opened
            .await
            .map_err(|_| Status::unavailable("robot actor stopped"))?;
        log_opened(&robot, &hello, applied);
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
            stopping: self.fleet.stopping(),
            metrics: self.fleet.metrics().clone(),
            robot_observations: self.fleet.metrics().robot_counter(&robot.record.id),
            _lease: lease,
        };
        tokio::spawn(stream.serve(inbound));
        Ok(Response::new(ReceiverStream::new(rx)))
    }
}

/// Logs a stream's opening: the edge's version, session, camera and mount.
fn log_opened(robot: &RobotLink, hello: &pb::Hello, applied: u64) {
    let camera = hello.camera.clone().unwrap_or_default();
    let tilt = hello.mounting.unwrap_or_default();
    tracing::info!(
        robot = %robot.record.id,
        version = %hello.software_version,
        session = hello.session,
        applied,
        camera = %format!("{}x{} {} fx={:.1} {:.1} Hz", camera.width_px, camera.height_px, camera.distortion_model, camera.fx_px, camera.frame_rate_hz),
        roll = tilt.roll,
        pitch = tilt.pitch,
        "edge link opened"
    );
}

/// The stream's first message, which must be the hello of the token's `robot`; the status the
/// call ends with otherwise.
async fn read_hello(
    robot: &RobotLink,
    inbound: &mut Streaming<pb::EdgeMessage>,
) -> Result<pb::Hello, Status> {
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
    Ok(hello)
}

/// The edge clock minus the server clock at the hello (ns), from its `sent_time`; `None` without
/// one (or with a time that does not convert).
fn edge_offset_ns(hello: &pb::Hello, server_now_ns: i64) -> Option<i64> {
    let sent = asterism_proto::ns_from_timestamp(hello.sent_time.as_ref()?)?;
    Some(sent.saturating_sub(server_now_ns))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_edge_offset_comes_from_the_hellos_sent_time() {
        let mut hello = pb::Hello::default();
        assert_eq!(edge_offset_ns(&hello, 5_000_000_000), None);
        hello.sent_time = Some(asterism_proto::timestamp_from_ns(7_000_000_000));
        assert_eq!(edge_offset_ns(&hello, 5_000_000_000), Some(2_000_000_000));
    }
}
