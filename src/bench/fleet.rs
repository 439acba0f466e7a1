//! `asterism bench fleet`: how many robots one server holds. N synthetic robots (no rendering:
//! the cost is the server's) stream observations at a fixed rate over real gRPC, and the time
//! from sending an observation to receiving its pose is recorded. The server runs in a process of
//! its own — a child on a temporary database, or an external one (`--external`) — so its CPU time
//! per observation comes from its own process accounting, apart from the load generator's.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use asterism_model::map::MapDocument;
use asterism_server::store;
use nalgebra::Vector2;
use serde::Serialize;
use tokio::sync::watch;

use crate::bench::fanout::{FanoutReport, Subscribers};
use crate::bench::fleet_target::Target;
pub use crate::bench::fleet_target::{External, FleetServer};
use crate::bench::readers::{ReadReport, Readers};
use crate::link;
use crate::synth::{SynthParams, SynthRobot, unique_map};

/// What to run.
#[derive(Debug, Clone)]
pub struct FleetOptions {
    /// The server.
    pub server: FleetServer,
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
    /// REST clients reading the robots' poses back to back meanwhile.
    pub readers: usize,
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
    /// What the robots offered: robots × rate, observations per second.
    pub offered_per_s: f64,
    /// Throughput over what was offered.
    pub applied_share: f64,
    /// Share of the answered observations whose pose came with a landmark fix (the full
    /// identification and fix path ran).
    pub fixed_share: f64,
    /// Which server: `child process`, `N child processes on one database` or the external
    /// address.
    pub server: String,
    /// Servers the robots were spread over.
    pub servers: usize,
    /// The server's CPU time (user + system) while the robots streamed, seconds, when known.
    pub server_cpu_s: Option<f64>,
    /// The server's CPU time per answered observation, microseconds (REST reads, when there
    /// are readers, are counted in it too).
    pub server_cpu_us_per_obs: Option<f64>,
    /// Cores the server kept busy on average while the robots streamed.
    pub server_cores: Option<f64>,
    /// What the REST pose readers did.
    pub reads: ReadReport,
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

pub(crate) fn percentiles(mut v: Vec<f64>) -> Percentiles {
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

fn check(opts: &FleetOptions) -> anyhow::Result<()> {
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
    anyhow::ensure!(opts.readers <= 256, "--readers must be in 0..=256");
    Ok(())
}

/// What the streaming phase measured.
struct Streamed {
    latencies: Vec<f64>,
    failed: u64,
    fixed: u64,
    elapsed_s: f64,
    cpu_s: Option<f64>,
    reads: ReadReport,
}

/// Runs the benchmark, prints the table and writes the JSON.
pub async fn run(opts: &FleetOptions) -> anyhow::Result<FleetReport> {
    check(opts)?;
    let target = Target::start(&opts.server).await?;
    let (http, _, key) = target.addrs(0);
    let api = format!("http://{http}/v1");
    // A run's own ids, so runs against one external server do not collide.
    let run_id = format!("{:06x}", store::now_ns() / 1000 % 0xff_ffff);
    let map = unique_map(&format!("bench-hall-{run_id}"), 12, 12, 2.0);
    let prefix = format!("bench-{run_id}");
    let tokens = register_as(&api, key, &map, opts.robots, &prefix).await?;
    // Robots connect a few at a time, as a fleet coming online does; robot `i` to server
    // `i mod servers` (which learns of robots registered on the first within its sync interval).
    let mut sessions = Vec::with_capacity(tokens.len());
    for (i, token) in tokens.iter().enumerate() {
        let robot = SynthRobot::new(&map, params(i, opts.rate_hz), store::now_ns());
        let (_, grpc, _) = target.addrs(i);
        let session = open_when_known(grpc, token, robot.hello(&format!("{prefix}-{i}"))).await?;
        sessions.push((session, robot));
    }
    let subscribers = Subscribers::open(&api, key, opts.subscribers).await?;
    let robots = (0..opts.robots).map(|i| format!("{prefix}-{i}")).collect();
    let streamed = stream_all(opts, sessions, &target, (&api, key, robots)).await?;
    // The last events reach the subscribers.
    tokio::time::sleep(Duration::from_millis(200)).await;
    let fanout = subscribers.finish().await?;
    let server = (target.describe(), target.servers());
    target.stop().await?;
    let report = report(opts, streamed, fanout, server);
    print_table(&report);
    if let Some(path) = &opts.json {
        std::fs::write(path, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(report)
}

/// Opens a robot's stream, retrying for up to 5 s while the server does not know the token yet
/// (a robot registered on another server of the same database).
async fn open_when_known(
    grpc: SocketAddr,
    token: &str,
    hello: asterism_proto::v1::Hello,
) -> anyhow::Result<link::LinkSession> {
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        match link::open(grpc, token, hello.clone()).await {
            Ok(session) => return Ok(session),
            Err(s) if s.code() == tonic::Code::Unauthenticated && Instant::now() < deadline => {
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
            Err(s) => return Err(s.into()),
        }
    }
}

/// Streams every robot (and runs the readers) from one start, timing the server's CPU.
async fn stream_all(
    opts: &FleetOptions,
    sessions: Vec<(link::LinkSession, SynthRobot)>,
    target: &Target,
    (api, key, robots): (&str, &str, Vec<String>),
) -> anyhow::Result<Streamed> {
    let (go_tx, go_rx) = watch::channel(false);
    let mut tasks = Vec::new();
    for (i, (session, robot)) in sessions.into_iter().enumerate() {
        // Robots' cameras are not synchronized: spread their frame phases.
        let phase = Duration::from_secs_f64(i as f64 / opts.robots as f64 / opts.rate_hz);
        let job = stream(session, robot, opts.clone(), go_rx.clone(), phase);
        tasks.push(tokio::spawn(job));
    }
    let cpu_before = target.cpu()?;
    let started = Instant::now();
    let _ = go_tx.send(true);
    let readers = Readers::start(api, key, robots, opts.readers);
    let (mut latencies, mut failed, mut fixed) = (Vec::new(), 0u64, 0u64);
    for t in tasks {
        let (l, f, x) = t.await??;
        latencies.extend(l);
        failed += f;
        fixed += x;
    }
    let reads = readers.finish().await?;
    let elapsed_s = started.elapsed().as_secs_f64();
    let cpu_s = match (cpu_before, target.cpu()?) {
        (Some(a), Some(b)) => Some(b - a),
        _ => None,
    };
    Ok(Streamed {
        latencies,
        failed,
        fixed,
        elapsed_s,
        cpu_s,
        reads,
    })
}

fn report(
    opts: &FleetOptions,
    s: Streamed,
    fanout: FanoutReport,
    (server, servers): (String, usize),
) -> FleetReport {
    let answered = s.latencies.len() as u64;
    let throughput = answered as f64 / s.elapsed_s;
    let offered = opts.robots as f64 * opts.rate_hz;
    FleetReport {
        robots: opts.robots,
        rate_hz: opts.rate_hz,
        observations: answered,
        failed: s.failed,
        throughput_per_s: throughput,
        offered_per_s: offered,
        applied_share: throughput / offered,
        fixed_share: s.fixed as f64 / answered.max(1) as f64,
        server,
        servers,
        server_cpu_s: s.cpu_s,
        server_cpu_us_per_obs: s.cpu_s.map(|c| c * 1e6 / answered.max(1) as f64),
        server_cores: s.cpu_s.map(|c| c / s.elapsed_s),
        reads: s.reads,
        latency_ms: percentiles(s.latencies),
        fanout,
        machine: machine(),
    }
}

/// The synthetic robot `i` of a fleet: a 0.8 m circle in one of 10 × 10 cells 2 m apart.
pub(crate) fn params(i: usize, rate_hz: f64) -> SynthParams {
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

/// Creates `map` and robots `robot-0` … `robot-{n-1}` on it; their tokens.
pub(crate) async fn register(
    api: &str,
    key: &str,
    map: &MapDocument,
    n: usize,
) -> anyhow::Result<Vec<String>> {
    register_as(api, key, map, n, "robot").await
}

/// Creates `map` and robots `{prefix}-0` … on it; their tokens.
async fn register_as(
    api: &str,
    key: &str,
    map: &MapDocument,
    n: usize,
    prefix: &str,
) -> anyhow::Result<Vec<String>> {
    create_map(api, key, map).await?;
    let robots: Vec<(String, String)> = (0..n)
        .map(|i| (format!("{prefix}-{i}"), format!("Bench robot {i}")))
        .collect();
    register_robots(api, key, &map.id, &robots).await
}

/// Creates `map` over REST.
pub(crate) async fn create_map(api: &str, key: &str, map: &MapDocument) -> anyhow::Result<()> {
    let res = reqwest::Client::new()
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
    Ok(())
}

/// Registers robots `(id, name)` on map `map_id`; their tokens.
pub(crate) async fn register_robots(
    api: &str,
    key: &str,
    map_id: &str,
    robots: &[(String, String)],
) -> anyhow::Result<Vec<String>> {
    let client = reqwest::Client::new();
    let mut tokens = Vec::with_capacity(robots.len());
    for (id, name) in robots {
        let body = serde_json::json!({ "id": id, "name": name, "map_id": map_id });
        let res = client
            .post(format!("{api}/robots"))
            .bearer_auth(key)
            .json(&body)
            .send()
            .await?;
        anyhow::ensure!(
            res.status().is_success(),
            "registering robot {id}: {}",
            res.text().await?
        );
        let value: serde_json::Value = res.json().await?;
        tokens.push(value["token"].as_str().context("token")?.to_owned());
    }
    Ok(tokens)
}

/// One robot: waits for the start and its phase, then streams at the
/// rate; returns the latencies (ms), the number of failed observations and of those whose pose
/// came with a landmark fix.
async fn stream(
    mut session: link::LinkSession,
    mut robot: SynthRobot,
    opts: FleetOptions,
    mut go: watch::Receiver<bool>,
    phase: Duration,
) -> anyhow::Result<(Vec<f64>, u64, u64)> {
    let _ = go.wait_for(|g| *g).await;
    tokio::time::sleep(phase).await;
    let n = (opts.seconds * opts.rate_hz).ceil() as u64;
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / opts.rate_hz));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let (mut latencies, mut failed, mut fixed) = (Vec::with_capacity(n as usize), 0u64, 0u64);
    for _ in 0..n {
        tick.tick().await;
        let sent = Instant::now();
        session.observe(robot.next_observation()).await?;
        let answers = session.answers().await?;
        let pose = answers.iter().find_map(|m| match &m.body {
            Some(asterism_proto::v1::server_message::Body::Pose(p)) => Some(p),
            _ => None,
        });
        match pose {
            Some(p) => {
                latencies.push(sent.elapsed().as_secs_f64() * 1e3);
                fixed += u64::from(p.fix.is_some());
            }
            None => failed += 1,
        }
    }
    Ok((latencies, failed, fixed))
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
    println!("{:<28} {:>12}", "server", r.server);
    println!("{:<28} {:>12.0}", "offered (obs/s)", r.offered_per_s);
    println!("{:<28} {:>12.0}", "throughput (obs/s)", r.throughput_per_s);
    println!(
        "{:<28} {:>11.1}%",
        "applied of offered",
        r.applied_share * 100.0
    );
    let fixed = r.fixed_share * 100.0;
    println!("{:<28} {:>11.1}%", "answered with a fix", fixed);
    if let (Some(us), Some(cores)) = (r.server_cpu_us_per_obs, r.server_cores) {
        println!("{:<28} {:>12.1}", "server CPU per obs (µs)", us);
        println!("{:<28} {:>12.2}", "server cores busy", cores);
    }
    if r.reads.readers > 0 {
        println!("{:<28} {:>12}", "REST pose readers", r.reads.readers);
        println!("{:<28} {:>12.0}", "pose reads (per s)", r.reads.reads_per_s);
        println!("{:<28} {:>12}", "pose reads failed", r.reads.failed);
    }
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
