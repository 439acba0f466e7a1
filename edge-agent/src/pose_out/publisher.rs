//! [`PoseOutput`]: the task that owns the [`PoseTracker`], feeds it the odometry, the server's
//! poses and the link's state, and fans every robot-side pose out to the sinks (a `broadcast`
//! channel: a sink that lags is told so and never holds the odometry back), plus the latest pose
//! on a `watch`. The conversions from the wire's messages live here, not in the maths.

use asterism_model::Pose2;
use asterism_proto::v1 as pb;
use nalgebra::Matrix3;
use tokio::sync::{broadcast, mpsc, watch};
use tokio::task::JoinHandle;

use super::{Handover, OdomPose, PoseOutParams, PoseTracker, RobotPose, ServerPose, ServerStatus};
use crate::agent::{LiveOdometry, OdomSample, OdometryMode, OdometrySource};
use crate::link::LinkStatus;

/// Poses a sink may fall behind by before it is told it lagged.
const SINK_BACKLOG: usize = 256;
/// Odometry samples queued for the tracker.
const FEED_BACKLOG: usize = 1024;

/// Which odometry carries the robot-side pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OdometrySourceKind {
    /// The wheels (with `mode = "wheels"` or `"both"`).
    Wheels,
    /// Ceiling visual odometry (`mode = "visual"`).
    Visual,
}

impl OdometrySourceKind {
    /// The odometry that carries the pose for a robot streaming `mode`: the wheels when it has
    /// them.
    pub fn of(mode: OdometryMode) -> Self {
        if mode.wheels() {
            Self::Wheels
        } else {
            Self::Visual
        }
    }

    /// `wheels` or `visual`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Wheels => "wheels",
            Self::Visual => "visual",
        }
    }
}

/// The running pose output of one robot.
pub struct PoseOutput {
    feed: mpsc::Sender<OdomPose>,
    poses: broadcast::Sender<RobotPose>,
    latest: watch::Receiver<Option<RobotPose>>,
    task: JoinHandle<()>,
}

impl PoseOutput {
    /// Starts the task: `server` is the link's latest server pose, `link` its state.
    pub fn spawn(
        params: PoseOutParams,
        server: watch::Receiver<Option<pb::PoseEstimate>>,
        link: watch::Receiver<LinkStatus>,
    ) -> Self {
        let (feed, rx) = mpsc::channel(FEED_BACKLOG);
        let (poses, _) = broadcast::channel(SINK_BACKLOG);
        let (latest_tx, latest) = watch::channel(None);
        let task = tokio::spawn(run(
            PoseTracker::new(params),
            Inputs { rx, server, link },
            poses.clone(),
            latest_tx,
        ));
        Self {
            feed,
            poses,
            latest,
            task,
        }
    }

    /// Queues one odometry sample (waits only if the tracker is far behind).
    pub async fn odometry(&self, sample: OdomPose) {
        let _ = self.feed.send(sample).await;
    }

    /// A sender of odometry samples, for a feed task.
    pub fn feed(&self) -> mpsc::Sender<OdomPose> {
        self.feed.clone()
    }

    /// Every robot-side pose from now on: the one source of every sink.
    pub fn subscribe(&self) -> broadcast::Receiver<RobotPose> {
        self.poses.subscribe()
    }

    /// The latest robot-side pose.
    pub fn latest(&self) -> watch::Receiver<Option<RobotPose>> {
        self.latest.clone()
    }
}

impl Drop for PoseOutput {
    fn drop(&mut self) {
        self.task.abort();
    }
}

struct Inputs {
    rx: mpsc::Receiver<OdomPose>,
    server: watch::Receiver<Option<pb::PoseEstimate>>,
    link: watch::Receiver<LinkStatus>,
}

async fn run(
    mut tracker: PoseTracker,
    mut inputs: Inputs,
    poses: broadcast::Sender<RobotPose>,
    latest: watch::Sender<Option<RobotPose>>,
) {
    let (mut server_open, mut link_open) = (true, true);
    tracker.set_link(inputs.link.borrow_and_update().connected);
    loop {
        tokio::select! {
            biased;
            changed = inputs.server.changed(), if server_open => match changed {
                Ok(()) => {
                    let pose = inputs.server.borrow_and_update().clone();
                    if let Some(p) = pose {
                        server_pose(&mut tracker, &p);
                    }
                }
                Err(_) => server_open = false,
            },
            changed = inputs.link.changed(), if link_open => match changed {
                Ok(()) => tracker.set_link(inputs.link.borrow_and_update().connected),
                Err(_) => {
                    link_open = false;
                    tracker.set_link(false);
                }
            },
            sample = inputs.rx.recv() => {
                let Some(sample) = sample else { return };
                match tracker.on_odometry(sample) {
                    Ok(pose) => {
                        latest.send_replace(Some(pose.clone()));
                        let _ = poses.send(pose);
                    }
                    Err(e) => tracing::debug!(t_s = sample.t_s, "odometry sample not used: {e}"),
                }
            }
        }
    }
}

/// Hands one server pose to the tracker and logs what it did.
fn server_pose(tracker: &mut PoseTracker, p: &pb::PoseEstimate) {
    let server = match server_pose_of(p) {
        Ok(s) => s,
        Err(reason) => {
            tracing::warn!(
                seq = p.seq,
                reason,
                "server pose not usable for the robot-side pose"
            );
            return;
        }
    };
    match tracker.on_server_pose(server) {
        Handover::Initialized => tracing::info!(seq = p.seq, "robot-side pose initialized"),
        Handover::Blending {
            mahalanobis2,
            offset,
        } => tracing::info!(
            seq = p.seq,
            mahalanobis2,
            dx_m = offset.x,
            dy_m = offset.y,
            dtheta_rad = offset.z,
            "robot-side pose blends to the server's"
        ),
        Handover::Refused(reason) => tracing::warn!(seq = p.seq, reason, "server pose refused"),
        other => tracing::trace!(seq = p.seq, ?other, "server pose"),
    }
}

/// The plain values of a server pose; the error says what is missing.
pub fn server_pose_of(p: &pb::PoseEstimate) -> Result<ServerPose, &'static str> {
    let stamp_ns = p
        .stamp
        .as_ref()
        .and_then(asterism_proto::ns_from_timestamp)
        .ok_or("no stamp")?;
    let covariance = matrix(&p.covariance).ok_or("covariance does not have 9 values")?;
    let status = match pb::TrackingStatus::try_from(p.status) {
        Ok(pb::TrackingStatus::Tracking) => ServerStatus::Tracking,
        Ok(pb::TrackingStatus::DeadReckoning) => ServerStatus::DeadReckoning,
        Ok(pb::TrackingStatus::Lost) => ServerStatus::Lost,
        _ => ServerStatus::Uninitialized,
    };
    Ok(ServerPose {
        seq: p.seq,
        map_id: p.map_id.clone(),
        stamp_s: asterism_model::time::ns_to_s(stamp_ns),
        pose: Pose2::new(p.x, p.y, p.theta),
        covariance,
        status,
        last_fix_age_s: (p.last_fix_age_s >= 0.0).then_some(p.last_fix_age_s),
    })
}

/// The odometry an observation carries, of `kind`, at its capture time.
pub fn odometry_of_observation(o: &pb::Observation, kind: OdometrySourceKind) -> Option<OdomPose> {
    let t_s = capture_time_s(o)?;
    let odometry = match kind {
        OdometrySourceKind::Wheels => o.wheel_odometry.as_ref()?,
        OdometrySourceKind::Visual => o.visual_odometry.as_ref()?,
    };
    Some(OdomPose {
        t_s,
        pose: Pose2::new(odometry.x, odometry.y, odometry.theta),
        cov: matrix(&odometry.covariance)?,
    })
}

/// An observation's capture time, UNIX-epoch s (`None` without a valid one).
fn capture_time_s(o: &pb::Observation) -> Option<f64> {
    o.capture_time
        .as_ref()
        .and_then(asterism_proto::ns_from_timestamp)
        .map(asterism_model::time::ns_to_s)
}

/// A 3×3 matrix from 9 row-major values.
fn matrix(values: &[f64]) -> Option<Matrix3<f64>> {
    (values.len() == 9).then(|| Matrix3::from_row_slice(values))
}

/// A live or recorded odometry sample as the tracker takes it (its variances on the diagonal).
pub fn odom_pose_of(s: &OdomSample) -> OdomPose {
    OdomPose {
        t_s: s.t_s,
        pose: Pose2::new(s.pose[0], s.pose[1], s.pose[2]),
        cov: Matrix3::from_diagonal(&s.var.into()),
    }
}

/// Forwards every live odometry sample to `feed` as it arrives, until the pose output stops.
pub fn spawn_live_feed(live: &LiveOdometry, feed: mpsc::Sender<OdomPose>) -> JoinHandle<()> {
    let mut samples = live.subscribe();
    tokio::spawn(async move {
        loop {
            let sample = tokio::select! {
                s = samples.recv() => s,
                () = feed.closed() => return,
            };
            match sample {
                Ok(s) => {
                    if feed.send(odom_pose_of(&s)).await.is_err() {
                        return;
                    }
                }
                Err(broadcast::error::RecvError::Lagged(n)) => {
                    tracing::warn!(skipped = n, "robot-side pose fell behind the live odometry");
                }
                Err(broadcast::error::RecvError::Closed) => return,
            }
        }
    })
}

/// How the odometry reaches the tracker in a robot's run loop: live samples by a task of their
/// own; a recording's samples up to each frame's time; otherwise each observation's own.
#[derive(Debug)]
pub enum FrameFeed {
    /// Live: a feed task sends every sample; nothing to do per frame.
    Live(JoinHandle<()>),
    /// A recording, and the index of its next sample to send.
    Recorded(Vec<OdomSample>, usize),
    /// The odometry each observation carries.
    Observation(OdometrySourceKind),
}

/// The feed for a robot streaming `mode` from `source` (its wheel odometry, if any).
pub fn frame_feed(
    source: Option<&OdometrySource>,
    mode: OdometryMode,
    output: &PoseOutput,
) -> FrameFeed {
    match (OdometrySourceKind::of(mode), source) {
        (OdometrySourceKind::Wheels, Some(OdometrySource::Live(live))) => {
            FrameFeed::Live(spawn_live_feed(live, output.feed()))
        }
        (OdometrySourceKind::Wheels, Some(OdometrySource::Recorded(samples))) => {
            FrameFeed::Recorded(samples.clone(), 0)
        }
        (kind, _) => FrameFeed::Observation(kind),
    }
}

impl FrameFeed {
    /// Sends the odometry due with observation `o` (up to its capture time) before it is
    /// streamed, so the server's answer finds it in the history.
    pub async fn frame(&mut self, o: &pb::Observation, output: &PoseOutput) {
        match self {
            Self::Live(_) => {}
            Self::Recorded(samples, next) => {
                let Some(t_s) = capture_time_s(o) else { return };
                while let Some(s) = samples.get(*next).filter(|s| s.t_s <= t_s) {
                    output.odometry(odom_pose_of(s)).await;
                    *next += 1;
                }
            }
            Self::Observation(kind) => {
                if let Some(sample) = odometry_of_observation(o, *kind) {
                    output.odometry(sample).await;
                }
            }
        }
    }
}

impl Drop for FrameFeed {
    fn drop(&mut self) {
        if let Self::Live(task) = self {
            task.abort();
        }
    }
}
