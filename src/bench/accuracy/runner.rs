//! Runs one experiment end to end: a server on a temporary SQLite file, the
//! scenario's map uploaded over REST, one registered robot per start whose
//! simulated agent renders every frame, detects its LEDs and streams the
//! observation over gRPC; the server's answer (its EKF pose, the landmark
//! fix of that observation and the landmarks it identified) is recorded
//! beside the simulator's ground truth.

use asterism_edge::agent::{SimAgent, calibrate_colours};
use asterism_model::Pose2;
use asterism_proto::v1 as pb;
use asterism_server::store;
use indicatif::ProgressBar;

use super::experiments::Experiment;
use crate::bench::fleet::register;
use crate::bench::server::BenchServer;
use crate::link;

/// A pose (x m, y m, θ rad).
pub type Xyt = (f64, f64, f64);

/// One frame of one robot.
#[derive(Debug, Clone)]
pub struct FrameSample {
    /// Simulation time, s.
    pub t_s: f64,
    /// Ground truth.
    pub truth: Xyt,
    /// The server's EKF pose; `None` while the robot is uninitialized.
    pub ekf: Option<Xyt>,
    /// Its covariance, row-major (m², m·rad, rad²).
    pub ekf_cov: Option<[f64; 9]>,
    /// The landmark fix of this observation alone.
    pub fix: Option<Xyt>,
    /// Its covariance, row-major.
    pub fix_cov: Option<[f64; 9]>,
    /// Wheel odometry alone, dead-reckoned in the map from the true start.
    pub odometry: Xyt,
    /// Landmarks the server identified.
    pub identified: Vec<String>,
    /// Landmarks with lit LEDs in the frame (truth).
    pub in_view: Vec<String>,
}

/// Everything one robot of an experiment recorded.
#[derive(Debug, Clone)]
pub struct RobotTrace {
    /// Its start (x m, y m, θ rad).
    pub start: [f64; 3],
    /// Its frames in order.
    pub frames: Vec<FrameSample>,
    /// Observations the server refused (each is logged).
    pub refused: u64,
    /// Times the server relocalized the robot (its `asterism_relocalizations_total` over the run);
    /// none of these robots is ever carried away.
    pub relocalizations: u64,
}

/// Frames an experiment will render (for the progress bar).
pub fn frame_count(e: &Experiment) -> u64 {
    let s = &e.scenario;
    let end = if s.duration_s > 0.0 {
        s.duration_s
    } else {
        asterism_edge::sim::robot::RobotSim::path_time_estimate(&s.robot)
    };
    let per_robot = ((end * s.frame_rate_hz).floor() as u64).saturating_add(1);
    per_robot.saturating_mul(e.starts.len().max(1) as u64)
}

/// Runs `e` against a fresh server; `progress` advances one step per frame.
pub async fn run(e: &Experiment, progress: &ProgressBar) -> anyhow::Result<Vec<RobotTrace>> {
    let server = match (e.self_calibration, e.bias_considered) {
        (None, None) => BenchServer::start().await?,
        (learn, bias) => {
            BenchServer::start_with(|c| {
                c.filter.self_calibration = learn.unwrap_or(c.filter.self_calibration);
                c.filter.fix_bias_considered = bias.unwrap_or(c.filter.fix_bias_considered);
            })
            .await?
        }
    };
    let map = e.served_map.as_ref().unwrap_or(&e.scenario.map_document);
    let starts = if e.starts.is_empty() {
        vec![e.scenario.robot.start]
    } else {
        e.starts.clone()
    };
    let api = format!("http://{}/v1", server.http);
    let tokens = register(&api, &server.admin_key, map, starts.len()).await?;
    let palette = calibrate_colours(&e.scenario)?;
    let mut traces = Vec::with_capacity(starts.len());
    for (i, (start, token)) in starts.iter().zip(&tokens).enumerate() {
        let mut s = e.scenario.clone();
        s.robot.start = *start;
        s.seed = e.scenario.seed.wrapping_add(i as u64 * 7919);
        let robot = format!("robot-{i}");
        traces.push(stream_robot(&server, token, &robot, &s, &palette, progress).await?);
    }
    server.stop().await?;
    Ok(traces)
}

/// Streams every frame of scenario `s` as robot `robot` (token `token`) in a new session, with
/// the relocalizations the server counted meanwhile.
pub async fn stream_robot(
    server: &BenchServer,
    token: &str,
    robot: &str,
    s: &asterism_edge::sim::scenario::Scenario,
    palette: &asterism_edge::vision::Palette,
    progress: &ProgressBar,
) -> anyhow::Result<RobotTrace> {
    let agent = SimAgent::with_palette(s, store::now_ns(), None, palette.clone())?;
    let session = link::open(server.grpc, token, agent.hello(robot, s)).await?;
    let before = server.relocalizations().await?;
    let mut trace = drive(agent, session, s.robot.start, progress).await?;
    trace.relocalizations = server.relocalizations().await?.saturating_sub(before);
    Ok(trace)
}

/// Streams every frame of one robot, one observation at a time.
async fn drive(
    mut agent: SimAgent,
    mut session: link::LinkSession,
    start: [f64; 3],
    progress: &ProgressBar,
) -> anyhow::Result<RobotTrace> {
    let mut trace = RobotTrace {
        start,
        frames: Vec::new(),
        refused: 0,
        relocalizations: 0,
    };
    let mut origin: Option<(Pose2, Pose2)> = None;
    while let Some(frame) = agent.next_frame()? {
        progress.inc(1);
        let step = &frame.step;
        let in_view = lit_landmarks(step);
        session.observe(frame.observation).await?;
        let answers = session.answers().await?;
        let mut pose = None;
        for m in answers {
            match m.body {
                Some(pb::server_message::Body::Pose(p)) => pose = Some(p),
                Some(pb::server_message::Body::Error(err)) => {
                    tracing::warn!(
                        seq = err.seq,
                        field = err.field,
                        message = err.message,
                        "observation refused"
                    );
                    trace.refused += 1;
                }
                _ => {}
            }
        }
        let odo = step.odometry.pose;
        let (truth0, odo0) = *origin.get_or_insert((step.truth, odo));
        let p = pose.as_ref();
        trace.frames.push(FrameSample {
            t_s: step.time_s,
            truth: (step.truth.x, step.truth.y, step.truth.theta),
            ekf: p
                .filter(|p| p.status != pb::TrackingStatus::Uninitialized as i32)
                .map(|p| (p.x, p.y, p.theta)),
            ekf_cov: p
                .filter(|p| p.status != pb::TrackingStatus::Uninitialized as i32)
                .and_then(|p| p.covariance.as_slice().try_into().ok()),
            fix: p.and_then(|p| p.fix.as_ref()).map(|f| (f.x, f.y, f.theta)),
            fix_cov: p
                .and_then(|p| p.fix.as_ref())
                .and_then(|f| f.covariance.as_slice().try_into().ok()),
            odometry: dead_reckoned(&truth0, &odo0, &odo),
            identified: p.map(|p| p.landmark_ids.clone()).unwrap_or_default(),
            in_view,
        });
    }
    Ok(trace)
}

/// Ids of the landmarks with at least one lit LED in the frame.
fn lit_landmarks(step: &asterism_edge::sim::world::FrameStep) -> Vec<String> {
    let mut ids: Vec<String> = Vec::new();
    for led in step.render.iter().flat_map(|r| &r.leds).filter(|l| l.lit) {
        if !ids.contains(&led.landmark_id) {
            ids.push(led.landmark_id.clone());
        }
    }
    ids
}

/// The map pose odometry alone gives: the true start composed with the
/// odometry's motion since the start, `truth0 ⊕ (odo0⁻¹ ⊕ odo)`.
pub fn dead_reckoned(truth0: &Pose2, odo0: &Pose2, odo: &Pose2) -> Xyt {
    let (dx, dy) = (odo.x - odo0.x, odo.y - odo0.y);
    let (s0, c0) = odo0.theta.sin_cos();
    // The motion in the odometry frame of the start.
    let (lx, ly) = (c0 * dx + s0 * dy, -s0 * dx + c0 * dy);
    let (s, c) = truth0.theta.sin_cos();
    let theta = truth0.theta + (odo.theta - odo0.theta);
    (
        truth0.x + c * lx - s * ly,
        truth0.y + s * lx + c * ly,
        asterism_model::wrap_angle(theta),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(x: f64, y: f64, theta: f64) -> Pose2 {
        Pose2 { x, y, theta }
    }

    #[test]
    fn dead_reckoning_rotates_the_odometry_motion_into_the_map() {
        // Odometry frame turned by +90° against the map: 1 m along odometry
        // x from an odometry heading of 0 is 1 m along the map heading π/2.
        let truth0 = pose(2.0, 3.0, std::f64::consts::FRAC_PI_2);
        let odo0 = pose(5.0, 5.0, 0.0);
        let (x, y, t) = dead_reckoned(&truth0, &odo0, &pose(6.0, 5.0, 0.1));
        assert!(
            (x - 2.0).abs() < 1e-12 && (y - 4.0).abs() < 1e-12,
            "{x} {y}"
        );
        assert!((t - (std::f64::consts::FRAC_PI_2 + 0.1)).abs() < 1e-12);
        // Unchanged odometry stays at the start.
        let (x, y, _) = dead_reckoned(&truth0, &odo0, &odo0);
        assert!((x - 2.0).abs() < 1e-12 && (y - 3.0).abs() < 1e-12);
    }
}
