//! `asterism bench fleet`: how many robots one server holds. N synthetic robots (no rendering:
//! the cost is the server's) stream observations at a fixed rate over real gRPC, and the time
//! from sending an observation to receiving its pose is recorded. The server runs in a process of
//! its own — a child on a temporary database, or an external one (`--external`) — so its CPU time
//! per observation comes from its own process accounting, apart from the load generator's
//! (`load`), whose own CPU time is reported beside it. `--server-cpus` pins the child to cores of
//! its own (run the bench itself under `taskset` on the others).

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use asterism_model::map::MapDocument;
use asterism_server::store;
use nalgebra::Vector2;
use serde::Serialize;

use crate::bench::child::cpu_seconds;
use crate::bench::fanout::{FanoutReport, Subscribers};
use crate::bench::fleet_target::Target;
pub use crate::bench::fleet_target::{External, FleetServer};
use crate::bench::load::{self, LoadRobot};
use crate::bench::readers::{ReadReport, Readers};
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
    /// The cores child servers run on (`taskset -c` list, e.g. `0`); `None` leaves them free.
    pub server_cpus: Option<String>,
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
    /// The cores the server may run on (its `Cpus_allowed_list`), when known.
    pub server_cpus: Option<String>,
    /// The load generator's own CPU time (this process: robots, readers, subscribers) while
    /// the robots streamed, seconds.
    pub generator_cpu_s: f64,
    /// Cores the load generator kept busy on average.
    pub generator_cores: f64,
    /// The cores the load generator may run on (its `Cpus_allowed_list`).
    pub generator_cpus: Option<String>,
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
    generator_cpu_s: f64,
    reads: ReadReport,
}

/// Tasks driving the robots' streams (each sends and reads for a share of the robots).
const DRIVERS: usize = 4;
/// Time from the go to the first frames, for the drivers to start.
const LEAD: Duration = Duration::from_millis(100);

/// Runs the benchmark, prints the table and writes the JSON.
pub async fn run(opts: &FleetOptions) -> anyhow::Result<FleetReport> {
    check(opts)?;
    let target = Target::start(&opts.server, opts.server_cpus.as_deref()).await?;
    let (http, _, key) = target.addrs(0);
    let api = format!("http://{http}/v1");
    // A run's own ids, so runs against one external server do not collide.
    let run_id = format!("{:06x}", store::now_ns() / 1000 % 0xff_ffff);
    let map = unique_map(&format!("bench-hall-{run_id}"), 12, 12, 2.0);
    let prefix = format!("bench-{run_id}");
    let tokens = register_as(&api, key, &map, opts.robots, &prefix).await?;
    // Robots connect a few at a time, as a fleet coming online does; robot `i` to server
    // `i mod servers` (which learns of robots registered on the first within its sync interval).
    let frames = (opts.seconds * opts.rate_hz).ceil() as usize;
    let mut robots = Vec::with_capacity(tokens.len());
    for (i, token) in tokens.iter().enumerate() {
        let mut synth = SynthRobot::new(&map, params(i, opts.rate_hz), store::now_ns());
        let hello = synth.hello(&format!("{prefix}-{i}"));
        let observations = (0..frames).map(|_| synth.next_observation()).collect();
        let (_, grpc, _) = target.addrs(i);
        robots.push(open_when_known(grpc, i, token, hello, observations).await?);
    }
    let subscribers = Subscribers::open(&api, key, opts.subscribers).await?;
    let ids = (0..opts.robots).map(|i| format!("{prefix}-{i}")).collect();
    let streamed = stream_all(opts, robots, &target, (&api, key, ids)).await?;
    // The last events reach the subscribers.
    tokio::time::sleep(Duration::from_millis(200)).await;
    let fanout = subscribers.finish().await?;
    let server = Served {
        describe: target.describe(),
        servers: target.servers(),
        cpus: target.cpus(),
    };
    target.stop().await?;
    let report = report(opts, streamed, fanout, server);
    print_table(&report);
    if let Some(path) = &opts.json {
        std::fs::write(path, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(report)
}

/// Opens robot `i`'s stream, retrying for up to 5 s while the server does not know the token
/// yet (a robot registered on another server of the same database).
async fn open_when_known(
    grpc: SocketAddr,
    i: usize,
    token: &str,
    hello: asterism_proto::v1::Hello,
    observations: Vec<asterism_proto::v1::Observation>,
) -> anyhow::Result<LoadRobot> {
    let deadline = Instant::now() + Duration::from_secs(5);
    let source = load::source_for(grpc, i);
    loop {
        match load::open(grpc, source, token, hello.clone(), observations.clone()).await {
            Ok(robot) => return Ok(robot),
            Err(e) if Instant::now() < deadline && is_unknown_token(&e) => {
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
            Err(e) => return Err(e.context(format!("opening robot {i}'s stream"))),
        }
    }
}

/// Whether opening a stream failed because the server does not know the token (yet):
/// UNAUTHENTICATED, gRPC status 16.
fn is_unknown_token(e: &anyhow::Error) -> bool {
    e.to_string().starts_with("grpc-status 16:")
}

/// Streams every robot (and runs the readers) from one start, timing the server's and the
/// load generator's CPU.
async fn stream_all(
    opts: &FleetOptions,
    robots: Vec<LoadRobot>,
    target: &Target,
    (api, key, ids): (&str, &str, Vec<String>),
) -> anyhow::Result<Streamed> {
    let period = Duration::from_secs_f64(1.0 / opts.rate_hz);
    // Robots' cameras are not synchronized: spread their frame phases.
    let phases: Vec<Duration> = (0..robots.len())
        .map(|i| period.mul_f64(i as f64 / opts.robots as f64))
        .collect();
    let cpu_before = target.cpu()?;
    let own_before = cpu_seconds(std::process::id())?;
    let started = tokio::time::Instant::now() + LEAD;
    let drivers = load::drive_all(robots, &phases, DRIVERS, started, period);
    let readers = Readers::start(api, key, ids, opts.readers);
    let (mut latencies, mut failed, mut fixed) = (Vec::new(), 0u64, 0u64);
    for d in drivers {
        let d = d.await?;
        latencies.extend(d.latencies);
        failed += d.failed;
        fixed += d.fixed;
    }
    let reads = readers.finish().await?;
    let elapsed_s = started.elapsed().as_secs_f64();
    let generator_cpu_s = cpu_seconds(std::process::id())? - own_before;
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
        generator_cpu_s,
        reads,
    })
}

/// What the report says of the servers.
struct Served {
    describe: String,
    servers: usize,
    cpus: Option<String>,
}

/// The report: throughput is what was answered over the streaming window (answers that came
/// in the drain after it count), the applied share that over what the robots sent.
fn report(opts: &FleetOptions, s: Streamed, fanout: FanoutReport, server: Served) -> FleetReport {
    let answered = s.latencies.len() as u64;
    let frames = (opts.seconds * opts.rate_hz).ceil();
    let throughput = answered as f64 * opts.rate_hz / frames;
    let offered = opts.robots as f64 * opts.rate_hz;
    FleetReport {
        robots: opts.robots,
        rate_hz: opts.rate_hz,
        observations: answered,
        failed: s.failed,
        throughput_per_s: throughput,
        offered_per_s: offered,
        applied_share: answered as f64 / (opts.robots as f64 * frames),
        fixed_share: s.fixed as f64 / answered.max(1) as f64,
        server: server.describe,
        servers: server.servers,
        server_cpu_s: s.cpu_s,
        server_cpu_us_per_obs: s.cpu_s.map(|c| c * 1e6 / answered.max(1) as f64),
        server_cores: s.cpu_s.map(|c| c / s.elapsed_s),
        server_cpus: server.cpus,
        generator_cpu_s: s.generator_cpu_s,
        generator_cores: s.generator_cpu_s / s.elapsed_s,
        generator_cpus: cpus_allowed(std::process::id()),
        reads: s.reads,
        latency_ms: percentiles(s.latencies),
        fanout,
        machine: machine(),
    }
}

/// The cores process `pid` may run on (`Cpus_allowed_list` of `/proc/PID/status`).
pub(crate) fn cpus_allowed(pid: u32) -> Option<String> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
        .map(|v| v.trim().to_owned())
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

/// The CPU's name and the machine's cores (all of them, whatever cores this process may use).
pub(crate) fn machine() -> String {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let cpu = info
        .lines()
        .find(|l| l.starts_with("model name"))
        .map_or_else(
            || "unknown CPU".into(),
            |l| l.split(':').nth(1).unwrap_or("").trim().to_owned(),
        );
    let listed = info.lines().filter(|l| l.starts_with("processor")).count();
    let cores = if listed > 0 {
        listed
    } else {
        std::thread::available_parallelism().map_or(0, |n| n.get())
    };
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
    let cpus = |c: &Option<String>| c.clone().unwrap_or_else(|| "?".into());
    println!(
        "{:<28} {:>12}",
        "server cores allowed",
        cpus(&r.server_cpus)
    );
    let per_obs = r.generator_cpu_s * 1e6 / r.observations.max(1) as f64;
    println!("{:<28} {:>12.1}", "generator CPU per obs (µs)", per_obs);
    println!("{:<28} {:>12.2}", "generator cores busy", r.generator_cores);
    println!(
        "{:<28} {:>12}",
        "generator cores allowed",
        cpus(&r.generator_cpus)
    );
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
