//! Capture to robot for N robots at once, over UDP or DDS. The server runs in a process of its own
//! (as in `bench fleet`); each robot is a synthetic one ([`SynthRobot`], no rendering: a 30 Hz
//! camera on a circle under the 12 × 12 hall of unique signatures) with the edge's own
//! [`EdgeLink`], [`PoseOutput`] and one sink, fed by a wheel odometry of its own at `odom_rate_hz`
//! (the true path, stamped with the host clock when it is read). Over UDP a plain socket receives
//! the robot's datagrams; over DDS the edge's ROS 2 sink publishes (every robot's node in the
//! process's one participant, as the demo does) and the subscriber of [`dds_probe`], a participant
//! of its own, receives. Capture stamps are the host clock at the frame's scheduled time, so
//! capture → robot is the whole way: the link, the server, the wait for the next odometry sample,
//! the encoding and the transport.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;

use asterism_edge::link::{EdgeLink, LinkConfig};
use asterism_edge::pose_out::ros2::spawn_ros2;
use asterism_edge::pose_out::udp::{UdpLabels, spawn_udp};
use asterism_edge::pose_out::{FrameIds, OdomPose, OdometrySourceKind, PoseOutParams, PoseOutput};
use asterism_model::time::{ns_to_s, s_to_ns};
use asterism_proto::v1 as pb;
use asterism_server::store::now_ns;
use nalgebra::{Matrix3, Vector2};
use serde::Serialize;
use tokio::net::UdpSocket;
use tokio::sync::mpsc;
use tokio::task::JoinHandle;

use super::dds_probe::{self, Probe};
use super::{first_arrivals, jitter_ms, machine_busy_s};
use crate::bench::child::{ChildServer, cpu_seconds};
use crate::bench::fleet::{Percentiles, percentiles, register};
use crate::synth::{SynthParams, SynthRobot, unique_map};

/// Camera rate of every robot, Hz.
const FRAME_RATE_HZ: f64 = 30.0;
/// Seconds left out at the start (connections, the first fixes).
const WARM_UP_S: f64 = 1.0;

/// How the robot-side pose reaches the robot's subscriber.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Transport {
    /// JSON datagrams to a plain socket (`[pose_out] udp`).
    Udp,
    /// ROS 2 `PoseWithCovarianceStamped` over DDS (`[pose_out.ros2]`), with `/tf` and
    /// diagnostics beside it as on a robot.
    Dds,
}

impl Transport {
    /// Its name in the tables and flags.
    pub fn name(self) -> &'static str {
        match self {
            Self::Udp => "udp",
            Self::Dds => "dds",
        }
    }
}

impl std::str::FromStr for Transport {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "udp" => Ok(Self::Udp),
            "dds" => Ok(Self::Dds),
            other => Err(format!("a transport is `udp` or `dds`, got `{other}`")),
        }
    }
}

/// One run's settings.
#[derive(Debug, Clone)]
pub struct UdpOptions {
    /// How the poses reach the robot.
    pub transport: Transport,
    /// The `asterism` executable (the server's process).
    pub exe: PathBuf,
    /// Robots.
    pub robots: usize,
    /// Odometry (and so output) rate per robot, Hz.
    pub odom_rate_hz: f64,
    /// Seconds of streaming.
    pub seconds: f64,
}

/// What one run measured.
#[derive(Debug, Serialize)]
pub struct UdpRow {
    /// How the poses reached the robot.
    pub transport: Transport,
    /// Robots.
    pub robots: usize,
    /// Odometry rate, Hz.
    pub odom_rate_hz: f64,
    /// Datagrams (or DDS messages) received after the warm-up.
    pub datagrams: usize,
    /// Those received over those the odometry offered after the warm-up.
    pub received_share: f64,
    /// Server poses that reached a robot's socket after the warm-up.
    pub poses: usize,
    /// Capture stamp → the first datagram (message) carrying that frame's server pose at the
    /// robot's socket (subscriber), ms.
    pub capture_to_robot_ms: Percentiles,
    /// Capture stamp → the server's pose of that frame at the edge's link, ms.
    pub capture_to_server_pose_ms: Percentiles,
    /// |interval between datagrams − 1 / rate| at the socket (subscriber), ms.
    pub jitter_ms: Percentiles,
    /// |interval between datagrams − interval between their odometry stamps|: what the pose
    /// output, the JSON and the socket add to the odometry's own timing, ms.
    pub added_jitter_ms: Percentiles,
    /// Cores the bench's own process (every robot's edge stack and socket) kept busy meanwhile.
    pub edge_cores: f64,
    /// Cores the server's process kept busy meanwhile.
    pub server_cores: f64,
    /// Cores every other process of the machine kept busy meanwhile.
    pub other_cores: f64,
}

/// A datagram (a DDS message) as the robot's socket (subscriber) saw it.
#[derive(Debug, Clone, Copy)]
pub struct Arrival {
    /// Host clock at reception, UNIX ns.
    pub at_ns: i64,
    /// The odometry stamp the pose is valid at, UNIX ns.
    pub stamp_ns: i64,
    /// Sequence number of the server pose it rests on (0 before any).
    pub seq: u64,
}

/// The fields of a datagram this bench reads.
#[derive(serde::Deserialize)]
struct Gram {
    stamp_ns: i64,
    seq: u64,
}

/// What one robot gives back: its arrivals and the server poses its link received (seq, UNIX ns).
type Recorded = (Vec<Arrival>, Vec<(u64, i64)>);

/// Runs `opts.robots` robots for `opts.seconds`.
pub async fn run(opts: &UdpOptions) -> anyhow::Result<UdpRow> {
    let server = ChildServer::spawn(&opts.exe).await?;
    let api = format!("http://{}/v1", server.http);
    let map = unique_map("robot-pose-hall", 12, 12, 2.0);
    let tokens = register(&api, &server.admin_key, &map, opts.robots).await?;
    // Everything connects first; the clocks start together a little later.
    let lead = Duration::from_secs_f64(1.0 + 0.02 * opts.robots as f64);
    let (go, go_ns) = (
        Instant::now() + lead,
        now_ns() + s_to_ns(lead.as_secs_f64()),
    );
    let mut probe = match opts.transport {
        Transport::Dds => Some(Probe::new(dds_probe::bench_domain())?),
        Transport::Udp => None,
    };
    let mut jobs = Vec::with_capacity(opts.robots);
    for (i, token) in tokens.iter().enumerate() {
        let phase_s = i as f64 / opts.robots as f64 / FRAME_RATE_HZ;
        let start_ns = go_ns + s_to_ns(phase_s);
        let params = params(i);
        let robot = SynthRobot::new(&map, params.clone(), start_ns);
        let config = LinkConfig::new(
            format!("http://{}", server.grpc),
            token,
            robot.hello(&format!("robot-{i}")),
        );
        let clock = Clock {
            go: go + Duration::from_secs_f64(phase_s),
            start_ns,
            opts: opts.clone(),
        };
        jobs.push(
            spawn_robot(
                i,
                (robot, SynthRobot::new(&map, params, start_ns)),
                config,
                clock,
                probe.as_mut(),
            )
            .await?,
        );
    }
    let cores = cores_busy(&[std::process::id(), server.pid()], go, opts.seconds).await?;
    let mut recorded = Vec::with_capacity(jobs.len());
    for job in jobs {
        recorded.push(job.await??);
    }
    server.stop().await?;
    let mut row = summarize(opts, go_ns, &recorded);
    (row.edge_cores, row.server_cores, row.other_cores) = (cores[0], cores[1], cores[2]);
    Ok(row)
}

/// Cores each process of `pids` kept busy over `seconds` from `from` (its CPU time over the wall
/// time), then the cores every other process of the machine kept busy.
async fn cores_busy(pids: &[u32], from: Instant, seconds: f64) -> anyhow::Result<Vec<f64>> {
    let machine = || -> anyhow::Result<f64> {
        let stat = std::fs::read_to_string("/proc/stat")?;
        machine_busy_s(&stat).context("parsing /proc/stat")
    };
    tokio::time::sleep_until(from.into()).await;
    let mut before: Vec<f64> = pids
        .iter()
        .map(|&p| cpu_seconds(p))
        .collect::<Result<_, _>>()?;
    before.push(machine()?);
    tokio::time::sleep(Duration::from_secs_f64(seconds)).await;
    let mut out = Vec::with_capacity(pids.len() + 1);
    for (&p, b) in pids.iter().zip(&before) {
        out.push((cpu_seconds(p)? - b) / seconds);
    }
    let ours: f64 = out.iter().sum();
    out.push(((machine()? - before[pids.len()]) / seconds - ours).max(0.0));
    Ok(out)
}

/// When a robot's clocks start.
#[derive(Clone)]
struct Clock {
    go: Instant,
    /// Capture stamp of frame 0, UNIX ns.
    start_ns: i64,
    opts: UdpOptions,
}

fn params(i: usize) -> SynthParams {
    SynthParams {
        centre: Vector2::new(
            (i % 10) as f64 * 2.0 + 2.0,
            ((i / 10) % 10) as f64 * 2.0 + 2.0,
        ),
        radius_m: 0.8,
        phase_rad: i as f64,
        frame_period_s: 1.0 / FRAME_RATE_HZ,
        seed: 2000 + i as u64,
        ..SynthParams::default()
    }
}

/// Starts robot `index`: its camera, odometry, link, pose output, sink and receiver (a socket, or
/// a subscription of `probe`).
async fn spawn_robot(
    index: usize,
    (mut camera, wheels): (SynthRobot, SynthRobot),
    config: LinkConfig,
    clock: Clock,
    probe: Option<&mut Probe>,
) -> anyhow::Result<JoinHandle<anyhow::Result<Recorded>>> {
    let link = EdgeLink::spawn(config);
    let output = PoseOutput::spawn(
        PoseOutParams::default(),
        link.poses.clone(),
        link.status.clone(),
    );
    let end = clock.go + Duration::from_secs_f64(clock.opts.seconds);
    let (received, sink) = match probe {
        Some(probe) => receive_dds(index, &output, probe, end)?,
        None => receive_udp(&output, end).await?,
    };
    let server_poses = watch_poses(link.poses.clone(), end);
    let odometry = tokio::spawn(odometry(wheels, output.feed(), clock.clone(), end));
    Ok(tokio::spawn(async move {
        let mut tick = tokio::time::interval_at(
            (clock.go + Duration::from_secs_f64(1.0 / FRAME_RATE_HZ)).into(),
            Duration::from_secs_f64(1.0 / FRAME_RATE_HZ),
        );
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        while Instant::now() < end {
            tick.tick().await;
            link.send(camera.next_observation()).await?;
        }
        let recorded = (received.await?, server_poses.await?);
        odometry.await?;
        drop(output);
        sink.abort();
        link.close(Duration::from_millis(200)).await;
        Ok(recorded)
    }))
}

/// The arrivals at a robot's side, and the sink that sends them.
type Receiving = (JoinHandle<Vec<Arrival>>, JoinHandle<()>);

/// The UDP sink of `output` to a plain socket that reads until a little after `end`.
async fn receive_udp(output: &PoseOutput, end: Instant) -> anyhow::Result<Receiving> {
    let socket = UdpSocket::bind("127.0.0.1:0").await?;
    let target: SocketAddr = socket.local_addr()?;
    let labels = UdpLabels {
        robot_id: "robot".into(),
        frames: FrameIds::default(),
        odometry: OdometrySourceKind::Wheels,
    };
    let sink = spawn_udp(target, labels, output.subscribe()).await?;
    Ok((receive(socket, end + Duration::from_millis(300)), sink))
}

/// The ROS 2 sink of `output` as robot `robot-{index}` on the probe's domain, and the probe's
/// subscription to its pose until a little after `end`.
fn receive_dds(
    index: usize,
    output: &PoseOutput,
    probe: &mut Probe,
    end: Instant,
) -> anyhow::Result<Receiving> {
    let robot_id = format!("robot-{index}");
    let config = dds_probe::sink_config(probe.domain());
    let until = end + Duration::from_millis(300);
    let messages = probe.subscribe(&config, &robot_id, until)?;
    let seqs = dds_probe::seq_by_stamp(output.subscribe(), until);
    let sink = spawn_ros2(&config, &robot_id, FrameIds::default(), output.subscribe())?;
    let arrivals = tokio::spawn(async move {
        let (received, seqs) = (
            messages.await.unwrap_or_default(),
            seqs.await.unwrap_or_default(),
        );
        dds_probe::arrivals(&received, &seqs)
    });
    Ok((arrivals, sink))
}

/// Wheel odometry at the odometry rate until `end`: the true path, stamped when read, with a
/// covariance growing 1 % of the distance (m² per m).
async fn odometry(wheels: SynthRobot, feed: mpsc::Sender<OdomPose>, clock: Clock, end: Instant) {
    let period = Duration::from_secs_f64(1.0 / clock.opts.odom_rate_hz);
    let mut tick = tokio::time::interval_at(clock.go.into(), period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let speed = SynthParams::default().speed_m_s;
    while Instant::now() < end {
        tick.tick().await;
        let t_ns = now_ns();
        let t = ns_to_s(t_ns - clock.start_ns);
        let d = (speed * t).abs();
        let var = 1e-6 + 1e-2 * d;
        let sample = OdomPose {
            t_s: ns_to_s(t_ns),
            pose: wheels.truth_at(t),
            cov: Matrix3::from_diagonal(&nalgebra::Vector3::new(var, var, 1e-6 + 1e-3 * d)),
        };
        if feed.send(sample).await.is_err() {
            return;
        }
    }
}

/// Reads every datagram on `socket` until `until`.
fn receive(socket: UdpSocket, until: Instant) -> JoinHandle<Vec<Arrival>> {
    tokio::spawn(async move {
        let mut out = Vec::new();
        let mut buf = vec![0u8; 8192];
        while let Ok(Ok(n)) = tokio::time::timeout_at(until.into(), socket.recv(&mut buf)).await {
            let at_ns = now_ns();
            if let Ok(g) = serde_json::from_slice::<Gram>(&buf[..n]) {
                out.push(Arrival {
                    at_ns,
                    stamp_ns: g.stamp_ns,
                    seq: g.seq,
                });
            }
        }
        out
    })
}

/// Every new server pose the link receives until `until`: (seq, host clock UNIX ns).
fn watch_poses(
    mut poses: tokio::sync::watch::Receiver<Option<pb::PoseEstimate>>,
    until: Instant,
) -> JoinHandle<Vec<(u64, i64)>> {
    tokio::spawn(async move {
        let mut out: Vec<(u64, i64)> = Vec::new();
        while let Ok(Ok(())) = tokio::time::timeout_at(until.into(), poses.changed()).await {
            let at = now_ns();
            let seq = poses.borrow_and_update().as_ref().map(|p| p.seq);
            if let Some(seq) = seq.filter(|s| out.last().is_none_or(|l| l.0 < *s)) {
                out.push((seq, at));
            }
        }
        out
    })
}

fn summarize(opts: &UdpOptions, go_ns: i64, recorded: &[Recorded]) -> UdpRow {
    let warm_ns = go_ns + s_to_ns(WARM_UP_S);
    let warm_seq = (WARM_UP_S * FRAME_RATE_HZ) as u64;
    let nominal_ms = 1e3 / opts.odom_rate_hz;
    let (mut to_udp, mut to_link, mut jitter, mut added) = (vec![], vec![], vec![], vec![]);
    let mut datagrams = 0;
    for (i, (arrivals, link_poses)) in recorded.iter().enumerate() {
        let phase_ns = s_to_ns(i as f64 / opts.robots as f64 / FRAME_RATE_HZ);
        let capture = |seq: u64| go_ns + phase_ns + s_to_ns(seq as f64 / FRAME_RATE_HZ);
        let late: Vec<Arrival> = arrivals
            .iter()
            .copied()
            .filter(|a| a.at_ns >= warm_ns)
            .collect();
        datagrams += late.len();
        for (seq, at) in first_arrivals(&late) {
            if seq > warm_seq {
                to_udp.push(ns_to_s(at - capture(seq)) * 1e3);
            }
        }
        for &(seq, at) in link_poses.iter().filter(|(s, _)| *s > warm_seq) {
            to_link.push(ns_to_s(at - capture(seq)) * 1e3);
        }
        let at: Vec<i64> = late.iter().map(|a| a.at_ns).collect();
        jitter.extend(jitter_ms(&at, nominal_ms));
        added.extend(late.windows(2).map(|w| {
            let got = ns_to_s(w[1].at_ns - w[0].at_ns);
            let stamped = ns_to_s(w[1].stamp_ns - w[0].stamp_ns);
            (got - stamped).abs() * 1e3
        }));
    }
    let offered = opts.robots as f64 * (opts.seconds - WARM_UP_S) * opts.odom_rate_hz;
    UdpRow {
        transport: opts.transport,
        robots: opts.robots,
        odom_rate_hz: opts.odom_rate_hz,
        datagrams,
        received_share: datagrams as f64 / offered,
        poses: to_udp.len(),
        capture_to_robot_ms: percentiles(to_udp),
        capture_to_server_pose_ms: percentiles(to_link),
        jitter_ms: percentiles(jitter),
        added_jitter_ms: percentiles(added),
        edge_cores: 0.0,
        server_cores: 0.0,
        other_cores: 0.0,
    }
}
