//! The demo: a server on a fresh embedded SQLite file, a demo map created and
//! robots registered over REST, and simulated robots streaming over gRPC in
//! real time. It prints the admin key, where to point curl, and every few
//! seconds how far each served pose is from the simulated truth.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, bail};
use asterism_proto::v1 as pb;
use asterism_server::config::Config;
use asterism_server::{Application, store};
use nalgebra::{Vector2, Vector3};
use tokio::sync::{Mutex, watch};

use crate::link;
use crate::synth::{SynthParams, SynthRobot, demo_map};

/// Demo settings.
#[derive(Debug, Clone)]
pub struct DemoOptions {
    /// Number of simulated robots.
    pub robots: usize,
    /// REST address.
    pub http_addr: SocketAddr,
    /// gRPC address.
    pub grpc_addr: SocketAddr,
    /// Database file; deleted and created afresh at start.
    pub db: PathBuf,
    /// Seconds between progress reports.
    pub report_every_s: u64,
}

/// Latest truth and served pose of one simulated robot.
#[derive(Debug, Clone, Default)]
struct Track {
    truth: Vector3<f64>,
    served: Option<pb::PoseEstimate>,
}

/// Runs the demo until `shutdown` completes.
pub async fn run(
    opts: DemoOptions,
    shutdown: impl std::future::Future<Output = ()> + Send,
) -> anyhow::Result<()> {
    for suffix in ["", "-wal", "-shm"] {
        let _ = std::fs::remove_file(format!("{}{suffix}", opts.db.display()));
    }
    let config = Config {
        http_addr: opts.http_addr,
        grpc_addr: opts.grpc_addr,
        db: opts.db.clone(),
        ..Config::default()
    };
    let app = Application::build(config).await?;
    let key = app
        .created_admin_key
        .clone()
        .context("a fresh database creates an admin key")?;
    let (http, grpc) = (app.http_addr(), app.grpc_addr());
    let (stop_tx, mut stop_rx) = watch::channel(false);
    let server = tokio::spawn(app.run_until(async move {
        let _ = stop_rx.wait_for(|s| *s).await;
    }));
    let map = demo_map("demo-hall", 4, 3, 2.0);
    let client = reqwest::Client::new();
    let base = format!("http://{http}/v1");
    post(
        &client,
        &format!("{base}/maps"),
        key.expose(),
        &serde_json::to_value(&map)?,
    )
    .await?;
    let tracks: Arc<Mutex<Vec<Track>>> = Arc::new(Mutex::new(vec![Track::default(); opts.robots]));
    let mut robots = Vec::new();
    for i in 0..opts.robots {
        let id = format!("robot-{i}");
        let body =
            serde_json::json!({ "id": id, "name": format!("Demo robot {i}"), "map_id": map.id });
        let answer = post(&client, &format!("{base}/robots"), key.expose(), &body).await?;
        let token = answer["token"]
            .as_str()
            .context("registration returns a token")?
            .to_owned();
        let params = SynthParams {
            centre: Vector2::new(3.0, 2.0),
            radius_m: 1.2 + 0.4 * (i % 3) as f64,
            phase_rad: i as f64 * 1.3,
            seed: 100 + i as u64,
            ..SynthParams::default()
        };
        let robot = SynthRobot::new(&map, params, store::now_ns());
        robots.push(tokio::spawn(drive(
            grpc,
            id,
            token,
            robot,
            tracks.clone(),
            i,
        )));
    }
    println!(
        "Asterism demo running.\n  REST: http://{http}  (admin API key: {})\n  gRPC: {grpc}\n  database: {}\nTry:\n  curl -s -H 'Authorization: Bearer {}' http://{http}/v1/robots\nCtrl-C stops.",
        key.expose(),
        opts.db.display(),
        key.expose()
    );
    let report = report_loop(tracks, opts.report_every_s);
    tokio::select! {
        _ = shutdown => {}
        _ = report => {}
    }
    for r in robots {
        r.abort();
    }
    let _ = stop_tx.send(true);
    server.await??;
    Ok(())
}

async fn post(
    client: &reqwest::Client,
    url: &str,
    key: &str,
    body: &serde_json::Value,
) -> anyhow::Result<serde_json::Value> {
    let res = client.post(url).bearer_auth(key).json(body).send().await?;
    let status = res.status();
    let value: serde_json::Value = res.json().await?;
    if !status.is_success() {
        bail!("POST {url} answered {status}: {value}");
    }
    Ok(value)
}

/// Streams one simulated robot in real time until aborted.
async fn drive(
    grpc: SocketAddr,
    id: String,
    token: String,
    mut robot: SynthRobot,
    tracks: Arc<Mutex<Vec<Track>>>,
    slot: usize,
) -> anyhow::Result<()> {
    let mut session = link::open(grpc, &token, robot.hello(&id)).await?;
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / 30.0));
    loop {
        tick.tick().await;
        session.observe(robot.next_observation()).await?;
        for m in session.answers().await? {
            if let Some(pb::server_message::Body::Pose(p)) = m.body {
                tracks.lock().await[slot] = Track {
                    truth: robot.truth(),
                    served: Some(p),
                };
            }
        }
    }
}

async fn report_loop(tracks: Arc<Mutex<Vec<Track>>>, every_s: u64) {
    let mut tick = tokio::time::interval(Duration::from_secs(every_s.max(1)));
    tick.tick().await;
    loop {
        tick.tick().await;
        let tracks = tracks.lock().await.clone();
        println!(
            "{:<10} {:>8} {:>8} {:>8} {:>10} {:>9}",
            "robot", "x m", "y m", "θ deg", "error cm", "status"
        );
        for (i, t) in tracks.iter().enumerate() {
            let Some(p) = &t.served else { continue };
            let err = ((p.x - t.truth.x).powi(2) + (p.y - t.truth.y).powi(2)).sqrt();
            let status = pb::TrackingStatus::try_from(p.status)
                .map(|s| s.as_str_name())
                .unwrap_or("?");
            println!(
                "robot-{i:<4} {:>8.3} {:>8.3} {:>8.2} {:>10.2} {:>9}",
                p.x,
                p.y,
                p.theta.to_degrees(),
                err * 100.0,
                status.trim_start_matches("TRACKING_STATUS_").to_lowercase()
            );
        }
    }
}
