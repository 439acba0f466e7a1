//! The `vo-corridor` suite: the optical-flow paper's two experiments (Rusdinar & Kim 2013: the
//! laboratory route of Figs. 5–7 and the corridor with malfunctioning lights of Figs. 8–10), each run
//! with wheel odometry only, visual odometry only and both, each without and with landmarks, through
//! the server's filter.
//!
//! A scenario is rendered once. Its agent runs the edge's visual odometry on every frame beside the
//! simulated wheels and streams to a robot that uses both and the landmarks, feeding the server's
//! ceiling height back to the visual odometry. The recorded observations are then replayed to five
//! more robots with the other odometry dropped or the LEDs removed. Every robot starts from the true
//! start pose (set over REST), so each variant's error is its drift. Drift per metre is the final
//! position error over the distance travelled.

use asterism_edge::agent::{OdometryMode, SimAgent, calibrate_colours};
use asterism_edge::sim::scenario::Scenario;
use asterism_edge::vision::odometry::VoParams;
use asterism_proto::v1 as pb;
use asterism_server::store;
use indicatif::ProgressBar;
use serde::Serialize;

use super::runner::Xyt;
use crate::bench::fleet::register;
use crate::bench::server::BenchServer;
use crate::bench::stats::median_count;
use crate::link;

/// The odometry × landmarks variants, in report order; the first is the recording run.
pub const VARIANTS: [(OdometryMode, bool); 6] = [
    (OdometryMode::Both, true),
    (OdometryMode::Wheels, false),
    (OdometryMode::Visual, false),
    (OdometryMode::Both, false),
    (OdometryMode::Wheels, true),
    (OdometryMode::Visual, true),
];

/// One variant's result.
#[derive(Debug, Clone, Serialize)]
pub struct VoVariant {
    /// `wheels`, `visual` or `both`.
    pub odometry: OdometryMode,
    /// Whether the landmarks' LEDs were streamed (and fused by the filter).
    pub landmarks: bool,
    /// Position error at the end of the route, m.
    pub final_error_m: f64,
    /// Final error over the distance travelled, %.
    pub drift_pct: f64,
    /// RMS position error over the route, m.
    pub rms_error_m: f64,
    /// Largest position error over the route, m.
    pub max_error_m: f64,
    /// Heading error at the end, degrees.
    pub final_heading_error_deg: f64,
    /// Observations the server refused.
    pub refused: u64,
    /// The server's pose at every frame (for the plots).
    #[serde(skip)]
    pub trajectory: Vec<(f64, f64)>,
}

/// One scenario of the suite.
#[derive(Debug, Clone, Serialize)]
pub struct VoRunReport {
    /// Scenario name (`vo-lab`, `vo-corridor`).
    pub name: String,
    /// Frames streamed.
    pub frames: usize,
    /// Distance the robot travelled (truth), m.
    pub distance_m: f64,
    /// Visual-odometry steps that could not be measured.
    pub degraded_steps: usize,
    /// Median number of tracked points per step.
    pub median_tracked: usize,
    /// Median number of rigid-fit inliers per measured step.
    pub median_inliers: usize,
    /// The variants, in [`VARIANTS`] order.
    pub variants: Vec<VoVariant>,
    /// Truth at every frame (for the plots).
    #[serde(skip)]
    pub truth: Vec<(f64, f64)>,
    /// Landmark centres (for the plots).
    #[serde(skip)]
    pub landmarks: Vec<(f64, f64)>,
}

/// What the recording pass keeps of each frame.
struct Recorded {
    observation: pb::Observation,
    truth: Xyt,
}

/// Runs one scenario: records with the first variant, replays the others.
pub async fn run(
    name: &str,
    scenario: &Scenario,
    frames: Option<usize>,
    progress: &ProgressBar,
) -> anyhow::Result<VoRunReport> {
    let server = BenchServer::start().await?;
    let map = &scenario.map_document;
    let api = format!("http://{}/v1", server.http);
    let tokens = register(&api, &server.admin_key, map, VARIANTS.len()).await?;
    let start = scenario.robot.start;
    for i in 0..VARIANTS.len() {
        set_pose(&api, &server.admin_key, &format!("robot-{i}"), start).await?;
    }
    let params = VoParams {
        ceiling_height_m: scenario.ceiling.default_height_m - scenario.camera.mount.offset_m[2],
        ..VoParams::default()
    };
    let agent = SimAgent::with_palette(
        scenario,
        store::now_ns(),
        None,
        calibrate_colours(scenario)?,
    )?
    .with_odometry(OdometryMode::Both, params)?;
    let hello0 = agent.hello("robot-0", scenario);
    let session = link::open(server.grpc, &tokens[0], hello0.clone()).await?;
    let (recorded, stats, first) = record(agent, session, frames, progress).await?;
    let mut variants = vec![first];
    for (i, (mode, landmarks)) in VARIANTS.iter().enumerate().skip(1) {
        let mut session = link::open(
            server.grpc,
            &tokens[i],
            pb::Hello {
                robot_id: format!("robot-{i}"),
                ..hello0.clone()
            },
        )
        .await?;
        let mut poses = Vec::with_capacity(recorded.len());
        let mut refused = 0;
        for r in &recorded {
            let mut o = r.observation.clone();
            if !mode.wheels() {
                o.wheel_odometry = None;
            }
            if !mode.visual() {
                o.visual_odometry = None;
                o.visual_odometry_stats = None;
            }
            if !landmarks {
                o.leds.clear();
            }
            let (pose, bad) = exchange(&mut session, o).await?;
            refused += bad;
            poses.push(pose);
        }
        variants.push(variant(
            *mode,
            *landmarks,
            &recorded,
            &poses,
            refused,
            stats.distance_m,
        ));
    }
    server.stop().await?;
    Ok(VoRunReport {
        name: name.into(),
        frames: recorded.len(),
        distance_m: stats.distance_m,
        degraded_steps: stats.degraded,
        median_tracked: median_count(stats.tracked),
        median_inliers: median_count(stats.inliers),
        variants,
        truth: recorded.iter().map(|r| (r.truth.0, r.truth.1)).collect(),
        landmarks: landmark_centres(scenario),
    })
}

/// What the recording pass measured beside the observations.
struct RecordStats {
    distance_m: f64,
    degraded: usize,
    tracked: Vec<usize>,
    inliers: Vec<usize>,
}

/// Streams every frame of `agent` (the first variant), feeding the server's ceiling height back.
async fn record(
    mut agent: SimAgent,
    mut session: link::LinkSession,
    frames: Option<usize>,
    progress: &ProgressBar,
) -> anyhow::Result<(Vec<Recorded>, RecordStats, VoVariant)> {
    let mut recorded: Vec<Recorded> = Vec::new();
    let mut poses = Vec::new();
    let mut stats = RecordStats {
        distance_m: 0.0,
        degraded: 0,
        tracked: Vec::new(),
        inliers: Vec::new(),
    };
    let mut refused = 0;
    while let Some(frame) = agent.next_frame()? {
        if frames.is_some_and(|n| recorded.len() >= n) {
            break;
        }
        progress.inc(1);
        let t = &frame.step.truth;
        if let Some(prev) = recorded.last() {
            stats.distance_m += (t.x - prev.truth.0).hypot(t.y - prev.truth.1);
        }
        if let Some((_, s)) = agent.visual_odometry() {
            stats.degraded += usize::from(s.degraded);
            stats.tracked.push(s.tracked);
            if !s.degraded {
                stats.inliers.push(s.inliers);
            }
        }
        let (pose, bad) = exchange(&mut session, frame.observation.clone()).await?;
        refused += bad;
        if let Some(h) = pose
            .as_ref()
            .map(|p| p.ceiling_height_m)
            .filter(|h| *h > 0.0)
        {
            agent.set_ceiling_height(h, frame.step.time_s);
        }
        poses.push(pose);
        recorded.push(Recorded {
            observation: frame.observation,
            truth: (t.x, t.y, t.theta),
        });
    }
    let (mode, landmarks) = VARIANTS[0];
    let first = variant(
        mode,
        landmarks,
        &recorded,
        &poses,
        refused,
        stats.distance_m,
    );
    Ok((recorded, stats, first))
}

/// Sends one observation and returns the server's pose answer and the number refused (0 or 1).
async fn exchange(
    session: &mut link::LinkSession,
    o: pb::Observation,
) -> anyhow::Result<(Option<pb::PoseEstimate>, u64)> {
    session.observe(o).await?;
    let mut pose = None;
    let mut refused = 0;
    for m in session.answers().await? {
        match m.body {
            Some(pb::server_message::Body::Pose(p)) => pose = Some(p),
            Some(pb::server_message::Body::Error(e)) => {
                tracing::warn!(
                    seq = e.seq,
                    field = e.field,
                    message = e.message,
                    "observation refused"
                );
                refused += 1;
            }
            _ => {}
        }
    }
    Ok((pose, refused))
}

/// Errors of one variant's poses against the truth.
fn variant(
    odometry: OdometryMode,
    landmarks: bool,
    recorded: &[Recorded],
    poses: &[Option<pb::PoseEstimate>],
    refused: u64,
    distance_m: f64,
) -> VoVariant {
    let mut errors = Vec::with_capacity(poses.len());
    let mut trajectory = Vec::with_capacity(poses.len());
    let mut last_heading = 0.0;
    for (r, p) in recorded.iter().zip(poses) {
        let Some(p) = p else { continue };
        errors.push((p.x - r.truth.0).hypot(p.y - r.truth.1));
        trajectory.push((p.x, p.y));
        last_heading = asterism_model::wrap_angle(p.theta - r.truth.2);
    }
    let final_error_m = errors.last().copied().unwrap_or(f64::NAN);
    let n = errors.len().max(1) as f64;
    VoVariant {
        odometry,
        landmarks,
        final_error_m,
        drift_pct: 100.0 * final_error_m / distance_m.max(1e-9),
        rms_error_m: (errors.iter().map(|e| e * e).sum::<f64>() / n).sqrt(),
        max_error_m: errors.iter().copied().fold(0.0, f64::max),
        final_heading_error_deg: last_heading.to_degrees(),
        refused,
        trajectory,
    }
}

/// Sets robot `id`'s pose to `start` (x m, y m, θ rad) with 1 cm and 0.5° of uncertainty.
async fn set_pose(api: &str, key: &str, id: &str, start: [f64; 3]) -> anyhow::Result<()> {
    let body = serde_json::json!({
        "x": start[0], "y": start[1], "theta": start[2],
        "sigma_xy_m": 0.01, "sigma_theta_rad": 0.5f64.to_radians(),
    });
    let res = reqwest::Client::new()
        .post(format!("{api}/robots/{id}/pose"))
        .bearer_auth(key)
        .json(&body)
        .send()
        .await?;
    anyhow::ensure!(
        res.status().is_success(),
        "setting the pose of {id}: {}",
        res.text().await?
    );
    Ok(())
}

/// The centre of each landmark of `s`'s map (mean of its LEDs), for plots.
pub(super) fn landmark_centres(s: &Scenario) -> Vec<(f64, f64)> {
    s.map_document
        .landmarks
        .iter()
        .map(|l| {
            let n = l.leds.len().max(1) as f64;
            (
                l.leds.iter().map(|d| d.x).sum::<f64>() / n,
                l.leds.iter().map(|d| d.y).sum::<f64>() / n,
            )
        })
        .collect()
}

/// Frames a scenario will render (for the progress bar).
pub fn frame_count(s: &Scenario, frames: Option<usize>) -> u64 {
    let end = asterism_edge::sim::robot::RobotSim::path_time_estimate(&s.robot);
    let n = ((end * s.frame_rate_hz).floor() as u64).saturating_add(1);
    frames.map_or(n, |f| n.min(f as u64))
}

/// The Markdown table of the suite.
pub fn table(runs: &[VoRunReport]) -> String {
    let mut t = String::from(
        "| scenario | odometry | landmarks + filter | final error (cm) | drift (% of distance) | RMS (cm) | max (cm) | final heading (°) |\n|---|---|---|---:|---:|---:|---:|---:|\n",
    );
    for r in runs {
        for v in &r.variants {
            t.push_str(&format!(
                "| {} ({:.1} m) | {} | {} | {:.1} | {:.2} | {:.1} | {:.1} | {:+.2} |\n",
                r.name,
                r.distance_m,
                mode_name(v.odometry),
                if v.landmarks { "yes" } else { "no" },
                v.final_error_m * 100.0,
                v.drift_pct,
                v.rms_error_m * 100.0,
                v.max_error_m * 100.0,
                v.final_heading_error_deg,
            ));
        }
    }
    t
}

/// `wheels`, `visual` or `both`.
pub fn mode_name(m: OdometryMode) -> &'static str {
    match m {
        OdometryMode::Wheels => "wheels",
        OdometryMode::Visual => "visual",
        OdometryMode::Both => "both",
    }
}

/// The targets: visual odometry alone drifts less than 2 % of the distance; with landmarks
/// and the filter the error stays bounded (every variant's largest error under 15 cm).
pub fn targets(runs: &[VoRunReport]) -> Vec<super::target::Target> {
    let mut out = Vec::new();
    for r in runs {
        let find = |m: OdometryMode, l: bool| {
            r.variants
                .iter()
                .find(|v| v.odometry == m && v.landmarks == l)
        };
        if let Some(v) = find(OdometryMode::Visual, false) {
            out.push(super::target::Target {
                suite: "vo-corridor".into(),
                what: format!("{}: visual odometry alone, drift", r.name),
                target: "< 2 % of the distance".into(),
                measured: format!(
                    "{:.2} % ({:.1} cm over {:.1} m)",
                    v.drift_pct,
                    v.final_error_m * 100.0,
                    r.distance_m
                ),
                passed: v.drift_pct < 2.0,
            });
        }
        let worst = r
            .variants
            .iter()
            .filter(|v| v.landmarks)
            .map(|v| v.max_error_m)
            .fold(0.0, f64::max);
        out.push(super::target::Target {
            suite: "vo-corridor".into(),
            what: format!("{}: with landmarks and the filter, largest error", r.name),
            target: "bounded: < 15 cm".into(),
            measured: format!("{:.1} cm", worst * 100.0),
            passed: worst < 0.15,
        });
    }
    out
}

/// The paper's Figs. 6/9 (odometry alone) and 7/10 (with landmarks and the filter) for one scenario.
pub fn plot(dir: &std::path::Path, r: &VoRunReport) -> anyhow::Result<()> {
    use crate::bench::plots::{Series, SeriesStyle, trajectory_svg};
    for landmarks in [false, true] {
        let mut series = vec![Series {
            name: "truth".into(),
            points: r.truth.clone(),
            style: SeriesStyle::Line,
        }];
        for v in r.variants.iter().filter(|v| v.landmarks == landmarks) {
            series.push(Series {
                name: mode_name(v.odometry).into(),
                points: v.trajectory.clone(),
                style: SeriesStyle::Line,
            });
        }
        let (suffix, what) = if landmarks {
            ("filter", "with landmarks and the filter")
        } else {
            ("alone", "odometry alone")
        };
        let path = dir.join(format!("vo-corridor-{}-{suffix}.svg", r.name));
        trajectory_svg(&path, &format!("{}: {what}", r.name), &series, &r.landmarks)?;
    }
    Ok(())
}
