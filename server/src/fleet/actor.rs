//! The robot actor: one tokio task owns each robot's filter and reads an inbox.
//! It applies observations in order, answers the stream that sent them, and
//! publishes the latest pose on a `watch` channel that REST reads without
//! locks.

use asterism_model::{CameraMount, Pose2};
use std::sync::Arc;

use nalgebra::Matrix3;
use tokio::sync::{mpsc, oneshot, watch};

use super::events::{EventBody, EventHub, EventKind};
use super::history::PoseRow;
use super::input::{ObsError, ObservationInput};
use super::localizer::Localizer;
use super::map_snapshot::MapSnapshot;
use super::params::FilterConfig;
use super::session::Session;
use super::snapshot::PoseSnapshot;
use crate::clock::Clock;
use crate::store::StoredPose;

/// Inbox capacity per robot, commands. A robot streams one observation at a
/// time, so this only buffers REST commands and reconnects.
pub const INBOX: usize = 64;

/// What the rest of the server asks of a robot actor.
#[derive(Debug)]
pub enum Command {
    /// A new stream started. It supersedes any older stream of the robot;
    /// the camera mounting may have changed, and a new session starts
    /// sequence numbers and the odometry baseline afresh.
    StreamOpened {
        /// Camera mounting from the hello.
        mount: CameraMount,
        /// What the hello declares about the bearings' errors, and the frame rate (Hz).
        errors: (asterism_localize::filter::DeclaredErrors, f64),
        /// The robot's own top speed and turn rate from the hello.
        limits: super::MotionLimits,
        /// How far the robot's IR trigger reaches, from the hello.
        reach: Option<asterism_localize::locate::IrReach>,
        /// The edge's session id from the hello.
        session: u64,
        /// The stream's generation and the highest sequence number the
        /// session had applied.
        reply: oneshot::Sender<(u64, u64)>,
    },
    /// Apply one observation.
    Observe {
        /// The validated observation.
        obs: Box<ObservationInput>,
        /// Generation of the stream it came on; a superseded stream's
        /// observations are refused.
        generation: u64,
        /// The outcome.
        reply: oneshot::Sender<Observed>,
    },
    /// An operator's initial pose ("2D pose estimate").
    SetPose {
        /// Pose (x m, y m, θ rad) in the map frame.
        pose: Pose2,
        /// Its covariance.
        cov: Matrix3<f64>,
        /// The new snapshot, or why the pose was refused.
        reply: oneshot::Sender<Result<PoseSnapshot, String>>,
    },
    /// Continue from a state read back from the database (another server served the robot
    /// meanwhile, or serves it now): filter, session and durable sequence number as stored, any
    /// stream of the robot on this server superseded, nothing of the old state written.
    Restore {
        /// The stored state; `None` starts afresh (the robot has none).
        pose: Option<Box<StoredPose>>,
        /// Told once the actor continues from it.
        reply: Option<oneshot::Sender<()>>,
    },
    /// Stop the actor (robot deleted or server shutting down).
    Stop,
}

/// The answer to an observation.
#[derive(Debug)]
pub struct Observed {
    /// The new pose (shared with REST readers and live streams), or why the observation was
    /// refused.
    pub result: Result<Arc<PoseSnapshot>, ObsError>,
    /// Highest sequence number the session has recorded (applied, or
    /// refused for good): what the stream acknowledges.
    pub recorded_seq: u64,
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
    /// Where the robot's pose, status and place events go.
    pub events: Arc<EventHub>,
    /// Where fixes, relocalizations and place decisions are counted.
    pub metrics: Arc<crate::metrics::Metrics>,
    /// The robot's durable sequence number, which the history writer moves.
    pub durable: super::history::Durable,
    /// Where applied observations go while a survey of the robot's map is open.
    pub surveys: Arc<super::recorder::SurveyRecorder>,
    /// Where the evidence about the map's landmarks is gathered.
    pub health: Arc<super::health_book::HealthBook>,
}

/// Quiet time after which the newest pose, thinned out of the history, is written anyway, so
/// that the last observations before a pause become durable (and acknowledged) soon.
const QUIET: std::time::Duration = std::time::Duration::from_millis(200);

/// Spawns the actor; returns its inbox, its pose channel and its task.
pub fn spawn(
    setup: ActorSetup,
) -> (
    mpsc::Sender<Command>,
    watch::Receiver<Arc<PoseSnapshot>>,
    tokio::task::JoinHandle<()>,
) {
    let (tx, rx) = mpsc::channel(INBOX);
    let map_id: Arc<str> = setup.map.borrow().id.as_str().into();
    let restored = setup.restored.as_ref();
    let session = Session::new(
        setup.robot_id.clone(),
        &setup.config,
        restored.and_then(|p| p.link.as_ref()),
    );
    let localizer = Localizer::new(setup.robot_id.clone(), map_id, &setup.config, restored);
    let (pose_tx, pose_rx) = watch::channel(Arc::new(localizer.snapshot(setup.clock.now_ns())));
    let actor = Actor {
        session,
        localizer,
        setup,
        pose_tx,
        generation: 0,
        last_history_ns: i64::MIN,
        unsent: None,
        history_dropped: 0,
    };
    let task = tokio::spawn(actor.run(rx));
    (tx, pose_rx, task)
}

struct Actor {
    session: Session,
    localizer: Localizer,
    setup: ActorSetup,
    pose_tx: watch::Sender<Arc<PoseSnapshot>>,
    /// Generation of the current stream.
    generation: u64,
    /// Capture time of the last history row, ns.
    last_history_ns: i64,
    /// The newest pose when it is not in the history yet (thinned out by
    /// the history interval); written when the actor stops.
    unsent: Option<Arc<PoseSnapshot>>,
    history_dropped: u64,
}

impl Actor {
    async fn run(mut self, mut inbox: mpsc::Receiver<Command>) {
        let robot = self.setup.robot_id.clone();
        tracing::debug!(robot = %robot, "robot actor started");
        loop {
            let cmd = tokio::select! {
                cmd = inbox.recv() => match cmd {
                    Some(cmd) => cmd,
                    None => break,
                },
                () = tokio::time::sleep(QUIET), if self.unsent.is_some() => {
                    if let Some(last) = self.unsent.take() {
                        self.send_row(&last);
                    }
                    continue;
                }
            };
            match cmd {
                Command::StreamOpened {
                    mount,
                    errors: (declared, frame_rate_hz),
                    limits,
                    reach,
                    session,
                    reply,
                } => {
                    self.generation += 1;
                    self.localizer
                        .set_stream(mount, &declared, frame_rate_hz, reach);
                    let applied = self.session.stream_opened(session);
                    self.session.set_limits(limits);
                    if applied == 0 {
                        // A new session (or one with nothing recorded): nothing of it is stored
                        // yet, whatever an earlier session reached.
                        self.setup
                            .durable
                            .send_replace(super::history::DurableSeq { session, seq: 0 });
                    }
                    let _ = reply.send((self.generation, applied));
                }
                Command::Observe {
                    obs,
                    generation,
                    reply,
                } => {
                    let _ = reply.send(self.observe(&obs, generation));
                }
                Command::SetPose { pose, cov, reply } => {
                    let now = self.setup.clock.now_ns();
                    let result = self.localizer.set_pose(pose, cov, now);
                    let _ = reply.send(result.map(|()| (*self.publish(now, true)).clone()));
                }
                Command::Restore { pose, reply } => {
                    self.restore(pose.as_deref());
                    if let Some(reply) = reply {
                        let _ = reply.send(());
                    }
                }
                Command::Stop => break,
            }
        }
        if let Some(last) = self.unsent.take() {
            self.send_row(&last);
        }
        tracing::debug!(robot = %robot, "robot actor stopped");
    }

    fn observe(&mut self, obs: &ObservationInput, generation: u64) -> Observed {
        if generation != self.generation {
            return Observed {
                result: Err(ObsError::superseded()),
                recorded_seq: 0,
            };
        }
        let map = self.setup.map.borrow().clone();
        let now = self.setup.clock.now_ns();
        let before = self.session.recorded_seq();
        let result = self.apply(obs, &map).map(|()| self.publish(now, false));
        if let Ok(pose) = &result {
            let camera = self.localizer.mount().offset_m;
            self.setup
                .surveys
                .record(&map.id, &self.setup.robot_id, obs, &camera);
            self.setup.health.observe(&map, pose, obs, &camera);
        }
        if result.is_err() && self.session.recorded_seq() > before && self.unsent.is_none() {
            // Refused for good: the session moved on without a pose; store it soon, so the
            // refusal is durable and acknowledged too.
            let snapshot = self.localizer.snapshot(now);
            if snapshot.initialized {
                self.unsent = Some(Arc::new(snapshot));
            }
        }
        Observed {
            result,
            recorded_seq: self.session.recorded_seq(),
        }
    }

    /// Continues from `p`, or afresh (see [`Command::Restore`]).
    fn restore(&mut self, p: Option<&StoredPose>) {
        let config = &self.setup.config;
        let map_id: Arc<str> = self.setup.map.borrow().id.as_str().into();
        let robot = self.setup.robot_id.clone();
        let link = p.and_then(|p| p.link.as_ref());
        self.session = Session::new(robot.clone(), config, link);
        self.localizer = Localizer::new(robot, map_id, config, p);
        self.generation += 1;
        self.unsent = None;
        self.last_history_ns = i64::MIN;
        self.setup
            .durable
            .send_replace(super::history::DurableSeq::of(link));
        let snapshot = Arc::new(self.localizer.snapshot(self.setup.clock.now_ns()));
        let previous = self.pose_tx.send_replace(snapshot.clone());
        self.publish_events(&previous, &snapshot);
    }

    /// The session's checks, then the localizer; on a refusal nothing but the session's
    /// bookkeeping changes.
    fn apply(&mut self, obs: &ObservationInput, map: &MapSnapshot) -> Result<(), ObsError> {
        let motion = self.session.check(obs)?;
        if let Err(e) = self.localizer.resolve_colours(obs, map) {
            self.session.record_refused(obs.seq);
            return Err(e);
        }
        self.session.record(obs);
        self.localizer.apply(obs, motion.as_ref(), map);
        self.setup.metrics.add(&self.localizer.take_tally());
        Ok(())
    }

    /// Publishes the current pose to REST readers, the live streams and the history writer:
    /// one snapshot, shared by all of them.
    fn publish(&mut self, now_ns: i64, force_history: bool) -> Arc<PoseSnapshot> {
        let snapshot = Arc::new(self.localizer.snapshot(now_ns));
        let previous = self.pose_tx.send_replace(snapshot.clone());
        self.publish_events(&previous, &snapshot);
        if snapshot.initialized {
            let stamp = snapshot.stamp_ns.unwrap_or(now_ns);
            // A stamp before the last row means the edge clock went back (a
            // new session): start the spacing afresh.
            let due = stamp < self.last_history_ns
                || stamp.saturating_sub(self.last_history_ns) >= self.setup.history_interval_ns;
            if force_history || due {
                self.last_history_ns = stamp;
                self.send_row(&snapshot);
                self.unsent = None;
            } else {
                self.unsent = Some(snapshot.clone());
            }
        }
        snapshot
    }

    /// The pose event, and status and place events when those changed.
    fn publish_events(&self, previous: &PoseSnapshot, now: &Arc<PoseSnapshot>) {
        let (robot, map) = (&self.setup.robot_id, &now.map_id);
        let body = || EventBody::Pose(now.clone());
        let events = &self.setup.events;
        events.publish(robot, map, EventKind::Pose, body());
        if previous.status != now.status {
            events.publish(robot, map, EventKind::Status, body());
        }
        let place = |s: &PoseSnapshot| s.place.as_ref().map(|p| (p.id.clone(), p.status));
        if place(previous) != place(now) {
            events.publish(robot, map, EventKind::Place, body());
        }
    }

    /// Hands a row to the history writer: appended to the history and kept
    /// as the robot's last pose.
    fn send_row(&mut self, snapshot: &PoseSnapshot) {
        let durable = Some(self.setup.durable.clone());
        let row = PoseRow::Pose(
            Box::new(StoredPose {
                robot_id: self.setup.robot_id.to_string(),
                map_id: snapshot.map_id.to_string(),
                x: snapshot.pose.x,
                y: snapshot.pose.y,
                theta: snapshot.pose.theta,
                covariance: snapshot.covariance_row_major(),
                stamp_ns: snapshot.stamp_ns.unwrap_or(snapshot.published_ns),
                status: snapshot.status.as_str().to_owned(),
                last_fix_ns: snapshot.last_fix_ns,
                link: self.session.link_state(),
                camera_tilt: self.localizer.tilt_state(),
            }),
            durable,
        );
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
