//! `asterism-edge sim`: one simulated robot against a server — the scenario
//! is rendered frame by frame, the vision pipeline turns frames into
//! bearings, and the edge link streams them. The served pose is compared
//! with the simulator's truth in the log.

use std::time::Duration;

use asterism_proto::v1 as pb;

use crate::agent::SimAgent;
use crate::link::{EdgeLink, LinkConfig};
use crate::sim::scenario::Scenario;

/// How to run a simulated robot.
#[derive(Debug, Clone)]
pub struct SimOptions {
    /// Server gRPC address (`http://127.0.0.1:50051`).
    pub server: String,
    /// The robot's id as registered.
    pub robot_id: String,
    /// The robot's token.
    pub token: String,
    /// Pace frames at the scenario's frame rate (otherwise as fast as the
    /// server answers).
    pub realtime: bool,
    /// Stop after this many frames (default: the whole scenario).
    pub frames: Option<u64>,
    /// Log a comparison with the truth every this many frames.
    pub report_every: u64,
}

/// The hello of a simulated robot.
pub fn hello(robot_id: &str, agent: &SimAgent, scenario: &Scenario) -> pb::Hello {
    let m = agent.mounting();
    let c = &scenario.camera;
    pb::Hello {
        robot_id: robot_id.to_owned(),
        software_version: env!("CARGO_PKG_VERSION").to_owned(),
        camera: Some(pb::CameraSummary {
            width_px: c.width,
            height_px: c.height,
            distortion_model: format!("{:?}", c.model).to_lowercase(),
            fx_px: c.fx,
            fy_px: c.fy,
            frame_rate_hz: scenario.frame_rate_hz,
        }),
        mounting: Some(asterism_proto::mounting_message(m)),
        session: rand::random::<u64>() | 1,
    }
}

/// Runs the robot until the scenario ends (or `frames`), then waits up to
/// 10 s for the server to acknowledge everything.
pub async fn run(scenario: &Scenario, opts: &SimOptions, start_unix_ns: i64) -> anyhow::Result<()> {
    let mut agent = SimAgent::new(scenario, start_unix_ns)?;
    let config = LinkConfig::new(
        &opts.server,
        &opts.token,
        hello(&opts.robot_id, &agent, scenario),
    );
    let link = EdgeLink::spawn(config);
    let period = Duration::from_secs_f64(1.0 / scenario.frame_rate_hz);
    let mut tick = tokio::time::interval(period);
    let mut sent = 0u64;
    while opts.frames.is_none_or(|n| sent < n) {
        if opts.realtime {
            tick.tick().await;
        }
        let Some(frame) = agent.next_frame()? else {
            break;
        };
        link.send(frame.observation).await?;
        sent += 1;
        if !opts.realtime {
            // Keep at most a few frames in flight when not paced.
            link.wait_acked(sent.saturating_sub(4), Duration::from_secs(5))
                .await;
        }
        if sent.is_multiple_of(opts.report_every.max(1)) {
            report(&link, &frame.step.truth, sent);
        }
    }
    link.wait_acked(sent, Duration::from_secs(10)).await;
    tracing::info!(frames = sent, status = ?*link.status.borrow(), "simulation done");
    link.close(Duration::from_secs(1)).await;
    Ok(())
}

fn report(link: &EdgeLink, truth: &asterism_model::Pose2, frame: u64) {
    let Some(p) = link.poses.borrow().clone() else {
        tracing::info!(frame, "no pose from the server yet");
        return;
    };
    let error_m = (p.x - truth.x).hypot(p.y - truth.y);
    let status = pb::TrackingStatus::try_from(p.status)
        .map(|s| s.as_str_name())
        .unwrap_or("?");
    tracing::info!(
        frame,
        x = p.x,
        y = p.y,
        theta = p.theta,
        error_m,
        status,
        "served pose"
    );
}
