//! `asterism bench robot-pose`: the robot's own pose as the edge publishes it (`pose_out`).
//!
//! 1. **Extrapolated against raw** ([`drive::extrapolation`]): the rendered ABCBA wheelchair driven
//!    at about 1 m/s; RMS position error of the robot-side pose against the truth at every output
//!    instant, beside the newest raw server answer held until the next (zero-order hold).
//! 2. **Link loss** ([`drive::link_loss`]): the server's answers withheld for 10 s of driving; the
//!    robot-side pose's error after 2 s and 10 s against its own σ.
//! 3. **Capture to robot over UDP and DDS** ([`udp_fleet::run`]): N synthetic robots with the edge's
//!    link, pose output and a UDP or ROS 2 sink each; capture stamp → datagram at a plain socket
//!    or message at a DDS subscriber of its own ([`dds_probe`]), and the output's jitter at the
//!    odometry rate.

pub mod dds_probe;
pub mod drive;
pub mod udp_fleet;

use std::path::PathBuf;

use anyhow::Context;
use asterism_model::Pose2;
use serde::Serialize;

use drive::{ExtrapolationRow, LossRow};
use udp_fleet::{Arrival, Transport, UdpOptions, UdpRow};

/// Target: capture → robot p99 at 100 robots, ms.
pub const TARGET_P99_MS: f64 = 15.0;
/// Target: output jitter p99, ms.
pub const TARGET_JITTER_MS: f64 = 2.0;

/// What to run.
#[derive(Debug, Clone)]
pub struct RobotPoseOptions {
    /// The `asterism` executable (the UDP part's server runs as its child).
    pub exe: PathBuf,
    /// Robot speed of the rendered drives, m/s.
    pub speed_m_per_s: f64,
    /// Link losses, each from a later point of the path.
    pub outages: usize,
    /// Robot counts of the capture-to-robot part, one run each per transport.
    pub robots: Vec<usize>,
    /// Transports of the capture-to-robot part, in the order run.
    pub transports: Vec<Transport>,
    /// Odometry rate of the UDP part, Hz.
    pub odom_rate_hz: f64,
    /// Seconds of streaming per UDP run.
    pub seconds: f64,
    /// Write the report as JSON here.
    pub json: Option<PathBuf>,
}

/// The report.
#[derive(Debug, Serialize)]
pub struct RobotPoseReport {
    pub machine: String,
    pub command: String,
    pub extrapolation: ExtrapolationRow,
    pub link_loss: Vec<LossRow>,
    pub capture_to_robot: Vec<UdpRow>,
}

/// Runs the three parts, prints the tables, writes the JSON.
pub async fn run(opts: &RobotPoseOptions) -> anyhow::Result<RobotPoseReport> {
    anyhow::ensure!(
        opts.speed_m_per_s > 0.0 && opts.speed_m_per_s <= 2.0,
        "--speed must be in (0, 2] m/s"
    );
    anyhow::ensure!(
        (1..=5).contains(&opts.outages),
        "--outages must be in 1..=5"
    );
    anyhow::ensure!(
        opts.robots.iter().all(|n| (1..=1000).contains(n)),
        "--robots must be in 1..=1000"
    );
    anyhow::ensure!(
        opts.odom_rate_hz >= 10.0 && opts.odom_rate_hz <= 1000.0,
        "--odom-rate must be in [10, 1000] Hz"
    );
    anyhow::ensure!(
        opts.seconds > 2.0 && opts.seconds <= 600.0,
        "--seconds must be in (2, 600]"
    );
    anyhow::ensure!(
        !opts.transports.is_empty() || opts.robots.is_empty(),
        "--transports must name udp, dds or both"
    );
    // The capture-to-robot runs first: they are timed, and the drives' figures do not depend on
    // the load.
    let mut capture_to_robot = Vec::new();
    for &robots in &opts.robots {
        for &transport in &opts.transports {
            let o = UdpOptions {
                transport,
                exe: opts.exe.clone(),
                robots,
                odom_rate_hz: opts.odom_rate_hz,
                seconds: opts.seconds,
            };
            capture_to_robot.push(udp_fleet::run(&o).await?);
        }
    }
    let extrapolation = drive::extrapolation(opts.speed_m_per_s, 44).await?;
    let mut link_loss = Vec::new();
    for i in 0..opts.outages {
        let from_s = 4.0 + 2.5 * i as f64;
        link_loss.push(
            drive::link_loss(opts.speed_m_per_s, 44 + i as u64, from_s, &[0.0, 2.0, 10.0]).await?,
        );
    }
    let report = RobotPoseReport {
        machine: crate::bench::fleet::machine(),
        command: std::env::args().collect::<Vec<_>>().join(" "),
        extrapolation,
        link_loss,
        capture_to_robot,
    };
    println!("{}", tables(&report));
    if let Some(path) = &opts.json {
        std::fs::write(path, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(report)
}

/// The Markdown tables.
pub fn tables(r: &RobotPoseReport) -> String {
    let e = &r.extrapolation;
    let mut t = format!(
        "Extrapolated against raw (ABCBA at {} m/s, no pauses; mean {:.2} m/s with the turns)\n\n\
         | instants | output instants | robot-side RMS (cm) | raw held RMS (cm) | raw / robot-side |\n\
         |---|---:|---:|---:|---:|\n",
        e.speed_m_per_s, e.mean_speed_m_per_s,
    );
    for (name, c) in [
        ("driving (≥ 90 % of the speed)", &e.driving),
        ("whole drive", &e.whole),
    ] {
        t.push_str(&format!(
            "| {name} | {} | {:.2} | {:.2} | ×{:.2} |\n",
            c.instants,
            c.extrapolated_rms_m * 100.0,
            c.held_rms_m * 100.0,
            c.ratio,
        ));
    }
    t.push('\n');
    t.push_str(
        "Link loss (the server's answers withheld)\n\n\
         | seed | from (s) | after (s) | status | error (cm) | σ (cm) | error / σ |\n\
         |---:|---:|---:|---|---:|---:|---:|\n",
    );
    for row in &r.link_loss {
        for p in &row.points {
            t.push_str(&format!(
                "| {} | {:.1} | {:.2} | {} | {:.2} | {:.2} | {:.2} |\n",
                row.seed,
                row.from_s,
                p.after_s,
                p.status,
                p.error_m * 100.0,
                p.sigma_m * 100.0,
                p.ratio
            ));
        }
    }
    t.push_str(&capture_table(&r.capture_to_robot));
    t.push_str(&format!("\nmachine: {}\n", r.machine));
    t
}

fn capture_table(rows: &[UdpRow]) -> String {
    let mut t = String::from(
        "\nCapture to robot\n\n\
         | transport | robots | odometry (Hz) | messages | received | capture → server pose at the edge p50 / p99 (ms) | capture → robot p50 / p99 / max (ms) | jitter p50 / p99 (ms) | added by the output p99 (ms) | cores: edge / server / others | p99 < 15 ms | jitter p99 < 2 ms |\n\
         |---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---|\n",
    );
    let met = |ok: bool| if ok { "met" } else { "**missed**" };
    for u in rows {
        t.push_str(&format!(
            "| {} | {} | {:.0} | {} | {:.1} % | {:.2} / {:.2} | {:.2} / {:.2} / {:.1} | {:.2} / {:.2} | {:.2} | {:.2} / {:.2} / {:.2} | {} | {} |\n",
            u.transport.name(),
            u.robots,
            u.odom_rate_hz,
            u.datagrams,
            u.received_share * 100.0,
            u.capture_to_server_pose_ms.p50,
            u.capture_to_server_pose_ms.p99,
            u.capture_to_robot_ms.p50,
            u.capture_to_robot_ms.p99,
            u.capture_to_robot_ms.max,
            u.jitter_ms.p50,
            u.jitter_ms.p99,
            u.added_jitter_ms.p99,
            u.edge_cores,
            u.server_cores,
            u.other_cores,
            met(u.capture_to_robot_ms.p99 < TARGET_P99_MS),
            met(u.jitter_ms.p99 < TARGET_JITTER_MS),
        ));
    }
    t
}

/// Root mean square of `v` (NaN when empty).
pub fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

/// |interval − `nominal_ms`| for each pair of consecutive times `at` (UNIX ns), ms.
pub fn jitter_ms(at: &[i64], nominal_ms: f64) -> Vec<f64> {
    at.windows(2)
        .map(|w| ((w[1] - w[0]) as f64 / 1e6 - nominal_ms).abs())
        .collect()
}

/// The first arrival of each server pose (seq ≥ 1) in `arrivals`: (seq, UNIX ns), in order.
pub fn first_arrivals(arrivals: &[Arrival]) -> Vec<(u64, i64)> {
    let mut out: Vec<(u64, i64)> = Vec::new();
    for a in arrivals.iter().filter(|a| a.seq > 0) {
        if out.last().is_none_or(|l| a.seq > l.0) {
            out.push((a.seq, a.at_ns));
        }
    }
    out
}

/// CPU time the whole machine spent busy (user, nice, system, irq, softirq) from the first line
/// of `/proc/stat`, s (100 ticks a second).
pub fn machine_busy_s(stat: &str) -> Option<f64> {
    let line = stat.lines().next()?.strip_prefix("cpu ")?;
    let ticks: Vec<u64> = line
        .split_whitespace()
        .map(str::parse)
        .collect::<Result<_, _>>()
        .ok()?;
    let busy = [0, 1, 2, 5, 6]
        .iter()
        .map(|&i| ticks.get(i))
        .sum::<Option<u64>>()?;
    Some(busy as f64 / 100.0)
}

/// The simulator's truth at each capture stamp, in stamp order: (UNIX s, pose, forward speed m/s).
#[derive(Debug, Clone, Default)]
pub struct Truths(Vec<(f64, Pose2, f64)>);

impl Truths {
    /// Appends the truth at `stamp_s` (UNIX s, after every earlier one) and the true forward
    /// speed then (m/s).
    pub fn push(&mut self, stamp_s: f64, truth: Pose2, speed_m_per_s: f64) {
        self.0.push((stamp_s, truth, speed_m_per_s));
    }

    /// The truth and the forward speed (m/s) at `stamp_s` (UNIX s) when a sample lies within
    /// 1 ms of it.
    pub fn at(&self, stamp_s: f64) -> Option<(Pose2, f64)> {
        let i = self.0.partition_point(|s| s.0 < stamp_s);
        [i.checked_sub(1), Some(i)]
            .into_iter()
            .flatten()
            .filter_map(|k| self.0.get(k))
            .filter(|s| (s.0 - stamp_s).abs() <= 1e-3)
            .min_by(|a, b| (a.0 - stamp_s).abs().total_cmp(&(b.0 - stamp_s).abs()))
            .map(|s| (s.1, s.2))
    }

    /// The last stamp, UNIX s.
    pub fn last_s(&self) -> Option<f64> {
        self.0.last().map(|s| s.0)
    }

    /// Path length over time, m/s (0 with fewer than two samples).
    pub fn mean_speed(&self) -> f64 {
        let (Some(a), Some(b)) = (self.0.first(), self.0.last()) else {
            return 0.0;
        };
        let length: f64 = self
            .0
            .windows(2)
            .map(|w| (w[1].1.x - w[0].1.x).hypot(w[1].1.y - w[0].1.y))
            .sum();
        if b.0 > a.0 { length / (b.0 - a.0) } else { 0.0 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rms_of_three_four_is_its_quadratic_mean() {
        assert!((rms(&[3.0, 4.0]) - 12.5f64.sqrt()).abs() < 1e-12);
        assert!(rms(&[]).is_nan());
    }

    #[test]
    fn jitter_is_the_distance_of_each_interval_from_the_nominal() {
        // 10 ms nominal: intervals of 10, 12 and 7 ms.
        let at = [0, 10_000_000, 22_000_000, 29_000_000];
        let j = jitter_ms(&at, 10.0);
        assert_eq!(j.len(), 3);
        for (got, want) in j.iter().zip([0.0, 2.0, 3.0]) {
            assert!((got - want).abs() < 1e-9, "{j:?}");
        }
        assert!(jitter_ms(&[5], 10.0).is_empty());
    }

    #[test]
    fn the_machine_is_busy_for_everything_but_idle_iowait_and_steal() {
        let stat = "cpu  1000 20 300 5000 40 6 70 800 0 0\ncpu0 1 2 3 4 5 6 7 8 0 0\n";
        assert_eq!(machine_busy_s(stat), Some(13.96));
        assert_eq!(machine_busy_s("cpu0 1 2 3"), None);
        assert_eq!(machine_busy_s("cpu  1 2"), None);
    }

    #[test]
    fn first_arrivals_keep_the_first_datagram_of_each_server_pose() {
        let a = |at_ns, seq| Arrival {
            at_ns,
            stamp_ns: at_ns,
            seq,
        };
        let got = first_arrivals(&[a(1, 0), a(2, 3), a(3, 3), a(4, 5), a(5, 4), a(6, 6)]);
        assert_eq!(got, vec![(3, 2), (5, 4), (6, 6)]);
    }

    #[test]
    fn the_truth_is_found_at_its_stamp_only() {
        let mut t = Truths::default();
        for k in 0..4 {
            t.push(
                100.0 + k as f64 / 30.0,
                Pose2::new(k as f64, 0.0, 0.0),
                30.0,
            );
        }
        assert_eq!(t.at(100.0 + 2.0 / 30.0 + 1e-7).map(|p| p.0.x), Some(2.0));
        assert_eq!(t.at(100.0 + 1.0 / 30.0 - 1e-7).map(|p| p.0.x), Some(1.0));
        assert!(t.at(100.02).is_none() && t.at(99.0).is_none() && t.at(101.0).is_none());
        // 3 m in 0.1 s.
        assert!((t.mean_speed() - 30.0).abs() < 1e-9);
        assert!(t.last_s().is_some_and(|l| (l - 100.1).abs() < 1e-9));
    }
}
