//! The recent odometry, so that a server pose that arrives after the odometry has moved on can be
//! matched with the odometry at its own capture stamp.

use std::collections::VecDeque;

use asterism_model::{Pose2, wrap_angle};
use nalgebra::Matrix3;

/// Most samples kept, whatever the time span (100 s at 100 Hz).
pub const MAX_SAMPLES: usize = 10_000;
/// A stamp this close past the newest sample (s) is taken as the newest sample: capture stamps
/// travel as nanoseconds and come back a rounding away from the seconds they started as.
pub const STAMP_TOLERANCE_S: f64 = 1e-6;

/// One cumulative odometry pose of the robot in its odometry frame (`odom → base_link`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdomPose {
    /// Time of validity, UNIX-epoch seconds (the capture clock).
    pub t_s: f64,
    /// Pose in the odometry frame (m, m, rad).
    pub pose: Pose2,
    /// Cumulative covariance of (x, y, θ) since the odometry started (m², m·rad, rad²).
    pub cov: Matrix3<f64>,
}

impl OdomPose {
    /// Whether the time, the pose and the covariance are all finite.
    pub fn is_finite(&self) -> bool {
        self.t_s.is_finite() && self.pose.is_finite() && self.cov.iter().all(|v| v.is_finite())
    }
}

/// Odometry samples in increasing time, bounded in span and count.
#[derive(Debug, Clone)]
pub struct OdomHistory {
    samples: VecDeque<OdomPose>,
    span_s: f64,
}

impl OdomHistory {
    /// A history that keeps `span_s` seconds behind its newest sample (and at most
    /// [`MAX_SAMPLES`]).
    pub fn new(span_s: f64) -> Self {
        Self {
            samples: VecDeque::new(),
            span_s,
        }
    }

    /// The newest sample.
    pub fn newest(&self) -> Option<&OdomPose> {
        self.samples.back()
    }

    /// The oldest sample kept.
    pub fn oldest(&self) -> Option<&OdomPose> {
        self.samples.front()
    }

    /// Forgets every sample (after an odometry reset).
    pub fn clear(&mut self) {
        self.samples.clear();
    }

    /// Adds a sample newer than the newest (the caller checks) and drops what is too old.
    pub fn push(&mut self, sample: OdomPose) {
        self.samples.push_back(sample);
        let horizon = sample.t_s - self.span_s;
        while self.samples.len() > MAX_SAMPLES
            || self.samples.front().is_some_and(|s| s.t_s < horizon)
        {
            self.samples.pop_front();
        }
    }

    /// The odometry at `t_s`: linear between the samples around it (the heading along the shorter
    /// arc, the covariance entry by entry); `None` outside the kept span (beyond
    /// [`STAMP_TOLERANCE_S`] past the newest).
    pub fn at(&self, t_s: f64) -> Option<OdomPose> {
        let (first, last) = (self.samples.front()?, self.samples.back()?);
        if !t_s.is_finite() || t_s < first.t_s || t_s > last.t_s + STAMP_TOLERANCE_S {
            return None;
        }
        let k = self.samples.partition_point(|s| s.t_s <= t_s);
        if k == self.samples.len() {
            return Some(OdomPose { t_s, ..*last });
        }
        let (a, b) = (self.samples[k - 1], self.samples[k]);
        let f = (t_s - a.t_s) / (b.t_s - a.t_s);
        let lerp = |x: f64, y: f64| x + f * (y - x);
        Some(OdomPose {
            t_s,
            pose: Pose2::new(
                lerp(a.pose.x, b.pose.x),
                lerp(a.pose.y, b.pose.y),
                a.pose.theta + f * wrap_angle(b.pose.theta - a.pose.theta),
            ),
            cov: a.cov + f * (b.cov - a.cov),
        })
    }

    /// The samples strictly after `t_s`, oldest first.
    pub fn after(&self, t_s: f64) -> impl Iterator<Item = &OdomPose> {
        let k = self.samples.partition_point(|s| s.t_s <= t_s);
        self.samples.range(k..)
    }
}
