//! `asterism-edge run --config edge.toml`: a robot from its configuration —
//! frames from the configured camera, bearings through its calibration and
//! mounting, odometry from the configured source, streamed to the server.
//! The camera source is a folder of frames (a recording); live sources plug
//! in behind the same `Camera` trait.

use std::path::Path;
use std::time::Duration;

use asterism_proto::v1 as pb;
use nalgebra::Vector3;

use crate::agent::{ReplayAgent, read_odometry};
use crate::camera::{ImageSequence, PixelFormat};
use crate::config::EdgeConfig;
use crate::link::{EdgeLink, LinkConfig};
use crate::vision::{CameraModel, Mounting};

/// What a run did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunSummary {
    /// Observations sent.
    pub sent: u64,
    /// Highest sequence number the server acknowledged.
    pub acked: u64,
    /// The last pose the server sent.
    pub last_pose: Option<pb::PoseEstimate>,
}

/// Builds the agent from the configuration.
pub fn agent(config: &EdgeConfig) -> anyhow::Result<(ReplayAgent, Mounting)> {
    let c = &config.camera;
    let format = if c.format == "gray" {
        PixelFormat::Gray8
    } else {
        PixelFormat::Rgb8
    };
    let camera = ImageSequence::open(&c.images, format, 0.0, c.rate_hz)?;
    let model = CameraModel::from_yaml_file(&c.calibration)
        .map_err(|e| anyhow::anyhow!("calibration {}: {e}", c.calibration.display()))?;
    let m = &config.mounting;
    let mounting = Mounting {
        offset_m: Vector3::from(m.offset_m),
        roll: m.roll_deg.to_radians(),
        pitch: m.pitch_deg.to_radians(),
        yaw: m.yaw_deg.to_radians(),
    };
    let palette = super::load_palette(config.detector.palette.as_deref())?;
    let odometry = read_odometry(&config.odometry.csv)?;
    Ok((
        ReplayAgent::new(camera, format, model, mounting, palette, odometry)?,
        mounting,
    ))
}

/// Runs the configured robot until its frames end, then waits up to 10 s
/// for the server to acknowledge everything.
pub async fn run(config_path: &Path) -> anyhow::Result<RunSummary> {
    let config = EdgeConfig::load(config_path)?;
    let token = match &config.server.token {
        Some(t) => t.clone(),
        None => std::env::var("ASTERISM_ROBOT_TOKEN").map_err(|_| {
            anyhow::anyhow!(
                "config {}: server.token is not set and neither is ASTERISM_ROBOT_TOKEN",
                config_path.display()
            )
        })?,
    };
    let (mut agent, m) = agent(&config)?;
    let hello = pb::Hello {
        robot_id: config.server.robot_id.clone(),
        software_version: env!("CARGO_PKG_VERSION").into(),
        camera: None,
        mounting: Some(super::mounting_message(&m)),
        session: rand::random::<u64>() | 1,
    };
    let link = EdgeLink::spawn(LinkConfig::new(&config.server.url, token, hello));
    let mut summary = RunSummary::default();
    let mut previous: Option<f64> = None;
    while let Some((obs, t)) = agent.next_observation()? {
        if config.realtime
            && let Some(p) = previous
        {
            tokio::time::sleep(Duration::from_secs_f64((t - p).clamp(0.0, 1.0))).await;
        }
        previous = Some(t);
        link.send(obs).await?;
        summary.sent += 1;
        if !config.realtime {
            // Keep at most a few frames in flight when not paced.
            link.wait_acked(summary.sent.saturating_sub(4), Duration::from_secs(5))
                .await;
        }
    }
    link.wait_acked(summary.sent, Duration::from_secs(10)).await;
    summary.acked = link.status.borrow().acked;
    summary.last_pose = link.poses.borrow().clone();
    tracing::info!(
        sent = summary.sent,
        acked = summary.acked,
        "recording streamed"
    );
    link.close(Duration::from_secs(1)).await;
    Ok(summary)
}
