//! `asterism-edge run --config edge.toml`: a robot from its configuration —
//! frames from the configured camera, bearings through its calibration and
//! mounting, odometry from the configured source, streamed to the server.
//! The camera is a recording (a folder of frames) or a Video4Linux device;
//! odometry a recorded CSV, live UDP datagrams from the robot's software or
//! its ROS 2 `nav_msgs/Odometry`;
//! with a `[trigger]` each frame fires the IR trigger controller first.

use std::path::{Path, PathBuf};
use std::time::Duration;

use asterism_proto::v1 as pb;

use super::camera::{camera, unix_now_s};
use crate::agent::{HelloBuilder, LiveOdometry, Next, OdometrySource, RobotAgent, read_odometry};
use crate::camera::PixelFormat;
use crate::config::{EdgeConfig, TriggerConfig};
use crate::link::{EdgeLink, LinkConfig};
use crate::pose_out::PoseStatus;
use crate::trigger::serial::Port;
use crate::trigger::serial::SerialConfig;
use crate::trigger::{SerialTrigger, Trigger, TriggerRequest};
use crate::vision::CameraModel;
use asterism_model::CameraMount;

/// `asterism-edge run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// The edge configuration (TOML; see the crate docs of `config`).
    #[arg(long)]
    pub config: PathBuf,
}

/// Runs the robot of `args.config` and reports what it sent.
pub async fn run(args: RunArgs) -> anyhow::Result<()> {
    let summary = run_robot(&args.config).await?;
    eprintln!(
        "{} observations sent, {} acknowledged",
        summary.sent, summary.acked
    );
    Ok(())
}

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

/// Builds the agent from the configuration (binding the live odometry
/// socket when configured); returns it with its mounting and wheel odometry source.
pub async fn agent(
    config: &EdgeConfig,
) -> anyhow::Result<(RobotAgent, CameraMount, Option<OdometrySource>)> {
    let c = &config.camera;
    let format = if c.format == "gray" {
        PixelFormat::Gray8
    } else {
        PixelFormat::Rgb8
    };
    let camera = camera(config, format)?;
    let model = CameraModel::from_yaml_file(&c.calibration)
        .map_err(|e| anyhow::anyhow!("calibration {}: {e}", c.calibration.display()))?;
    let m = &config.mounting;
    let mounting = m.camera_mount();
    let palette = super::load_palette(config.detector.palette.as_deref())?;
    let o = &config.odometry;
    let odometry = match (o.mode.wheels(), &o.csv, o.udp) {
        (false, _, _) => None,
        (true, Some(csv), _) => Some(OdometrySource::Recorded(read_odometry(csv)?)),
        (true, None, Some(addr)) => Some(OdometrySource::Live(LiveOdometry::bind(addr).await?)),
        (true, None, None) => match (&o.ros2, config.pose_out.ros2_enabled()) {
            (Some(topic), Some(ros2)) => Some(OdometrySource::Live(
                crate::pose_out::ros2::odometry(ros2, &config.server.robot_id, topic)?,
            )),
            _ => anyhow::bail!("odometry needs `csv`, `udp` or `ros2`"),
        },
    };
    let visual = o.mode.visual().then_some(config.visual_odometry);
    let source = odometry.clone();
    let mut agent = RobotAgent::new(camera, format, model, mounting, palette, odometry, visual)?;
    if let Some(p) = &config.places {
        let vocab = super::places::load_vocabulary(&p.vocabulary)?;
        agent = agent.with_words(vocab, p.every_frames)?;
    }
    if let Some(i) = &config.imu {
        let imu = match (&i.udp, &i.ros2, config.pose_out.ros2_enabled()) {
            (Some(addr), _, _) => crate::agent::imu::LiveImu::bind(*addr, i.max_age_s).await?,
            (None, Some(topic), Some(ros2)) => {
                crate::pose_out::ros2::imu(ros2, &config.server.robot_id, topic, i.max_age_s)?
            }
            _ => anyhow::bail!("imu needs `udp`, or `ros2` with a [pose_out.ros2] section"),
        };
        agent = agent.with_imu(imu);
    }
    Ok((agent, mounting, source))
}

/// Fires the trigger for the next frame; the middle of its exposure
/// (UNIX-epoch s), or `None` when the exchange failed (logged; the frame is
/// then taken unlit, with the camera's own time stamp).
async fn fire<P: Port>(
    trigger: &mut SerialTrigger<P>,
    config: &TriggerConfig,
    at: f64,
) -> Option<f64> {
    let request = TriggerRequest {
        robot_code: config.robot_code,
        exposure_s: config.exposure_s,
        at,
    };
    match trigger.fire(request).await {
        Ok(outcome) => {
            tracing::debug!(
                answers = outcome.answers.len(),
                lit = outcome.lit,
                "trigger fired"
            );
            Some(outcome.shutter_time_s + 0.5 * config.exposure_s)
        }
        Err(e) => {
            tracing::warn!(error = %e, "trigger failed; frame taken unlit");
            None
        }
    }
}

/// Gives the visual odometry the ceiling height of the landmarks the server last identified (at
/// the capture time of that answer's observation; `t_s` when it has none).
fn feed_ceiling_height(agent: &mut RobotAgent, link: &EdgeLink, t_s: f64) {
    let latest = link.poses.borrow();
    if let Some(p) = latest.as_ref().filter(|p| p.ceiling_height_m > 0.0) {
        let stamp = p
            .stamp
            .as_ref()
            .and_then(asterism_proto::ns_from_timestamp)
            .map_or(t_s, asterism_model::time::ns_to_s);
        agent.set_ceiling_height(p.ceiling_height_m, stamp);
    }
}

/// The hello of a robot with this mounting, these declared bearing errors and motion limits, in
/// a new session.
fn hello(
    robot_id: &str,
    mounting: &CameraMount,
    errors: pb::BearingErrors,
    limits: pb::MotionLimits,
    ir_reach: Option<pb::IrReach>,
) -> pb::Hello {
    HelloBuilder::new(robot_id, asterism_proto::mounting_message(mounting))
        .bearing_errors(errors)
        .motion_limits(limits)
        .ir_reach(ir_reach)
        .build()
}

/// Runs the configured robot until its camera ends (a recording) or the
/// process is stopped, then waits up to 10 s for the server to acknowledge
/// everything. With a `[trigger]`, each frame is triggered first and stamped
/// with the middle of the exposure the controller reports.
pub async fn run_robot(config_path: &Path) -> anyhow::Result<RunSummary> {
    run_robot_until(config_path, tokio::sync::watch::channel(false).1).await
}

/// [`run_robot`], but the drive also ends (between two frames) once `stop` turns true.
pub async fn run_robot_until(
    config_path: &Path,
    stop: tokio::sync::watch::Receiver<bool>,
) -> anyhow::Result<RunSummary> {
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
    let (mut agent, m, source) = agent(&config).await?;
    let mut trigger = config.trigger.as_ref().map(|t| {
        let serial = SerialConfig {
            exchange_timeout: Duration::from_millis(t.timeout_ms),
        };
        (SerialTrigger::open(&t.device, t.baud, serial), t.clone())
    });
    let hello = hello(
        &config.server.robot_id,
        &m,
        config.mounting.bearing_errors(),
        config.motion.message(),
        config.trigger.as_ref().and_then(TriggerConfig::ir_reach),
    );
    let mut link_config = LinkConfig::with_servers(config.server.addresses(), token, hello);
    link_config.tls = crate::link::LinkTls::from_config(&config.server)
        .map_err(|e| anyhow::anyhow!("config {}: {e}", config_path.display()))?;
    // A live camera stamps frames with the host clock, so the hello carries it; a recording's
    // stamps are its own.
    link_config.stamp_hello = config.camera.source == "v4l";
    (
        link_config.keepalive_interval,
        link_config.keepalive_timeout,
    ) = config.server.keepalive();
    let link = EdgeLink::spawn(link_config);
    let (pose_out, mut feed) = crate::pose_out::start(
        &config.pose_out,
        &config.server.robot_id,
        config.odometry.mode,
        source.as_ref(),
        &link,
    )
    .await?;
    let mut summary = RunSummary::default();
    // A recording is paced by its time stamps (each frame sent when its time has come since the
    // first, so the time spent on frames does not add up; a gap is waited for at most 1 s); a
    // live camera paces itself.
    let pace = config.realtime && config.camera.source == "images";
    let mut previous: Option<f64> = None;
    let mut due = tokio::time::Instant::now();
    while !*stop.borrow() {
        let exposure_mid = match &mut trigger {
            Some((t, c)) => fire(t, c, unix_now_s()).await,
            None => None,
        };
        // A dropped frame (no odometry for it) is paced too: a recording keeps its time.
        let (obs, t) = match agent.next_observation(exposure_mid)? {
            Next::Observation(obs, t) => (Some(*obs), t),
            Next::Dropped(t) => (None, t),
            Next::End => break,
        };
        if pace && let Some(p) = previous {
            due += Duration::from_secs_f64((t - p).clamp(0.0, 1.0));
            tokio::time::sleep_until(due).await;
        } else {
            due = tokio::time::Instant::now();
        }
        previous = Some(t);
        let Some(obs) = obs else { continue };
        feed_ceiling_height(&mut agent, &link, t);
        feed.frame(&obs, &pose_out).await;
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
    let robot_side = pose_out.latest().borrow().as_ref().map(|p| p.status);
    tracing::info!(
        sent = summary.sent,
        acked = summary.acked,
        robot_side = robot_side.map_or("none", PoseStatus::as_str),
        "recording streamed"
    );
    link.close(Duration::from_secs(1)).await;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trigger::emulator::{EmulatedAnswer, EmulatorConfig, spawn_emulator};

    fn trigger_config() -> TriggerConfig {
        TriggerConfig {
            device: "duplex".into(),
            baud: 115_200,
            robot_code: 7,
            exposure_s: 0.004,
            timeout_ms: 50,
            ir_range_m: None,
            ir_cone_half_angle_deg: None,
        }
    }

    #[tokio::test]
    async fn a_fired_frame_is_stamped_with_the_middle_of_its_exposure() {
        let (host, controller) = tokio::io::duplex(1024);
        let answer = EmulatedAnswer {
            landmark_code: 3,
            flash_start_us: 100,
            flash_end_us: 6100,
        };
        let _emulator = spawn_emulator(controller, EmulatorConfig::answering(vec![answer], 600));
        let serial = SerialConfig {
            exchange_timeout: Duration::from_millis(500),
        };
        let mut trigger = SerialTrigger::new("duplex", host, serial);
        let mid = fire(&mut trigger, &trigger_config(), 1000.0)
            .await
            .expect("fired");
        // Shutter 600 µs after the request, plus half of the 4 ms exposure.
        assert!((mid - (1000.0 + 600e-6 + 0.002)).abs() < 1e-6, "{mid}");
    }

    #[tokio::test]
    async fn a_silent_controller_gives_an_unstamped_frame() {
        let (host, _controller) = tokio::io::duplex(1024);
        let serial = SerialConfig {
            exchange_timeout: Duration::from_millis(20),
        };
        let mut trigger = SerialTrigger::new("duplex", host, serial);
        assert_eq!(fire(&mut trigger, &trigger_config(), 1000.0).await, None);
    }
}
