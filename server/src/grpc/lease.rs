//! A stream's hold on its robot's lease (see `cluster`): taken before the stream opens, given
//! back when it ends.

use std::sync::Arc;

use tonic::Status;

use super::EdgeLinkService;
use crate::cluster::Cluster;
use crate::fleet::RobotLink;

impl EdgeLinkService {
    /// Takes `robot`'s lease for a new stream; UNAVAILABLE (the edge tries its next server)
    /// while another live server holds it or the database cannot be reached.
    pub(super) async fn claim(&self, robot: &RobotLink) -> Result<Option<LeaseGuard>, Status> {
        let Some(cluster) = &self.cluster else {
            return Ok(None);
        };
        match cluster.claim(robot).await {
            Ok(claim) => Ok(Some(LeaseGuard {
                cluster: cluster.clone(),
                robot: robot.record.id.clone(),
                claim,
            })),
            Err(e) => {
                tracing::info!(robot = %robot.record.id, error = %e, "edge link refused: no lease");
                Err(Status::unavailable(e.to_string()))
            }
        }
    }
}

/// A stream's hold on its robot's lease: released when the stream ends (dropped).
pub(super) struct LeaseGuard {
    cluster: Arc<Cluster>,
    robot: String,
    /// The stream's claim (see [`Cluster::claim`]).
    claim: u64,
}

impl Drop for LeaseGuard {
    fn drop(&mut self) {
        self.cluster.stream_ended(&self.robot, self.claim);
    }
}
