//! `asterism bench fleet`: how many robots one server holds. A server runs
//! on a temporary database; N synthetic robots (no rendering: the cost is
//! the server's) stream observations at a fixed rate over real gRPC, and the
//! time from sending an observation to receiving its pose is recorded.
//! Client and server share this machine, so the figures include the load
//! generator's own work.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use asterism_model::map::MapDocument;
use asterism_server::store;
use nalgebra::Vector2;
use serde::Serialize;
use tokio::sync::watch;

use crate::bench::fanout::{FanoutReport, Subscribers};
use crate::bench::server::BenchServer;
use crate::link;
use crate::synth::{SynthParams, SynthRobot, demo_map};

/// What to run.
#[derive(Debug, Clone)]
pub struct FleetOptions {
    /// Simulated robots.
    pub robots: usize,
    /// Observations per second per robot.
    pub rate_hz: f64,
    /// Seconds of streaming after every robot connected.
    pub seconds: f64,
    /// Where to write the JSON report.
    pub json: Option<PathBuf>,
    /// Live-stream (SSE) subscribers reading every robot's events meanwhile.
    pub subscribers: usize,
}

/// The measured figures.
#[derive(Debug, Serialize)]
pub struct FleetReport {
    /// Robots streaming.
    pub robots: usize,
    /// Target rate per robot, Hz.
    pub rate_hz: f64,
    /// Observations answered with a pose.
    pub observations: u64,
    /// Observations refused or lost.
    pub failed: u64,
    /// Achieved throughput, observations per second.
    pub throughput_per_s: f64,
    /// Observation-to-pose latency percentiles, milliseconds.
    pub latency_ms: Percentiles,
    /// What the live-stream subscribers received.
    pub fanout: FanoutReport,
    /// The machine the figures come from.
    pub machine: String,
}

/// Latency percentiles, milliseconds.
#[derive(Debug, Serialize)]
pub struct Percentiles {
    /// Median.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Largest.
    pub max: f64,
}

fn percentiles(mut v: Vec<f64>) -> Percentiles {
    v.sort_by(f64::total_cmp);
    let at = |q: f64| {
        v.get(((v.len() as f64 - 1.0) * q).round() as usize)
            .copied()
            .unwrap_or(f64::NAN)
    };
    Percentiles {
        p50: at(0.5),
        p90: at(0.9),
        p99: at(0.99),
        max: at(1.0),
    }
}

/// Runs the benchmark, prints the table and writes the JSON.
pub async fn run(opts: &FleetOptions) -> anyhow::Result<FleetReport> {
    anyhow::ensure!(
        opts.robots > 0 && opts.robots <= 5000,
        "--robots must be in 1..=5000"
    );
    anyhow::ensure!(
        opts.rate_hz > 0.0 && opts.rate_hz <= 200.0,
        "--rate must be in (0, 200] Hz"
    );
    anyhow::ensure!(
        opts.seconds > 0.0 && opts.seconds <= 600.0,
        "--seconds must be in (0, 600]"
    );
    anyhow::ensure!(
        opts.subscribers <= 1000,
        "--subscribers must be in 0..=1000"
    );
    let server = BenchServer::start().await?;
    let grpc = server.grpc;
    let map = demo_map("bench-hall", 12, 12, 2.0);
    let tokens = register(
        &format!("http://{}/v1", server.http),
        &server.admin_key,
        &map,
        opts.robots,
    )
    .await?;
    // Robots connect a few at a time, as a fleet coming online does.
    let mut sessions = Vec::with_capacity(tokens.len());
    for (i, token) in tokens.iter().enumerate() {
        let robot = SynthRobot::new(&map, params(i, opts.rate_hz), store::now_ns());
        let session = link::open(grpc, token, robot.hello(&format!("robot-{i}"))).await?;
        sessions.push((session, robot));
    }
    let api = format!("http://{}/v1", server.http);
    let subscribers = Subscribers::open(&api, &server.admin_key, opts.subscribers).await?;
    let (go_tx, go_rx) = watch::channel(false);
    let mut tasks = Vec::new();
    for (i, (session, robot)) in sessions.into_iter().enumerate() {
        // Robots' cameras are not synchronized: spread their frame phases.
        let phase = Duration::from_secs_f64(i as f64 / opts.robots as f64 / opts.rate_hz);
        tasks.push(tokio::spawn(stream(
            session,
            robot,
            opts.clone(),
            go_rx.clone(),
            phase,
        )));
    }
    let started = Instant::now();
    let _ = go_tx.send(true);
    let (mut latencies, mut failed) = (Vec::new(), 0u64);
    for t in tasks {
        let (l, f) = t.await??;
        latencies.extend(l);
        failed += f;
    }
    let elapsed = started.elapsed().as_secs_f64();
    // The last events reach the subscribers.
    tokio::time::sleep(Duration::from_millis(200)).await;
    let fanout = subscribers.finish().await?;
    server.stop().await?;
    let report = FleetReport {
        robots: opts.robots,
        rate_hz: opts.rate_hz,
        observations: latencies.len() as u64,
        failed,
        throughput_per_s: latencies.len() as f64 / elapsed,
        latency_ms: percentiles(latencies),
        fanout,
        machine: machine(),
    };
    print_table(&report);
    if let Some(path) = &opts.json {
        std::fs::write(path, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(report)
}

fn params(i: usize, rate_hz: f64) -> SynthParams {
    let cell = Vector2::new(
        (i % 10) as f64 * 2.0 + 2.0,
        ((i / 10) % 10) as f64 * 2.0 + 2.0,
    );
    SynthParams {
        centre: cell,
        radius_m: 0.8,
        phase_rad: i as f64,
        frame_period_s: 1.0 / rate_hz,
        seed: 1000 + i as u64,
        ..SynthParams::default()
    }
}

pub(crate) async fn register(
    api: &str,
    key: &str,
    map: &MapDocument,
    n: usize,
) -> anyhow::Result<Vec<String>> {
    let client = reqwest::Client::new();
    let res = client
        .post(format!("{api}/maps"))
        .bearer_auth(key)
        .json(map)
        .send()
        .await?;
    anyhow::ensure!(
        res.status().is_success(),
        "creating the map: {}",
        res.text().await?
    );
    let mut tokens = Vec::with_capacity(n);
    for i in 0..n {
        let body = serde_json::json!({ "id": format!("robot-{i}"), "name": format!("Bench robot {i}"), "map_id": map.id });
        let res = client
            .post(format!("{api}/robots"))
            .bearer_auth(key)
            .json(&body)
            .send()
            .await?;
        let value: serde_json::Value = res.json().await?;
        tokens.push(value["token"].as_str().context("token")?.to_owned());
    }
    Ok(tokens)
}

/// One robot: waits for the start and its phase, then streams at the
/// rate; returns the latencies (ms) and the number of failed observations.
async fn stream(
    mut session: link::LinkSession,
    mut robot: SynthRobot,
    opts: FleetOptions,
    mut go: watch::Receiver<bool>,
    phase: Duration,
) -> anyhow::Result<(Vec<f64>, u64)> {
    let _ = go.wait_for(|g| *g).await;
    tokio::time::sleep(phase).await;
    let n = (opts.seconds * opts.rate_hz).ceil() as u64;
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / opts.rate_hz));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let (mut latencies, mut failed) = (Vec::with_capacity(n as usize), 0u64);
    for _ in 0..n {
        tick.tick().await;
        let sent = Instant::now();
        session.observe(robot.next_observation()).await?;
        let answers = session.answers().await?;
        let posed = answers.iter().any(|m| {
            matches!(
                m.body,
                Some(asterism_proto::v1::server_message::Body::Pose(_))
            )
        });
        if posed {
            latencies.push(sent.elapsed().as_secs_f64() * 1e3);
        } else {
            failed += 1;
        }
    }
    Ok((latencies, failed))
}

pub(crate) fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_owned())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(0);
    format!("{cpu}, {cores} cores")
}

fn print_table(r: &FleetReport) {
    println!(
        "asterism bench fleet — {} robots at {} Hz ({})",
        r.robots, r.rate_hz, r.machine
    );
    println!("{:<28} {:>12}", "observations answered", r.observations);
    println!("{:<28} {:>12}", "failed", r.failed);
    println!("{:<28} {:>12.0}", "throughput (obs/s)", r.throughput_per_s);
    println!("{:<28} {:>12.2}", "latency p50 (ms)", r.latency_ms.p50);
    println!("{:<28} {:>12.2}", "latency p90 (ms)", r.latency_ms.p90);
    println!("{:<28} {:>12.2}", "latency p99 (ms)", r.latency_ms.p99);
    println!("{:<28} {:>12.2}", "latency max (ms)", r.latency_ms.max);
    if r.fanout.subscribers > 0 {
        let f = &r.fanout;
        println!("{:<28} {:>12}", "stream subscribers", f.subscribers);
        println!(
            "{:<28} {:>12}",
            "pose events, fewest per sub", f.min_pose_events
        );
        println!("{:<28} {:>12}", "subscribers dropped", f.dropped);
    }
}
