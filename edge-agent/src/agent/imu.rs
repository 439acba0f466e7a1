//! IMU tilt compensation: the robot's roll and pitch at each exposure, from an IMU, rotate the
//! frame's LED bearings from the (rocking) base frame into the gravity-levelled frame before they
//! are sent, so the robot's rocking no longer moves its fixes. The server's learned camera tilt
//! and the declared calibration stay for the fixed mount error; the rocking σ a robot declares
//! (`[mounting] rocking_sigma_deg`) should then be what is left after compensation (the IMU's
//! noise and latency), not the rocking itself.
//!
//! # Convention (REP-103)
//!
//! Roll and pitch are the orientation of `base_link` in a gravity-aligned frame as
//! `sensor_msgs/Imu` gives it, `R = Rz(yaw) Ry(pitch) Rx(roll)`: roll turns about the robot's x
//! (forward) axis, positive raising its left side; pitch turns about y (left), positive tipping
//! its top forward (nose down). A base-frame bearing `b` is levelled as
//! `Ry(pitch) Rx(roll) b`; the heading is the filter's and is left alone.
//!
//! # Lines
//!
//! `t_s,roll_rad,pitch_rad`: a UNIX-epoch time (s) and the two angles (rad, |·| ≤ 0.5), one sample
//! per line, several lines per datagram allowed, times increasing (as the odometry's lines).

use std::collections::VecDeque;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};

use nalgebra::{Rotation3, Vector3};

/// Samples kept for interpolation (10 s at 50 Hz).
pub const IMU_HISTORY: usize = 500;
/// Largest |roll| or |pitch| accepted, rad (29°): beyond it the robot is tipping over, not rocking.
pub const MAX_TILT_RAD: f64 = 0.5;

/// One IMU reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// When it was measured, UNIX-epoch s (the camera's clock).
    pub t_s: f64,
    /// Roll about base x, rad.
    pub roll_rad: f64,
    /// Pitch about base y, rad.
    pub pitch_rad: f64,
}

/// Parses `t_s,roll_rad,pitch_rad`; the error names the field.
pub fn parse_imu_line(line: &str) -> Result<ImuSample, String> {
    let fields: Vec<&str> = line.split(',').map(str::trim).collect();
    if fields.len() != 3 {
        return Err(format!(
            "expected 3 fields t_s,roll_rad,pitch_rad, got {}",
            fields.len()
        ));
    }
    let mut v = [0.0; 3];
    for (i, (name, text)) in ["t_s", "roll_rad", "pitch_rad"]
        .iter()
        .zip(&fields)
        .enumerate()
    {
        v[i] = text
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| format!("{name} must be a finite number, got {text:?}"))?;
    }
    if v[0] <= 0.0 {
        return Err(format!("t_s must be a UNIX-epoch time, got {}", v[0]));
    }
    for (name, x) in [("roll_rad", v[1]), ("pitch_rad", v[2])] {
        if x.abs() > MAX_TILT_RAD {
            return Err(format!(
                "{name} must be within ±{MAX_TILT_RAD} rad, got {x}"
            ));
        }
    }
    Ok(ImuSample {
        t_s: v[0],
        roll_rad: v[1],
        pitch_rad: v[2],
    })
}

/// `b` (base frame) in the gravity-levelled frame of a base tilted by `roll`, `pitch` (rad):
/// `Ry(pitch) Rx(roll) b`.
pub fn level_bearing(b: &Vector3<f64>, roll_rad: f64, pitch_rad: f64) -> Vector3<f64> {
    let r = Rotation3::from_axis_angle(&Vector3::y_axis(), pitch_rad)
        * Rotation3::from_axis_angle(&Vector3::x_axis(), roll_rad);
    r * b
}

/// The tilt at `t_s` from samples in increasing time: interpolated between the two around it,
/// the newest held for at most `max_age_s` after it (an IMU's latency); `None` before the first
/// sample or past the newest by more than `max_age_s`.
pub fn tilt_at(samples: &VecDeque<ImuSample>, t_s: f64, max_age_s: f64) -> Option<(f64, f64)> {
    let first = samples.front()?;
    let last = samples.back()?;
    if t_s < first.t_s || t_s > last.t_s + max_age_s {
        return None;
    }
    if t_s >= last.t_s {
        return Some((last.roll_rad, last.pitch_rad));
    }
    // the first sample after t_s
    let k = samples.partition_point(|s| s.t_s <= t_s);
    let (a, b) = (&samples[k - 1], &samples[k]);
    let w = (t_s - a.t_s) / (b.t_s - a.t_s);
    Some((
        a.roll_rad + w * (b.roll_rad - a.roll_rad),
        a.pitch_rad + w * (b.pitch_rad - a.pitch_rad),
    ))
}

/// IMU readings received over UDP (`[imu] udp`); a cheap handle on the shared history.
#[derive(Debug, Clone)]
pub struct LiveImu {
    history: Arc<Mutex<VecDeque<ImuSample>>>,
    local: SocketAddr,
    max_age_s: f64,
}

impl LiveImu {
    /// Binds `addr` and receives IMU lines in a background task until the process ends; lines
    /// that do not parse, or whose time does not increase, are dropped with a warning. A reading
    /// holds for `max_age_s` (s) after its time.
    pub async fn bind(addr: SocketAddr, max_age_s: f64) -> anyhow::Result<Self> {
        let socket = tokio::net::UdpSocket::bind(addr)
            .await
            .map_err(|e| anyhow::anyhow!("imu.udp {addr}: {e}"))?;
        let local = socket.local_addr()?;
        let history = Arc::new(Mutex::new(VecDeque::with_capacity(IMU_HISTORY)));
        let shared = Arc::clone(&history);
        tokio::spawn(super::odometry::receive_lines(
            socket,
            "IMU socket",
            move |line, from| {
                push(&shared, line, from);
            },
        ));
        tracing::info!(%local, "listening for IMU roll and pitch");
        Ok(Self {
            history,
            local,
            max_age_s,
        })
    }

    /// A source its caller feeds (the robot's ROS 2 `sensor_msgs/Imu`): the handle and the feed
    /// that pushes each reading into it (the same checks as UDP lines). Its
    /// [`Self::local_addr`] is `0.0.0.0:0`.
    pub fn fed(max_age_s: f64) -> (Self, ImuFeed) {
        let history = Arc::new(Mutex::new(VecDeque::with_capacity(IMU_HISTORY)));
        let feed = ImuFeed {
            history: Arc::clone(&history),
        };
        let live = Self {
            history,
            local: SocketAddr::from(([0, 0, 0, 0], 0)),
            max_age_s,
        };
        (live, feed)
    }

    /// The bound address (useful with port 0).
    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }

    /// Roll and pitch (rad) at `t_s` ([`tilt_at`]).
    pub fn at(&self, t_s: f64) -> Option<(f64, f64)> {
        let history = self.history.lock().unwrap_or_else(|p| p.into_inner());
        tilt_at(&history, t_s, self.max_age_s)
    }
}

/// Adds one received line to the history.
fn push(history: &Mutex<VecDeque<ImuSample>>, line: &str, from: SocketAddr) {
    let sample = match parse_imu_line(line) {
        Ok(s) => s,
        Err(reason) => {
            tracing::warn!(%from, line, reason, "IMU line dropped");
            return;
        }
    };
    if !accept(history, sample) {
        tracing::warn!(%from, t_s = sample.t_s, "IMU line dropped: time does not increase");
    }
}

/// Adds one reading unless its time does not increase (then false).
fn accept(history: &Mutex<VecDeque<ImuSample>>, sample: ImuSample) -> bool {
    super::odometry::push_newer(history, sample, |s| s.t_s, IMU_HISTORY)
}

/// The sending side of an IMU source fed reading by reading ([`LiveImu::fed`]).
#[derive(Debug)]
pub struct ImuFeed {
    history: Arc<Mutex<VecDeque<ImuSample>>>,
}

impl ImuFeed {
    /// Adds one reading; false (nothing added) when its time does not increase.
    pub fn push(&self, sample: ImuSample) -> bool {
        accept(&self.history, sample)
    }

    /// Whether every [`LiveImu`] handle of this source is gone.
    pub fn is_closed(&self) -> bool {
        Arc::strong_count(&self.history) == 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &Vector3<f64>, b: &Vector3<f64>) -> bool {
        (a - b).norm() < 1e-12
    }

    #[test]
    fn levelling_undoes_the_bases_tilt() {
        // Rolled a quarter turn: the base's y axis points up, so a bearing along base y is vertical.
        let q = std::f64::consts::FRAC_PI_2;
        assert!(close(&level_bearing(&Vector3::y(), q, 0.0), &Vector3::z()));
        // Pitched a quarter turn (nose down): the base's z axis lies along the level x axis.
        assert!(close(&level_bearing(&Vector3::z(), 0.0, q), &Vector3::x()));
        // A camera looking straight up on a base pitched by 0.02 rad sees the zenith 0.02 rad
        // behind its axis: the levelled bearing of that zenith is vertical again.
        let a = 0.02f64;
        let seen = Vector3::new(-a.sin(), 0.0, a.cos());
        assert!(close(&level_bearing(&seen, 0.0, a), &Vector3::z()));
        // Roll then pitch, not the other way round: Ry(p) Rx(r) applied to base x.
        let (r, p) = (0.1f64, 0.2f64);
        let want = Vector3::new(p.cos(), 0.0, -p.sin());
        assert!(close(&level_bearing(&Vector3::x(), r, p), &want));
        let want_y = Vector3::new(p.sin() * r.sin(), r.cos(), p.cos() * r.sin());
        assert!(close(&level_bearing(&Vector3::y(), r, p), &want_y));
    }

    #[test]
    fn the_tilt_is_interpolated_and_held_for_the_imus_latency() {
        let samples: VecDeque<ImuSample> = [(10.0, 0.0, 0.02), (10.02, 0.01, -0.02)]
            .iter()
            .map(|&(t_s, roll_rad, pitch_rad)| ImuSample {
                t_s,
                roll_rad,
                pitch_rad,
            })
            .collect();
        let (r, p) = tilt_at(&samples, 10.005, 0.05).unwrap();
        assert!(
            (r - 0.0025).abs() < 1e-12 && (p - 0.01).abs() < 1e-12,
            "{r} {p}"
        );
        assert_eq!(tilt_at(&samples, 10.06, 0.05), Some((0.01, -0.02)));
        assert_eq!(tilt_at(&samples, 10.08, 0.05), None, "stale");
        assert_eq!(tilt_at(&samples, 9.99, 0.05), None, "before the first");
        assert_eq!(tilt_at(&VecDeque::new(), 10.0, 0.05), None);
    }

    #[test]
    fn lines_are_checked_field_by_field() {
        let s = parse_imu_line(" 1800000000.5, 0.01 ,-0.02").unwrap();
        assert_eq!((s.t_s, s.roll_rad, s.pitch_rad), (1.8e9 + 0.5, 0.01, -0.02));
        for (line, field) in [
            ("1,2", "3 fields"),
            ("x,0,0", "t_s"),
            ("1,NaN,0", "roll_rad"),
            ("1,0,0.6", "pitch_rad"),
            ("-1,0,0", "UNIX-epoch"),
        ] {
            let e = parse_imu_line(line).unwrap_err();
            assert!(e.contains(field), "{line}: {e}");
        }
    }

    #[tokio::test]
    async fn readings_arrive_over_udp() {
        // No hold: a time is answered only once a reading at or after it has arrived.
        let imu = LiveImu::bind("127.0.0.1:0".parse().unwrap(), 0.0)
            .await
            .unwrap();
        let tx = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
        tx.send_to(
            b"100.0,0.01,0.0\nnot a line\n100.02,0.03,0.0\n",
            imu.local_addr(),
        )
        .await
        .unwrap();
        tx.send_to(b"100.01,0.5,0.0", imu.local_addr())
            .await
            .unwrap();
        let mut tilt = None;
        for _ in 0..200 {
            tilt = imu.at(100.01);
            if tilt.is_some() {
                break;
            }
            tokio::time::sleep(std::time::Duration::from_millis(5)).await;
        }
        // the out-of-order reading is dropped: halfway between the two good ones
        let (r, _) = tilt.expect("readings arrived");
        assert!((r - 0.02).abs() < 1e-12, "{r}");
    }
}
