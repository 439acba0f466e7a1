//! `asterism bench soak`: a long run of a fleet whose edges reconnect at random, through one
//! server crash (SIGKILL) and restart on the same database. It samples the server's resident
//! memory and open file descriptors over time, and at the end compares what each robot had
//! acknowledged with the pose history the server stored: an acknowledged observation missing
//! from the history is lost, one stored twice is duplicated.

use std::collections::{BTreeMap, VecDeque};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use asterism_model::map::MapDocument;
use asterism_proto::v1 as pb;
use asterism_server::store;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::bench::child::{ChildArgs, ChildServer};
use crate::bench::fleet::{machine, register};
use crate::link;
use crate::synth::{SynthParams, SynthRobot, unique_map};

/// What to run.
#[derive(Debug, Clone)]
pub struct SoakOptions {
    /// The `asterism` executable that serves as the child server.
    pub exe: PathBuf,
    /// Simulated robots.
    pub robots: usize,
    /// Minutes of streaming; the server is killed and restarted half-way.
    pub minutes: f64,
    /// Observations per second per robot.
    pub rate_hz: f64,
    /// Seconds between memory samples.
    pub sample_s: f64,
    /// Seed of the reconnection schedule.
    pub seed: u64,
    /// Where to write the JSON report.
    pub json: Option<PathBuf>,
}

/// One sample of the server process.
#[derive(Debug, Clone, Serialize)]
pub struct Sample {
    /// Seconds since streaming started.
    pub t_s: f64,
    /// Which server process: 1 before the restart, 2 after.
    pub run: u32,
    /// Resident memory, MiB.
    pub rss_mib: f64,
    /// Open file descriptors.
    pub fds: usize,
}

/// The measured figures.
#[derive(Debug, Serialize)]
pub struct SoakReport {
    /// Robots streaming.
    pub robots: usize,
    /// Minutes of streaming.
    pub minutes: f64,
    /// Rate per robot, Hz.
    pub rate_hz: f64,
    /// Observations sent, replays not counted.
    pub sent: u64,
    /// Observations the server acknowledged.
    pub acknowledged: u64,
    /// History rows the server stored.
    pub stored: u64,
    /// Acknowledged observations missing from the stored history.
    pub lost: u64,
    /// Observations stored more than once.
    pub duplicated: u64,
    /// Streams opened, first ones included.
    pub connections: u64,
    /// Observations sent again after a reconnection (unacknowledged when the stream ended).
    pub replayed: u64,
    /// Observations the server refused (not counted as lost).
    pub refused: u64,
    /// Seconds into the run at which the server was killed.
    pub restart_at_s: f64,
    /// Resident memory growth of each server process after its first minute (last sample over
    /// the first sample past a minute, minus one).
    pub rss_growth: Vec<f64>,
    /// Most open file descriptors seen.
    pub max_fds: usize,
    /// The samples.
    pub samples: Vec<Sample>,
    /// The machine the figures come from.
    pub machine: String,
}

/// What one robot did.
#[derive(Debug, Default)]
struct Tally {
    sent: u64,
    replayed: u64,
    connections: u64,
    /// Capture times (UNIX ns) of the observations acknowledged (refused ones left out).
    acked: Vec<i64>,
    /// Sequence numbers the server refused (acknowledged, never stored).
    refused: Vec<u64>,
}

/// The server under soak: where it listens, its key and the current process id.
#[derive(Clone)]
struct Target {
    http: SocketAddr,
    grpc: SocketAddr,
    key: String,
    pid: Arc<AtomicU32>,
}

fn check(opts: &SoakOptions) -> anyhow::Result<()> {
    anyhow::ensure!(
        (1..=2000).contains(&opts.robots),
        "--robots must be in 1..=2000"
    );
    anyhow::ensure!(
        opts.minutes > 0.0 && opts.minutes <= 24.0 * 60.0,
        "--minutes must be in (0, 1440]"
    );
    anyhow::ensure!(
        opts.rate_hz > 0.0 && opts.rate_hz <= 100.0,
        "--rate must be in (0, 100] Hz"
    );
    anyhow::ensure!(
        opts.sample_s >= 0.1 && opts.sample_s <= 600.0,
        "--sample-s must be in [0.1, 600]"
    );
    Ok(())
}

/// Runs the soak, prints the table and writes the JSON.
pub async fn run(opts: &SoakOptions) -> anyhow::Result<SoakReport> {
    check(opts)?;
    let dir = tempfile::tempdir()?;
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let key: String = (0..24)
        .map(|_| format!("{:02x}", rng.random_range(0..=255u8)))
        .collect();
    let mut args = ChildArgs {
        db: Some(dir.path().join("soak.db")),
        admin_key: Some(format!("ak_{key}")),
        every_observation: true,
        ..ChildArgs::default()
    };
    let server = ChildServer::spawn_with(&opts.exe, &args).await?;
    (args.http, args.grpc) = (Some(server.http), Some(server.grpc));
    let target = Target {
        http: server.http,
        grpc: server.grpc,
        key: server.admin_key.clone(),
        pid: Arc::new(AtomicU32::new(server.pid())),
    };
    let map = unique_map("soak-hall", 12, 12, 2.0);
    let api = format!("http://{}/v1", target.http);
    let tokens = register(&api, &target.key, &map, opts.robots).await?;
    let started = Instant::now();
    let until = started + Duration::from_secs_f64(opts.minutes * 60.0);
    let robots: Vec<_> = tokens
        .into_iter()
        .enumerate()
        .map(|(i, token)| {
            let job = robot(i, token, map.clone(), target.grpc, opts.clone(), until);
            tokio::spawn(job)
        })
        .collect();
    let sampler = tokio::spawn(sample(target.pid.clone(), opts.sample_s, started, until));
    // Half-way: SIGKILL, then a new server on the same database and addresses.
    let restart_at = until - (until - started) / 2;
    tokio::time::sleep_until(restart_at.into()).await;
    let restart_at_s = started.elapsed().as_secs_f64();
    target.pid.store(0, Ordering::Relaxed);
    server.kill().await?;
    let server = restart(&opts.exe, &args).await?;
    target.pid.store(server.pid(), Ordering::Relaxed);
    let mut tallies = Vec::new();
    for r in robots {
        tallies.push(r.await??);
    }
    let samples = sampler.await?;
    let report = compare(opts, &target, tallies, samples, restart_at_s).await?;
    server.stop().await?;
    print_table(&report);
    if let Some(path) = &opts.json {
        std::fs::write(path, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(report)
}

/// Starts the server again, retrying while the old one's ports are still being released.
async fn restart(exe: &std::path::Path, args: &ChildArgs) -> anyhow::Result<ChildServer> {
    let mut last = None;
    for _ in 0..20 {
        match ChildServer::spawn_with(exe, args).await {
            Ok(s) => return Ok(s),
            Err(e) => last = Some(e),
        }
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
    Err(last.expect("tried").context("restarting the server"))
}

/// Samples the current server process every `every_s` until `until`.
async fn sample(
    pid: Arc<AtomicU32>,
    every_s: f64,
    started: Instant,
    until: Instant,
) -> Vec<Sample> {
    let mut out = Vec::new();
    let mut tick = tokio::time::interval(Duration::from_secs_f64(every_s));
    let mut run = 1;
    let mut last_pid = pid.load(Ordering::Relaxed);
    while Instant::now() < until {
        tick.tick().await;
        let p = pid.load(Ordering::Relaxed);
        if p == 0 {
            continue;
        }
        if p != last_pid {
            (run, last_pid) = (run + 1, p);
        }
        let (Ok(rss), Ok(fds)) = (rss_mib(p), fd_count(p)) else {
            continue;
        };
        out.push(Sample {
            t_s: started.elapsed().as_secs_f64(),
            run,
            rss_mib: rss,
            fds,
        });
    }
    out
}

/// Resident memory of process `pid`, MiB (`VmRSS` of `/proc/PID/status`).
fn rss_mib(pid: u32) -> anyhow::Result<f64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status"))?;
    let line = status
        .lines()
        .find(|l| l.starts_with("VmRSS:"))
        .context("no VmRSS")?;
    let kib: f64 = line
        .split_whitespace()
        .nth(1)
        .context("VmRSS value")?
        .parse()?;
    Ok(kib / 1024.0)
}

/// Open file descriptors of process `pid` (entries of `/proc/PID/fd`).
fn fd_count(pid: u32) -> anyhow::Result<usize> {
    Ok(std::fs::read_dir(format!("/proc/{pid}/fd"))?.count())
}

/// One robot: streams until `until`, ending each stream after a random 5–60 s and opening the
/// next at once (or retrying every 200 ms while the server is down); observations not
/// acknowledged when a stream ends are sent again on the next, as the edge does.
async fn robot(
    i: usize,
    token: String,
    map: MapDocument,
    grpc: SocketAddr,
    opts: SoakOptions,
    until: Instant,
) -> anyhow::Result<Tally> {
    let cell = nalgebra::Vector2::new(
        (i % 10) as f64 * 2.0 + 2.0,
        ((i / 10) % 10) as f64 * 2.0 + 2.0,
    );
    let params = SynthParams {
        centre: cell,
        radius_m: 0.8,
        phase_rad: i as f64,
        frame_period_s: 1.0 / opts.rate_hz,
        seed: 5000 + i as u64,
        ..SynthParams::default()
    };
    let mut synth = SynthRobot::new(&map, params, store::now_ns());
    let hello = synth.hello(&format!("robot-{i}"));
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed ^ (i as u64).wrapping_mul(0x9E37_79B9));
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / opts.rate_hz));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut link = Link::default();
    while Instant::now() < until {
        let Ok(mut session) = link::open(grpc, &token, hello.clone()).await else {
            tokio::time::sleep(Duration::from_millis(200)).await;
            continue;
        };
        link.tally.connections += 1;
        link.settle(session.applied);
        let ends = until.min(Instant::now() + Duration::from_secs_f64(rng.random_range(5.0..60.0)));
        if link
            .session(&mut session, &mut synth, &mut tick, ends)
            .await
            && let Some(last) = link.pending.back().map(|o| o.seq)
            && let Ok(acked) = session.acked_up_to(last, Duration::from_secs(3)).await
        {
            // A clean end waits for the last acknowledgement (it trails the history's flush).
            link.settle(acked);
        }
    }
    Ok(link.tally)
}

/// A robot's side of the link across its streams: what it sent that is not acknowledged yet.
#[derive(Default)]
struct Link {
    pending: VecDeque<pb::Observation>,
    tally: Tally,
}

impl Link {
    /// One stream: the replays first, then a new observation each tick until `ends`; false
    /// when the stream broke.
    async fn session(
        &mut self,
        session: &mut link::LinkSession,
        synth: &mut SynthRobot,
        tick: &mut tokio::time::Interval,
        ends: Instant,
    ) -> bool {
        let replay: Vec<_> = self.pending.iter().cloned().collect();
        self.tally.replayed += replay.len() as u64;
        for o in replay {
            if !self.exchange(session, o).await {
                return false;
            }
        }
        while Instant::now() < ends {
            tick.tick().await;
            let o = synth.next_observation();
            self.tally.sent += 1;
            self.pending.push_back(o.clone());
            if !self.exchange(session, o).await {
                return false;
            }
        }
        true
    }

    /// Sends one observation and reads its answer; false when the stream broke.
    async fn exchange(&mut self, session: &mut link::LinkSession, o: pb::Observation) -> bool {
        let seq = o.seq;
        if session.observe(o).await.is_err() {
            return false;
        }
        let answers = match session.answers().await {
            Ok(a) => a,
            Err(_) => return false,
        };
        let refused = answers
            .iter()
            .any(|m| matches!(m.body, Some(pb::server_message::Body::Error(_))));
        if refused {
            self.tally.refused.push(seq);
        }
        self.settle(session.acked);
        true
    }

    /// Everything up to `acked` is acknowledged (durable on the server).
    fn settle(&mut self, acked: u64) {
        while let Some(o) = self.pending.front() {
            if o.seq > acked {
                break;
            }
            if !self.tally.refused.contains(&o.seq) {
                let ns = o
                    .capture_time
                    .as_ref()
                    .and_then(asterism_proto::ns_from_timestamp);
                self.tally.acked.extend(ns);
            }
            self.pending.pop_front();
        }
    }
}

/// Reads every robot's stored history and compares it with what was acknowledged.
async fn compare(
    opts: &SoakOptions,
    target: &Target,
    tallies: Vec<Tally>,
    samples: Vec<Sample>,
    restart_at_s: f64,
) -> anyhow::Result<SoakReport> {
    let client = reqwest::Client::new();
    let (mut lost, mut duplicated, mut rows) = (0u64, 0u64, 0u64);
    for (i, t) in tallies.iter().enumerate() {
        let robot = format!("robot-{i}");
        let stored = history(&client, target, &robot).await?;
        let missing: Vec<&i64> = t
            .acked
            .iter()
            .filter(|ns| !stored.contains_key(ns))
            .collect();
        if let Some(first) = missing.first() {
            let near = stored.range(**first..).next().map(|(ns, _)| *ns);
            tracing::warn!(%robot, missing = missing.len(), first = **first, next_stored = ?near, "acknowledged observations missing from the history");
        }
        lost += missing.len() as u64;
        duplicated += stored.values().map(|&n| n - 1).sum::<u64>();
        rows += stored.values().sum::<u64>();
    }
    Ok(SoakReport {
        robots: opts.robots,
        minutes: opts.minutes,
        rate_hz: opts.rate_hz,
        sent: tallies.iter().map(|t| t.sent).sum(),
        acknowledged: tallies.iter().map(|t| t.acked.len() as u64).sum(),
        stored: rows,
        lost,
        duplicated,
        connections: tallies.iter().map(|t| t.connections).sum(),
        replayed: tallies.iter().map(|t| t.replayed).sum(),
        refused: tallies.iter().map(|t| t.refused.len() as u64).sum(),
        restart_at_s,
        rss_growth: growth(&samples),
        max_fds: samples.iter().map(|s| s.fds).max().unwrap_or(0),
        samples,
        machine: machine(),
    })
}

/// How many times each capture time (UNIX ns) is in a robot's stored history.
async fn history(
    client: &reqwest::Client,
    target: &Target,
    robot: &str,
) -> anyhow::Result<BTreeMap<i64, u64>> {
    let url = format!(
        "http://{}/v1/robots/{robot}/trajectory?format=ndjson",
        target.http
    );
    let text = client
        .get(url)
        .bearer_auth(&target.key)
        .send()
        .await?
        .error_for_status()?
        .text()
        .await?;
    let mut stored = BTreeMap::new();
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        let row: serde_json::Value = serde_json::from_str(line)?;
        let stamp = row["stamp"]
            .as_str()
            .context("a history row without a stamp")?;
        let t = time::OffsetDateTime::parse(stamp, &time::format_description::well_known::Rfc3339)
            .with_context(|| format!("history stamp `{stamp}`"))?;
        *stored.entry(t.unix_timestamp_nanos() as i64).or_insert(0) += 1;
    }
    Ok(stored)
}

/// Each server process's resident memory growth after its first minute (or its first quarter,
/// when it ran less than four minutes): the last sample over the first one past it, minus one.
fn growth(samples: &[Sample]) -> Vec<f64> {
    let mut out = Vec::new();
    for run in 1..=2 {
        let of: Vec<&Sample> = samples.iter().filter(|s| s.run == run).collect();
        let (Some(first), Some(last)) = (of.first(), of.last()) else {
            continue;
        };
        let warm = (first.t_s + 60.0).min(first.t_s + (last.t_s - first.t_s) / 4.0);
        if let Some(base) = of.iter().find(|s| s.t_s >= warm) {
            out.push(last.rss_mib / base.rss_mib - 1.0);
        }
    }
    out
}

fn print_table(r: &SoakReport) {
    println!(
        "asterism bench soak — {} robots at {} Hz for {} min, server killed at {:.0} s ({})",
        r.robots, r.rate_hz, r.minutes, r.restart_at_s, r.machine
    );
    println!(
        "{:>8} {:>4} {:>10} {:>6}",
        "t (s)", "run", "RSS (MiB)", "fds"
    );
    let every = (r.samples.len() / 20).max(1);
    for s in r.samples.iter().step_by(every) {
        println!(
            "{:>8.0} {:>4} {:>10.1} {:>6}",
            s.t_s, s.run, s.rss_mib, s.fds
        );
    }
    for (label, v) in [
        ("observations sent", r.sent),
        ("acknowledged", r.acknowledged),
        ("history rows stored", r.stored),
        ("lost", r.lost),
        ("duplicated", r.duplicated),
        ("streams opened", r.connections),
        ("replayed", r.replayed),
        ("refused", r.refused),
    ] {
        println!("{label:<28} {v:>12}");
    }
    let growth: Vec<String> = r
        .rss_growth
        .iter()
        .map(|g| format!("{:+.1} %", g * 100.0))
        .collect();
    println!("{:<28} {:>12}", "RSS growth per process", growth.join(", "));
    println!("{:<28} {:>12}", "most open fds", r.max_fds);
}
