//! `asterism-edge sim`: one simulated robot against a server — the scenario
//! is rendered frame by frame, the vision pipeline turns frames into
//! bearings, and the edge link streams them. The served pose is compared
//! with the simulator's truth in the log.
//!
//! The server needs the scenario's map and the robot. `--print-map` prints
//! the map document (the body of `POST /v1/maps`) and exits. With an API key
//! (`--api-key` or `ASTERISM_API_KEY`) `sim` prepares the server over REST
//! first ([`prepare`]): it creates the map when the server does not have it
//! and refuses to run when the server's map has other landmarks; without a
//! `--token` it registers the robot on that map (an admin key) and prints its
//! token, which the server shows only this once; with one it checks that the
//! robot is on that map.
//!
//! The robot-side pose (`pose_out`, docs/robot.md) runs on the simulated wheel odometry: over
//! ROS 2 by default (`/<robot id>/asterism/pose` and `/tf` on `ROS_DOMAIN_ID`, else domain 0;
//! `--no-ros2` turns it off), and as UDP JSON with `--pose-udp`.

use std::time::Duration;

use anyhow::Context;
use asterism_model::map::{Led, MapDocument};
use asterism_proto::v1 as pb;
use reqwest::StatusCode;

use super::api::Api;
use super::run::RunSummary;
use crate::agent::OdometryMode;
use crate::agent::SimAgent;
use crate::link::{EdgeLink, LinkConfig};
use crate::pose_out::PoseOutConfig;
use crate::pose_out::ros2::Ros2Config;
use crate::sim::scenario::Scenario;

/// LED positions of the scenario's and the server's map closer than this are the same, m.
pub const SAME_POSITION_M: f64 = 1e-6;

/// `asterism-edge sim`.
#[derive(Debug, clap::Args)]
pub struct SimArgs {
    /// Scenario file, or a built-in name: abcba, static-lab, similar-lamp, vo-lab, vo-corridor,
    /// places.
    #[arg(long)]
    pub scenario: String,
    /// Print the scenario's map document (JSON, the body of `POST /v1/maps`) and exit.
    #[arg(long)]
    pub print_map: bool,
    /// Server gRPC address.
    #[arg(long, default_value = "http://127.0.0.1:50051")]
    pub server: String,
    /// Robot id as registered.
    #[arg(long, required_unless_present = "print_map")]
    pub robot_id: Option<String>,
    /// Robot token (or ASTERISM_ROBOT_TOKEN). Without one, --api-key registers the robot.
    #[arg(long, env = "ASTERISM_ROBOT_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// REST base URL, for --api-key.
    #[arg(long, default_value = "http://127.0.0.1:8080/v1")]
    pub api: String,
    /// API key (or ASTERISM_API_KEY): first create the scenario's map on the server or check
    /// it, and register the robot when there is no token (admin key).
    #[arg(long, env = "ASTERISM_API_KEY", hide_env_values = true)]
    pub api_key: Option<String>,
    /// Run as fast as the server answers instead of in real time.
    #[arg(long)]
    pub fast: bool,
    /// Stop after this many frames.
    #[arg(long)]
    pub frames: Option<u64>,
    /// Send each robot-side pose as one JSON datagram to this address (docs/robot.md).
    #[arg(long)]
    pub pose_udp: Option<std::net::SocketAddr>,
    /// Do not publish the robot-side pose over ROS 2 (published by default on ROS_DOMAIN_ID,
    /// else domain 0, in the namespace of the robot id made a ROS name).
    #[arg(long)]
    pub no_ros2: bool,
}

/// Prints the scenario's map (`--print-map`), or drives the simulated robot.
pub async fn run(args: SimArgs) -> anyhow::Result<()> {
    let scenario = super::load_scenario(&args.scenario)?;
    if args.print_map {
        println!("{}", map_json(&scenario)?);
        return Ok(());
    }
    let opts = SimulateOptions {
        server: args.server,
        robot_id: args.robot_id.context("sim needs --robot-id")?,
        token: args.token,
        api: args.api_key.map(|key| Api { url: args.api, key }),
        realtime: !args.fast,
        frames: args.frames,
        report_every: 30,
        pose_out: PoseOutConfig {
            udp: args.pose_udp,
            ros2: (!args.no_ros2 && crate::pose_out::ros2::BUILT).then(Ros2Config::default),
            ..PoseOutConfig::default()
        },
    };
    opts.pose_out.validate().map_err(|e| {
        anyhow::anyhow!("{e} (--pose-udp sets pose_out.udp, --no-ros2 turns pose_out.ros2 off)")
    })?;
    let start = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH)?;
    simulate(&scenario, &opts, i64::try_from(start.as_nanos())?).await?;
    Ok(())
}

/// The scenario's map document as the server takes it (`POST /v1/maps`): pretty JSON.
pub fn map_json(scenario: &Scenario) -> anyhow::Result<String> {
    Ok(serde_json::to_string_pretty(&scenario.map_document)?)
}

/// How to run a simulated robot.
#[derive(Debug, Clone)]
pub struct SimulateOptions {
    /// Server gRPC address (`http://127.0.0.1:50051`).
    pub server: String,
    /// The robot's id as registered.
    pub robot_id: String,
    /// The robot's token; `None` registers the robot through `api`.
    pub token: Option<String>,
    /// The server's REST API: prepare the map and the robot first ([`prepare`]).
    pub api: Option<Api>,
    /// Pace frames at the scenario's frame rate (otherwise as fast as the
    /// server answers).
    pub realtime: bool,
    /// Stop after this many frames (default: the whole scenario).
    pub frames: Option<u64>,
    /// Log a comparison with the truth every this many frames.
    pub report_every: u64,
    /// The robot-side pose's sinks (`PoseOutConfig::default()`: none).
    pub pose_out: PoseOutConfig,
}

/// Runs the robot until the scenario ends (or `frames`), then waits up to
/// 10 s for the server to acknowledge everything. With `api`, the server is
/// prepared first ([`prepare`]).
pub async fn simulate(
    scenario: &Scenario,
    opts: &SimulateOptions,
    start_unix_ns: i64,
) -> anyhow::Result<RunSummary> {
    let token = match (&opts.api, &opts.token) {
        (Some(api), token) => prepare(api, scenario, &opts.robot_id, token.as_deref()).await?,
        (None, Some(token)) => token.clone(),
        (None, None) => anyhow::bail!(
            "sim needs the robot's --token (or ASTERISM_ROBOT_TOKEN), or an --api-key to register it"
        ),
    };
    let mut agent = SimAgent::new(scenario, start_unix_ns)?;
    let config = LinkConfig::new(&opts.server, &token, agent.hello(&opts.robot_id, scenario));
    let link = EdgeLink::spawn(config);
    // The simulated robot streams wheel odometry: each observation's feeds the robot-side pose.
    let (pose_out, mut feed) = crate::pose_out::start(
        &opts.pose_out,
        &opts.robot_id,
        OdometryMode::Wheels,
        None,
        &link,
    )
    .await?;
    let period = Duration::from_secs_f64(1.0 / scenario.frame_rate_hz);
    let mut tick = tokio::time::interval(period);
    let mut summary = RunSummary::default();
    while opts.frames.is_none_or(|n| summary.sent < n) {
        if opts.realtime {
            tick.tick().await;
        }
        let Some(frame) = agent.next_frame()? else {
            break;
        };
        feed.frame(&frame.observation, &pose_out).await;
        link.send(frame.observation).await?;
        summary.sent += 1;
        if !opts.realtime {
            // Keep at most a few frames in flight when not paced.
            link.wait_acked(summary.sent.saturating_sub(4), Duration::from_secs(5))
                .await;
        }
        if summary.sent.is_multiple_of(opts.report_every.max(1)) {
            report(&link, &frame.step.truth, summary.sent);
        }
    }
    link.wait_acked(summary.sent, Duration::from_secs(10)).await;
    tracing::info!(frames = summary.sent, status = ?*link.status.borrow(), "simulation done");
    summary.acked = link.status.borrow().acked;
    summary.last_pose = link.poses.borrow().clone();
    link.close(Duration::from_secs(1)).await;
    Ok(summary)
}

/// Prepares the server over REST for the simulated robot `robot_id`: the
/// scenario's map is created when the server does not have it and must have
/// the same landmarks when it does ([`ensure_map`]); without a `token` the
/// robot is registered on the map ([`register_robot`]), with one it must be
/// on it ([`check_robot`]). Returns the robot's token.
pub async fn prepare(
    api: &Api,
    scenario: &Scenario,
    robot_id: &str,
    token: Option<&str>,
) -> anyhow::Result<String> {
    let map = &scenario.map_document;
    match ensure_map(api, map).await? {
        MapOnServer::Created => {
            tracing::info!(map = %map.id, landmarks = map.landmarks.len(), "map created on the server");
        }
        MapOnServer::Same => tracing::info!(map = %map.id, "the server has the scenario's map"),
    }
    match token {
        Some(token) => {
            check_robot(api, robot_id, &map.id).await?;
            Ok(token.to_owned())
        }
        None => register_robot(api, robot_id, &map.id).await,
    }
}

/// What [`ensure_map`] found on the server.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MapOnServer {
    /// The server had no such map; it has been created.
    Created,
    /// The server's map has the same landmarks.
    Same,
}

/// Makes sure the server has `map`: `GET /maps/{id}`; when it is missing, `POST /maps`; when it
/// exists, its landmarks must be those of `map` (else an error that lists the differences).
pub async fn ensure_map(api: &Api, map: &MapDocument) -> anyhow::Result<MapOnServer> {
    let path = format!("/maps/{}", map.id);
    let (status, text) = api.get(&path).await?;
    if status == StatusCode::NOT_FOUND {
        let (status, answer) = api.post("/maps", &serde_json::to_value(map)?).await?;
        let hint = if status == StatusCode::NOT_FOUND {
            " (is --api the REST base URL, such as http://127.0.0.1:8080/v1?)"
        } else {
            ""
        };
        anyhow::ensure!(
            status.is_success(),
            "POST {}: {status}: {answer}{hint}",
            api.endpoint("/maps")
        );
        return Ok(MapOnServer::Created);
    }
    anyhow::ensure!(
        status.is_success(),
        "GET {}: {status}: {text}",
        api.endpoint(&path)
    );
    let server: MapDocument = serde_json::from_str(&text)
        .with_context(|| format!("GET {}: not a map document", api.endpoint(&path)))?;
    let differences = landmark_differences(map, &server);
    anyhow::ensure!(
        differences.is_empty(),
        "the server's map `{}` is not the scenario's: {}; replace it (PUT {path} with the \
         output of `asterism-edge sim --scenario … --print-map`) or delete it",
        map.id,
        differences.join("; ")
    );
    Ok(MapOnServer::Same)
}

/// How the landmarks of the `server`'s map differ from the `scenario`'s, one phrase per
/// landmark; empty when they are the same (LED positions within [`SAME_POSITION_M`]).
pub fn landmark_differences(scenario: &MapDocument, server: &MapDocument) -> Vec<String> {
    let mut out = Vec::new();
    for lm in &scenario.landmarks {
        match server.landmarks.iter().find(|s| s.id == lm.id) {
            None => out.push(format!("landmark `{}` is missing", lm.id)),
            Some(s) => out.extend(
                led_difference(&lm.leds, &s.leds).map(|d| format!("landmark `{}` {d}", lm.id)),
            ),
        }
    }
    for s in &server.landmarks {
        if !scenario.landmarks.iter().any(|lm| lm.id == s.id) {
            out.push(format!("landmark `{}` is not in the scenario", s.id));
        }
    }
    out
}

/// How the server's LEDs of one landmark differ from the scenario's, if they do.
fn led_difference(scenario: &[Led], server: &[Led]) -> Option<String> {
    if scenario.len() != server.len() {
        return Some(format!(
            "has {} LEDs instead of {}",
            server.len(),
            scenario.len()
        ));
    }
    if scenario
        .iter()
        .zip(server)
        .any(|(a, b)| a.colour != b.colour)
    {
        return Some("has other LED colours".into());
    }
    let moved = scenario
        .iter()
        .zip(server)
        .map(|(a, b)| ((a.x - b.x).powi(2) + (a.y - b.y).powi(2) + (a.z - b.z).powi(2)).sqrt())
        .fold(0.0, f64::max);
    (moved > SAME_POSITION_M).then(|| format!("has an LED {moved:.3} m from the scenario's"))
}

/// Checks that robot `robot_id` is registered on map `map_id` (`GET /robots/{id}`).
pub async fn check_robot(api: &Api, robot_id: &str, map_id: &str) -> anyhow::Result<()> {
    let path = format!("/robots/{robot_id}");
    let (status, text) = api.get(&path).await?;
    anyhow::ensure!(
        status != StatusCode::NOT_FOUND,
        "robot `{robot_id}` is not registered; leave out --token to register it"
    );
    anyhow::ensure!(
        status.is_success(),
        "GET {}: {status}: {text}",
        api.endpoint(&path)
    );
    let robot: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("GET {}: not a robot", api.endpoint(&path)))?;
    let on = robot["map_id"].as_str().unwrap_or_default();
    anyhow::ensure!(
        on == map_id,
        "robot `{robot_id}` is registered on map `{on}`, not on the scenario's map `{map_id}`"
    );
    Ok(())
}

/// Registers robot `robot_id` on map `map_id` (`POST /robots`) and returns its token, which it
/// also prints: the server shows it only this once.
pub async fn register_robot(api: &Api, robot_id: &str, map_id: &str) -> anyhow::Result<String> {
    let body = serde_json::json!({
        "id": robot_id,
        "name": format!("Simulated robot {robot_id}"),
        "map_id": map_id,
    });
    let (status, answer) = api.post("/robots", &body).await?;
    anyhow::ensure!(
        status != StatusCode::CONFLICT,
        "robot `{robot_id}` is registered already: pass its --token (or ASTERISM_ROBOT_TOKEN)"
    );
    anyhow::ensure!(
        status.is_success(),
        "POST {}: {status}: {answer}",
        api.endpoint("/robots")
    );
    let token = answer["token"]
        .as_str()
        .with_context(|| format!("POST {}: the answer has no token", api.endpoint("/robots")))?;
    eprintln!(
        "robot `{robot_id}` registered on map `{map_id}`; its token (shown only this once): {token}"
    );
    Ok(token.to_owned())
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

#[cfg(test)]
mod tests;
