//! The robot-side pose for robots without ROS: one JSON object ([`PoseDatagram`]) per pose, one
//! UDP datagram each, to a configured address (`[pose_out] udp`).

use std::net::SocketAddr;

use tokio::net::UdpSocket;
use tokio::sync::broadcast;
use tokio::task::JoinHandle;

use super::{FrameIds, OdometrySourceKind, PoseDatagram, RobotPose};

/// Send failures logged in full before the log thins out to one in this many.
const LOG_EVERY: u64 = 1000;

/// Who the datagrams are about and how they are labelled.
#[derive(Debug, Clone)]
pub struct UdpLabels {
    /// The robot's id.
    pub robot_id: String,
    /// The frame ids.
    pub frames: FrameIds,
    /// The odometry that carries the pose.
    pub odometry: OdometrySourceKind,
}

/// Sends every pose from `poses` to `target` until the pose output stops. Binds an ephemeral
/// port of `target`'s address family; the error names `pose_out.udp`.
pub async fn spawn_udp(
    target: SocketAddr,
    labels: UdpLabels,
    poses: broadcast::Receiver<RobotPose>,
) -> anyhow::Result<JoinHandle<()>> {
    let local: SocketAddr = if target.is_ipv4() {
        "0.0.0.0:0".parse()?
    } else {
        "[::]:0".parse()?
    };
    let socket = UdpSocket::bind(local)
        .await
        .map_err(|e| anyhow::anyhow!("pose_out.udp {target}: cannot bind a socket: {e}"))?;
    tracing::info!(%target, "robot-side poses go out as UDP JSON");
    Ok(tokio::spawn(send_all(socket, target, labels, poses)))
}

async fn send_all(
    socket: UdpSocket,
    target: SocketAddr,
    labels: UdpLabels,
    mut poses: broadcast::Receiver<RobotPose>,
) {
    let mut failures = 0u64;
    loop {
        let pose = match poses.recv().await {
            Ok(p) => p,
            Err(broadcast::error::RecvError::Lagged(n)) => {
                tracing::warn!(skipped = n, %target, "UDP pose output fell behind; poses skipped");
                continue;
            }
            Err(broadcast::error::RecvError::Closed) => return,
        };
        let doc = PoseDatagram::new(
            &labels.robot_id,
            &labels.frames,
            labels.odometry.as_str(),
            &pose,
        );
        let bytes = match serde_json::to_vec(&doc) {
            Ok(b) => b,
            Err(e) => {
                tracing::warn!(error = %e, "pose not encoded");
                continue;
            }
        };
        if let Err(e) = socket.send_to(&bytes, target).await {
            // Nobody listening yet gives "connection refused" from the previous datagram's ICMP
            // answer: normal while the robot's software starts.
            if failures.is_multiple_of(LOG_EVERY) {
                tracing::warn!(%target, error = %e, failures, "UDP pose not sent");
            }
            failures += 1;
        }
    }
}
