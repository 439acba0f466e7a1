//! The robot actor: one tokio task owns each robot's filter and reads an inbox.
//! It applies observations in order, answers the stream that sent them, and
//! publishes the latest pose on a `watch` channel that REST reads without
//! locks.

use std::sync::Arc;

use nalgebra::{Matrix3, Vector3};
use tokio::sync::{mpsc, oneshot, watch};

use super::history::PoseRow;
use super::map_snapshot::MapSnapshot;
use super::observe::{LocalizerState, ObsError, ObservationInput};
use super::params::FilterConfig;
use super::snapshot::PoseSnapshot;
use crate::clock::Clock;
use crate::locate::Mount;
use crate::store::StoredPose;

/// Inbox capacity per robot, commands. A robot streams one observation at a
/// time, so this only buffers REST commands and reconnects.
pub const INBOX: usize = 64;

/// What the rest of the server asks of a robot actor.
#[derive(Debug)]
pub enum Command {
    /// A new stream started: sequence numbers and the odometry baseline begin
    /// afresh, and the camera mounting may have changed.
    StreamOpened {
        /// Camera mounting from the hello.
        mount: Mount,
        /// Answered once applied.
        reply: oneshot::Sender<()>,
    },
    /// Apply one observation.
    Observe {
        /// The validated observation.
        obs: Box<ObservationInput>,
        /// The new pose, or why the observation was refused.
        reply: oneshot::Sender<Result<PoseSnapshot, ObsError>>,
    },
    /// An operator's initial pose ("2D pose estimate").
    SetPose {
        /// Pose (x m, y m, θ rad) in the map frame.
        pose: Vector3<f64>,
        /// Its covariance.
        cov: Matrix3<f64>,
        /// The new snapshot, or why the pose was refused.
        reply: oneshot::Sender<Result<PoseSnapshot, String>>,
    },
    /// Stop the actor (robot deleted or server shutting down).
    Stop,
}

/// Everything an actor starts with.
pub struct ActorSetup {
    /// Robot id.
    pub robot_id: Arc<str>,
    /// The robot's map, updated when the map is edited.
    pub map: watch::Receiver<Arc<MapSnapshot>>,
    /// Shared settings.
    pub config: Arc<FilterConfig>,
    /// Pose restored from the database, if any.
    pub restored: Option<StoredPose>,
    /// Where pose rows go.
    pub history: mpsc::Sender<PoseRow>,
    /// Server clock.
    pub clock: Arc<dyn Clock>,
    /// Minimum spacing of history rows, ns.
    pub history_interval_ns: i64,
}

/// Spawns the actor; returns its inbox, its pose channel and its task.
pub fn spawn(
    setup: ActorSetup,
) -> (
    mpsc::Sender<Command>,
    watch::Receiver<PoseSnapshot>,
    tokio::task::JoinHandle<()>,
) {
    let (tx, rx) = mpsc::channel(INBOX);
    let state = LocalizerState::new(&setup);
    let (pose_tx, pose_rx) = watch::channel(state.snapshot(setup.clock.now_ns()));
    let actor = Actor {
        state,
        setup,
        pose_tx,
        last_history_ns: i64::MIN,
        history_dropped: 0,
    };
    let task = tokio::spawn(actor.run(rx));
    (tx, pose_rx, task)
}

struct Actor {
    state: LocalizerState,
    setup: ActorSetup,
    pose_tx: watch::Sender<PoseSnapshot>,
    last_history_ns: i64,
    history_dropped: u64,
}

impl Actor {
    async fn run(mut self, mut inbox: mpsc::Receiver<Command>) {
        let robot = self.setup.robot_id.clone();
        tracing::debug!(robot = %robot, "robot actor started");
        while let Some(cmd) = inbox.recv().await {
            match cmd {
                Command::StreamOpened { mount, reply } => {
                    self.state.stream_opened(mount);
                    let _ = reply.send(());
                }
                Command::Observe { obs, reply } => {
                    let map = self.setup.map.borrow().clone();
                    let now = self.setup.clock.now_ns();
                    let result = self.state.observe(&obs, &map, now);
                    let result = result.map(|()| self.publish(now, false));
                    let _ = reply.send(result);
                }
                Command::SetPose { pose, cov, reply } => {
                    let now = self.setup.clock.now_ns();
                    let result = self.state.set_pose(pose, cov, now);
                    let _ = reply.send(result.map(|()| self.publish(now, true)));
                }
                Command::Stop => break,
            }
        }
        tracing::debug!(robot = %robot, "robot actor stopped");
    }

    /// Publishes the current pose to REST readers and the history writer.
    fn publish(&mut self, now_ns: i64, force_history: bool) -> PoseSnapshot {
        let snapshot = self.state.snapshot(now_ns);
        self.pose_tx.send_replace(snapshot.clone());
        if snapshot.initialized {
            self.send_history(&snapshot, now_ns, force_history);
        }
        snapshot
    }

    fn send_history(&mut self, snapshot: &PoseSnapshot, now_ns: i64, force: bool) {
        let stamp = snapshot.stamp_ns.unwrap_or(now_ns);
        let keep =
            force || stamp.saturating_sub(self.last_history_ns) >= self.setup.history_interval_ns;
        if keep {
            self.last_history_ns = stamp;
        }
        let row = PoseRow {
            pose: StoredPose {
                robot_id: self.setup.robot_id.to_string(),
                map_id: snapshot.map_id.to_string(),
                x: snapshot.pose.x,
                y: snapshot.pose.y,
                theta: snapshot.pose.z,
                covariance: snapshot.covariance_row_major(),
                stamp_ns: stamp,
                status: snapshot.status.as_str().to_owned(),
                last_fix_ns: snapshot.last_fix_ns,
            },
            keep_in_history: keep,
        };
        if self.setup.history.try_send(row).is_err() {
            self.history_dropped += 1;
            if self.history_dropped.is_power_of_two() {
                tracing::warn!(
                    robot = %self.setup.robot_id,
                    dropped = self.history_dropped,
                    "pose history writer is behind; rows dropped"
                );
            }
        }
    }
}
