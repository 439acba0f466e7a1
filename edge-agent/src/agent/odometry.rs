//! Where a robot's wheel odometry comes from: a recorded CSV file, or the
//! robot's own software live over UDP (or ROS 2 `nav_msgs/Odometry`, which
//! `pose_out::ros2` feeds in through [`LiveOdometry::fed`]).
//!
//! Both speak the same line: `t_s,x,y,theta,var_x,var_y,var_theta` — the
//! capture-clock time (UNIX-epoch seconds), the cumulative pose in the
//! odometry frame (m, m, rad) and the variances of its three components
//! (m², m², rad²). Live, each UDP datagram carries one or more such lines.
//! The agent interpolates the pose at each frame's capture time.

use std::collections::VecDeque;
use std::net::SocketAddr;
use std::path::Path;
use std::sync::{Arc, Mutex};

/// One cumulative odometry sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdomSample {
    /// Time, UNIX-epoch seconds (the camera's clock).
    pub t_s: f64,
    /// Pose in the odometry frame (x m, y m, θ rad).
    pub pose: [f64; 3],
    /// Variances of x, y, θ.
    pub var: [f64; 3],
}

/// Odometry at time `t_s`: linear between the samples around it (the
/// heading along the shorter arc), clamped to the first and last samples.
pub fn odometry_at(samples: &[OdomSample], t_s: f64) -> OdomSample {
    let k = samples.partition_point(|s| s.t_s <= t_s);
    if k == 0 {
        return samples[0];
    }
    if k == samples.len() {
        return samples[k - 1];
    }
    let (a, b) = (samples[k - 1], samples[k]);
    let f = (t_s - a.t_s) / (b.t_s - a.t_s);
    let lerp = |x: f64, y: f64| x + f * (y - x);
    let dtheta = asterism_model::wrap_angle(b.pose[2] - a.pose[2]);
    OdomSample {
        t_s,
        pose: [
            lerp(a.pose[0], b.pose[0]),
            lerp(a.pose[1], b.pose[1]),
            a.pose[2] + f * dtheta,
        ],
        var: [
            lerp(a.var[0], b.var[0]),
            lerp(a.var[1], b.var[1]),
            lerp(a.var[2], b.var[2]),
        ],
    }
}

/// Samples the live source keeps: 10 s at 50 Hz.
pub const LIVE_HISTORY: usize = 500;
/// A frame newer than the newest live sample by more than this (s) has no
/// odometry: the robot's software has stopped sending.
pub const LIVE_STALE_S: f64 = 0.5;
/// Largest UDP datagram read, bytes.
const MAX_DATAGRAM: usize = 4096;

/// Parses one odometry line; the error says what is wrong with it.
pub fn parse_odometry_line(line: &str) -> Result<OdomSample, String> {
    let v: Vec<f64> = line
        .split(',')
        .map(|f| f.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("{e}"))?;
    if v.len() != 7 || !v.iter().all(|x| x.is_finite()) {
        return Err(format!(
            "expected 7 finite numbers t_s,x,y,theta,var_x,var_y,var_theta, got {}",
            v.len()
        ));
    }
    if v[4..].iter().any(|var| *var < 0.0) {
        return Err("variances must be ≥ 0".into());
    }
    Ok(OdomSample {
        t_s: v[0],
        pose: [v[1], v[2], v[3]],
        var: [v[4], v[5], v[6]],
    })
}

/// A source of cumulative odometry.
#[derive(Debug, Clone)]
pub enum OdometrySource {
    /// A whole recording, interpolated (and clamped at its ends).
    Recorded(Vec<OdomSample>),
    /// The latest samples from the robot's software.
    Live(LiveOdometry),
}

impl OdometrySource {
    /// The odometry at capture time `t_s`, or `None` when there is none for
    /// it (no live sample yet, or the live feed has gone stale).
    pub fn at(&self, t_s: f64) -> Option<OdomSample> {
        match self {
            Self::Recorded(samples) => (!samples.is_empty()).then(|| odometry_at(samples, t_s)),
            Self::Live(live) => live.at(t_s),
        }
    }
}

/// Odometry received over UDP; a cheap handle on the shared history.
#[derive(Debug, Clone)]
pub struct LiveOdometry {
    history: Arc<Mutex<VecDeque<OdomSample>>>,
    local: SocketAddr,
    /// Every accepted sample, as it arrives (for the robot-side pose output).
    arrivals: tokio::sync::broadcast::Sender<OdomSample>,
}

impl LiveOdometry {
    /// Binds `addr` and receives odometry datagrams in a background task
    /// until the process ends. Lines that do not parse, or whose time does
    /// not increase, are dropped with a warning.
    pub async fn bind(addr: SocketAddr) -> anyhow::Result<Self> {
        let socket = tokio::net::UdpSocket::bind(addr)
            .await
            .map_err(|e| anyhow::anyhow!("odometry.udp {addr}: {e}"))?;
        let local = socket.local_addr()?;
        let history = Arc::new(Mutex::new(VecDeque::with_capacity(LIVE_HISTORY)));
        let shared = Arc::clone(&history);
        let (arrivals, _) = tokio::sync::broadcast::channel(LIVE_HISTORY);
        let announce = arrivals.clone();
        tokio::spawn(receive_lines(
            socket,
            "odometry socket",
            move |line, from| {
                if let Some(sample) = push(&shared, line, from) {
                    let _ = announce.send(sample);
                }
            },
        ));
        tracing::info!(%local, "listening for odometry");
        Ok(Self {
            history,
            local,
            arrivals,
        })
    }

    /// A live source that its caller feeds (the robot's ROS 2 `/odom`): the handle, and the feed
    /// that pushes each sample into it (same history, same checks as UDP lines). It has no
    /// socket: its [`Self::local_addr`] is `0.0.0.0:0`.
    pub fn fed() -> (Self, OdometryFeed) {
        let history = Arc::new(Mutex::new(VecDeque::with_capacity(LIVE_HISTORY)));
        let (arrivals, _) = tokio::sync::broadcast::channel(LIVE_HISTORY);
        let feed = OdometryFeed {
            history: Arc::clone(&history),
            arrivals: arrivals.clone(),
        };
        let live = Self {
            history,
            local: SocketAddr::from(([0, 0, 0, 0], 0)),
            arrivals,
        };
        (live, feed)
    }

    /// Every sample accepted from now on, in arrival order (a receiver more than
    /// [`LIVE_HISTORY`] samples behind is told it lagged).
    pub fn subscribe(&self) -> tokio::sync::broadcast::Receiver<OdomSample> {
        self.arrivals.subscribe()
    }

    /// The bound address (useful with port 0).
    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }

    /// The odometry at `t_s`, interpolated between the kept samples; `None`
    /// before the first sample or when `t_s` is past the newest by more than
    /// [`LIVE_STALE_S`].
    pub fn at(&self, t_s: f64) -> Option<OdomSample> {
        let mut history = self.history.lock().unwrap_or_else(|p| p.into_inner());
        if t_s - history.back()?.t_s > LIVE_STALE_S {
            return None;
        }
        Some(odometry_at(history.make_contiguous(), t_s))
    }
}

/// Adds one received line to the history; returns the sample when it was accepted.
fn push(history: &Mutex<VecDeque<OdomSample>>, line: &str, from: SocketAddr) -> Option<OdomSample> {
    let sample = match parse_odometry_line(line) {
        Ok(s) => s,
        Err(reason) => {
            tracing::warn!(%from, line, reason, "odometry line dropped");
            return None;
        }
    };
    if !accept(history, sample) {
        tracing::warn!(%from, t_s = sample.t_s, "odometry line dropped: time does not increase");
        return None;
    }
    Some(sample)
}

/// Adds one sample to the history unless its time does not increase (then false).
fn accept(history: &Mutex<VecDeque<OdomSample>>, sample: OdomSample) -> bool {
    push_newer(history, sample, |s| s.t_s, LIVE_HISTORY)
}

/// Hands every non-empty line of every datagram `socket` receives to `each` (with the sender),
/// forever; receive errors are logged (`what` names the socket) and the loop goes on. Shared by
/// every live UDP source (odometry, IMU).
pub(crate) async fn receive_lines(
    socket: tokio::net::UdpSocket,
    what: &'static str,
    mut each: impl FnMut(&str, SocketAddr),
) {
    let mut buf = vec![0u8; MAX_DATAGRAM];
    loop {
        let (n, from) = match socket.recv_from(&mut buf).await {
            Ok(r) => r,
            Err(e) => {
                tracing::warn!(error = %e, "{what}");
                continue;
            }
        };
        let text = String::from_utf8_lossy(&buf[..n]);
        for line in text.lines().map(str::trim).filter(|l| !l.is_empty()) {
            each(line, from);
        }
    }
}

/// Appends `sample` to a history of at most `cap` samples in increasing time (`t_s` reads a
/// sample's time, s), dropping the oldest when full; false (nothing added) when its time does not
/// increase. Shared by every live source (odometry, IMU).
pub(crate) fn push_newer<T>(
    history: &Mutex<VecDeque<T>>,
    sample: T,
    t_s: fn(&T) -> f64,
    cap: usize,
) -> bool {
    let mut h = history.lock().unwrap_or_else(|p| p.into_inner());
    if h.back().is_some_and(|last| t_s(&sample) <= t_s(last)) {
        return false;
    }
    if h.len() == cap {
        h.pop_front();
    }
    h.push_back(sample);
    true
}

/// The sending side of a live source that is fed sample by sample ([`LiveOdometry::fed`]).
#[derive(Debug)]
pub struct OdometryFeed {
    history: Arc<Mutex<VecDeque<OdomSample>>>,
    arrivals: tokio::sync::broadcast::Sender<OdomSample>,
}

impl OdometryFeed {
    /// Adds one sample and announces it; false (nothing added) when its time does not
    /// increase.
    pub fn push(&self, sample: OdomSample) -> bool {
        if !accept(&self.history, sample) {
            return false;
        }
        let _ = self.arrivals.send(sample);
        true
    }

    /// Whether every [`LiveOdometry`] handle of this source is gone.
    pub fn is_closed(&self) -> bool {
        Arc::strong_count(&self.history) == 1
    }
}

/// Reads a whole recording (see the module doc for the line format; a
/// `t_s,…` header and `#` comments are skipped). Errors name the file and line.
pub fn read_odometry(path: &Path) -> anyhow::Result<Vec<OdomSample>> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| anyhow::anyhow!("odometry {}: {e}", path.display()))?;
    let mut out: Vec<OdomSample> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') || line.starts_with("t_s") {
            continue;
        }
        let s = parse_odometry_line(line)
            .map_err(|e| anyhow::anyhow!("odometry {} line {}: {e}", path.display(), i + 1))?;
        anyhow::ensure!(
            out.last().is_none_or(|p| s.t_s > p.t_s),
            "odometry {} line {}: times must increase",
            path.display(),
            i + 1
        );
        out.push(s);
    }
    anyhow::ensure!(!out.is_empty(), "odometry {}: no samples", path.display());
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(t: f64, x: f64, th: f64) -> OdomSample {
        OdomSample {
            t_s: t,
            pose: [x, 0.0, th],
            var: [t, 0.0, 0.0],
        }
    }

    #[test]
    fn odometry_interpolates_and_clamps() {
        let samples = [s(1.0, 0.0, 3.0), s(2.0, 1.0, -3.0)];
        let mid = odometry_at(&samples, 1.5);
        assert!((mid.pose[0] - 0.5).abs() < 1e-12 && (mid.var[0] - 1.5).abs() < 1e-12);
        // 3.0 → −3.0 rad is 0.283 rad the short way round, through π.
        let expected = 3.0 + 0.5 * (2.0 * std::f64::consts::PI - 6.0);
        assert!((mid.pose[2] - expected).abs() < 1e-12, "{}", mid.pose[2]);
        assert_eq!(odometry_at(&samples, 0.0).pose, samples[0].pose);
        assert_eq!(odometry_at(&samples, 9.0).pose, samples[1].pose);
    }

    #[tokio::test]
    async fn live_odometry_interpolates_drops_bad_lines_and_goes_stale() {
        let live = LiveOdometry::bind("127.0.0.1:0".parse().unwrap())
            .await
            .unwrap();
        assert!(live.at(100.0).is_none(), "nothing received yet");
        let tx = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let to = live.local_addr();
        tx.send_to(b"100.0,0,0,0,0.001,0.001,0.0001\nnot,a,line\n", to)
            .await
            .unwrap();
        tx.send_to(b"99.0,5,5,0,0,0,0", to).await.unwrap(); // older: dropped
        tx.send_to(b"100.2,0.4,0,0.2,0.003,0.001,0.0002", to)
            .await
            .unwrap();
        let mut mid = None;
        for _ in 0..100 {
            tokio::time::sleep(std::time::Duration::from_millis(5)).await;
            mid = live.at(100.1).filter(|s| s.pose[0] > 0.0);
            if mid.is_some() {
                break;
            }
        }
        let mid = mid.expect("samples arrive");
        assert!((mid.pose[0] - 0.2).abs() < 1e-12 && (mid.pose[2] - 0.1).abs() < 1e-12);
        assert!((mid.var[0] - 0.002).abs() < 1e-12);
        assert!(live.at(100.2 + LIVE_STALE_S + 0.01).is_none(), "stale");
    }

    #[test]
    fn lines_name_what_is_wrong() {
        assert!(
            parse_odometry_line("1,2,3")
                .unwrap_err()
                .contains("7 finite")
        );
        assert!(
            parse_odometry_line("1,0,0,0,-1,0,0")
                .unwrap_err()
                .contains("≥ 0")
        );
        assert!(parse_odometry_line("1,0,0,x,0,0,0").is_err());
    }

    #[test]
    fn bad_odometry_files_name_the_line() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("odometry.csv");
        std::fs::write(
            &p,
            "t_s,x,y,theta,var_x,var_y,var_theta\n1,0,0,0,0,0,0\n2,0,0,zero,0,0,0\n",
        )
        .unwrap();
        let e = read_odometry(&p).unwrap_err().to_string();
        assert!(e.contains("line 3"), "{e}");
        std::fs::write(&p, "1,0,0,0,0,0,0\n1,0,0,0,0,0,0\n").unwrap();
        assert!(
            read_odometry(&p)
                .unwrap_err()
                .to_string()
                .contains("increase")
        );
        std::fs::write(&p, "# only a comment\n").unwrap();
        assert!(
            read_odometry(&p)
                .unwrap_err()
                .to_string()
                .contains("no samples")
        );
        std::fs::write(&p, "1,0,0,0,0,0\n").unwrap();
        assert!(
            read_odometry(&p)
                .unwrap_err()
                .to_string()
                .contains("7 finite")
        );
    }
}
