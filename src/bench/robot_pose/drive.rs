//! The robot-side pose of one rendered robot (the ABCBA wheelchair, [`scenarios::ABCBA`]) driven
//! frame by frame against a benchmark server: the edge's [`EdgeLink`] streams each observation,
//! its [`PoseOutput`] takes the odometry each observation carries (so the output runs at the
//! frame rate, 30 Hz) and the server's answers, as `asterism-edge run` wires them. Each frame
//! waits for the server's answer before the next is captured, so at every output instant the
//! newest server answer is the previous frame's. For a link loss the server's answers are withheld
//! from the pose output (the link itself stays up), so the outage starts at a known frame.

use std::path::Path;
use std::time::Duration;

use anyhow::Context;
use asterism_edge::agent::{OdometryMode, SimAgent, SimFrame};
use asterism_edge::link::{EdgeLink, LinkConfig};
use asterism_edge::pose_out::{FrameFeed, PoseOutParams, PoseOutput, RobotPose, frame_feed};
use asterism_edge::sim::scenario::Scenario;
use asterism_edge::sim::scenarios;
use asterism_model::Pose2;
use asterism_proto::v1 as pb;
use asterism_server::store;
use tokio::sync::{broadcast, mpsc, watch};

use super::{Truths, rms};
use crate::bench::fleet::register;
use crate::bench::server::BenchServer;

/// How long to wait for one server answer before giving up, s.
const ANSWER_TIMEOUT_S: u64 = 20;

/// The ABCBA scenario at `speed_m_per_s` without its pauses at the waypoints, seed `seed`.
pub fn scenario(speed_m_per_s: f64, seed: u64) -> anyhow::Result<Scenario> {
    let mut s = Scenario::parse(scenarios::ABCBA, Path::new("."))?;
    s.robot.speed_m_per_s = speed_m_per_s;
    s.robot.pause_s = 0.0;
    s.seed = seed;
    Ok(s)
}

/// One robot, its link, its pose output and what it recorded.
struct Robot {
    agent: SimAgent,
    link: EdgeLink,
    output: PoseOutput,
    feed: FrameFeed,
    /// The server's poses as the pose output sees them (withheld during an outage).
    relayed: watch::Receiver<Option<pb::PoseEstimate>>,
    withhold: watch::Sender<bool>,
    poses: mpsc::UnboundedReceiver<RobotPose>,
    /// The truth at every capture stamp.
    truths: Truths,
    /// The server's position answer for each observation (x m, y m), by sequence number.
    answers: std::collections::HashMap<u64, (f64, f64)>,
    server: BenchServer,
}

impl Robot {
    async fn start(s: &Scenario) -> anyhow::Result<Self> {
        let server = BenchServer::start().await?;
        let api = format!("http://{}/v1", server.http);
        let token = register(&api, &server.admin_key, &s.map_document, 1).await?;
        let agent = SimAgent::new(s, store::now_ns())?;
        let hello = agent.hello("robot-0", s);
        let mut config = LinkConfig::new(format!("http://{}", server.grpc), &token[0], hello);
        config.backoff_initial = Duration::from_millis(20);
        let link = EdgeLink::spawn(config);
        let (withhold, withheld) = watch::channel(false);
        let relayed = relay(link.poses.clone(), withheld);
        let output = PoseOutput::spawn(
            PoseOutParams::default(),
            relayed.clone(),
            link.status.clone(),
        );
        let feed = frame_feed(None, OdometryMode::Wheels, &output);
        let poses = collect(output.subscribe());
        Ok(Self {
            agent,
            link,
            output,
            feed,
            relayed,
            withhold,
            poses,
            truths: Truths::default(),
            answers: Default::default(),
            server,
        })
    }

    /// Drives one frame: its odometry to the pose output, the observation to the server, then
    /// waits for the answer (as the pose output sees it, unless withheld). `None` at the path's end.
    async fn drive(&mut self) -> anyhow::Result<Option<SimFrame>> {
        let Some(f) = self.agent.next_frame()? else {
            return Ok(None);
        };
        let stamp_ns = f
            .observation
            .capture_time
            .as_ref()
            .and_then(asterism_proto::ns_from_timestamp)
            .context("a capture stamp")?;
        let stamp_s = asterism_model::time::ns_to_s(stamp_ns);
        self.truths
            .push(stamp_s, f.step.truth, f.step.twist.v.abs());
        self.feed.frame(&f.observation, &self.output).await;
        let seq = f.observation.seq;
        self.link.send(f.observation.clone()).await?;
        let withheld = *self.withhold.borrow();
        let mut answers = if withheld {
            self.link.poses.clone()
        } else {
            self.relayed.clone()
        };
        let wait = answers.wait_for(|p| p.as_ref().is_some_and(|p| p.seq >= seq));
        let pose = tokio::time::timeout(Duration::from_secs(ANSWER_TIMEOUT_S), wait)
            .await
            .with_context(|| format!("no server answer to observation {seq}"))??
            .clone()
            .context("an answer")?;
        if pose.status != pb::TrackingStatus::Uninitialized as i32 {
            self.answers.insert(pose.seq, (pose.x, pose.y));
        }
        Ok(Some(f))
    }

    /// Every robot-side pose published so far.
    async fn published(&mut self) -> Vec<RobotPose> {
        // The collector is a task of its own: give it the poses of the last frames.
        tokio::time::sleep(Duration::from_millis(200)).await;
        let mut out = Vec::new();
        while let Ok(p) = self.poses.try_recv() {
            out.push(p);
        }
        out
    }

    async fn close(self) -> anyhow::Result<()> {
        self.link.close(Duration::from_millis(500)).await;
        self.server.stop().await
    }
}

/// The server's poses from `from`, passed on while `withheld` is false.
fn relay(
    mut from: watch::Receiver<Option<pb::PoseEstimate>>,
    withheld: watch::Receiver<bool>,
) -> watch::Receiver<Option<pb::PoseEstimate>> {
    let (tx, rx) = watch::channel(None);
    tokio::spawn(async move {
        while from.changed().await.is_ok() {
            let pose = from.borrow_and_update().clone();
            if !*withheld.borrow() && tx.send(pose).is_err() {
                return;
            }
        }
    });
    rx
}

/// Every pose from `rx` into an unbounded queue (a broadcast receiver left unread loses the
/// oldest).
fn collect(mut rx: broadcast::Receiver<RobotPose>) -> mpsc::UnboundedReceiver<RobotPose> {
    let (tx, out) = mpsc::unbounded_channel();
    tokio::spawn(async move {
        loop {
            match rx.recv().await {
                Ok(p) => {
                    if tx.send(p).is_err() {
                        return;
                    }
                }
                Err(broadcast::error::RecvError::Lagged(n)) => {
                    tracing::warn!(skipped = n, "robot-side poses missed by the bench");
                }
                Err(broadcast::error::RecvError::Closed) => return,
            }
        }
    });
    out
}

/// The robot-side pose against the raw server answers held, at a set of output instants.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Comparison {
    /// Output instants compared.
    pub instants: usize,
    /// RMS position error of the robot-side pose, m.
    pub extrapolated_rms_m: f64,
    /// RMS position error of the newest server answer held (zero-order hold), m.
    pub held_rms_m: f64,
    /// `held_rms_m / extrapolated_rms_m`.
    pub ratio: f64,
}

impl Comparison {
    fn of(pairs: &[(f64, f64)]) -> Self {
        let ext: Vec<f64> = pairs.iter().map(|p| p.0).collect();
        let held: Vec<f64> = pairs.iter().map(|p| p.1).collect();
        let (extrapolated_rms_m, held_rms_m) = (rms(&ext), rms(&held));
        Self {
            instants: pairs.len(),
            extrapolated_rms_m,
            held_rms_m,
            ratio: held_rms_m / extrapolated_rms_m,
        }
    }
}

/// The robot-side pose against the raw server answers held, over a whole drive.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ExtrapolationRow {
    /// Robot speed set in the scenario, m/s.
    pub speed_m_per_s: f64,
    /// Mean speed over the drive (turns on the spot included), m/s.
    pub mean_speed_m_per_s: f64,
    /// At the instants the robot drove at 90 % of the set speed or more.
    pub driving: Comparison,
    /// At every output instant with a pose and an answer.
    pub whole: Comparison,
}

/// Drives the whole path with the server answering; compares at every output instant.
pub async fn extrapolation(speed_m_per_s: f64, seed: u64) -> anyhow::Result<ExtrapolationRow> {
    let s = scenario(speed_m_per_s, seed)?;
    let mut robot = Robot::start(&s).await?;
    while robot.drive().await?.is_some() {}
    let poses = robot.published().await;
    let (mut whole, mut driving) = (Vec::new(), Vec::new());
    for p in &poses {
        let Some(e) = &p.estimate else { continue };
        let (Some((truth, speed)), Some(&(hx, hy))) =
            (robot.truths.at(p.stamp_s), robot.answers.get(&e.server_seq))
        else {
            continue;
        };
        let pair = (
            distance(&e.pose, &truth),
            (hx - truth.x).hypot(hy - truth.y),
        );
        whole.push(pair);
        if speed >= 0.9 * speed_m_per_s {
            driving.push(pair);
        }
    }
    let mean_speed_m_per_s = robot.truths.mean_speed();
    robot.close().await?;
    anyhow::ensure!(!driving.is_empty(), "no robot-side pose while driving");
    Ok(ExtrapolationRow {
        speed_m_per_s,
        mean_speed_m_per_s,
        driving: Comparison::of(&driving),
        whole: Comparison::of(&whole),
    })
}

fn distance(p: &Pose2, truth: &Pose2) -> f64 {
    (p.x - truth.x).hypot(p.y - truth.y)
}

/// The robot-side pose some time after the server's answers stopped.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LossPoint {
    /// Odometry time since the server pose it rests on, s.
    pub after_s: f64,
    /// The pose's status.
    pub status: String,
    /// Position error against the truth, m.
    pub error_m: f64,
    /// Its own σ: √((σ²ₓ + σ²ᵧ) / 2), m.
    pub sigma_m: f64,
    /// `error_m / sigma_m`.
    pub ratio: f64,
}

/// One link loss.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LossRow {
    /// Scenario seed.
    pub seed: u64,
    /// Scenario time the server's answers stopped at, s.
    pub from_s: f64,
    /// After 2 s and after 10 s.
    pub points: Vec<LossPoint>,
}

/// Drives with the server answering until `from_s` (scenario time), then withholds its answers
/// for the longest of `checks` (odometry time since the last answer, s; 0 gives the first pose
/// after the last answer).
pub async fn link_loss(
    speed_m_per_s: f64,
    seed: u64,
    from_s: f64,
    checks: &[f64],
) -> anyhow::Result<LossRow> {
    let s = scenario(speed_m_per_s, seed)?;
    let mut robot = Robot::start(&s).await?;
    let last = checks.iter().copied().fold(0.0, f64::max);
    let (mut end_s, mut withheld_at) = (None, f64::INFINITY);
    while let Some(f) = robot.drive().await? {
        let t = f.step.time_s;
        if t >= from_s && end_s.is_none() {
            robot.withhold.send_replace(true);
            withheld_at = robot.truths.last_s().unwrap_or_default();
            end_s = Some(t + last + 0.2);
        }
        if end_s.is_some_and(|e| t >= e) {
            break;
        }
    }
    anyhow::ensure!(
        end_s.is_some_and(|e| robot.truths.last_s().is_some_and(|l| l >= e - 1e-6)),
        "the path ended before {last} s of link loss from {from_s} s"
    );
    let poses = robot.published().await;
    let mut points = Vec::new();
    for &after_s in checks {
        let p = poses
            .iter()
            .filter(|p| p.stamp_s > withheld_at)
            .find(|p| {
                p.estimate
                    .as_ref()
                    .is_some_and(|e| e.server_age_s >= after_s)
            })
            .with_context(|| format!("no pose {after_s} s after the last answer"))?;
        let e = p.estimate.as_ref().context("an estimate")?;
        let truth = robot.truths.at(p.stamp_s).context("the truth")?;
        let error_m = distance(&e.pose, &truth.0);
        let sigma_m = ((e.covariance[(0, 0)] + e.covariance[(1, 1)]) / 2.0).sqrt();
        points.push(LossPoint {
            after_s: e.server_age_s,
            status: p.status.as_str().to_owned(),
            error_m,
            sigma_m,
            ratio: error_m / sigma_m,
        });
    }
    robot.close().await?;
    Ok(LossRow {
        seed,
        from_s,
        points,
    })
}
