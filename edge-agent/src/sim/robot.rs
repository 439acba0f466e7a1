//! Differential-drive kinematics following waypoints; the simulator's ground truth.
//!
//! The controller runs on the true pose every `robot.step_s` (1 kHz by default) and commands a body
//! twist (v, ω); the pose moves along the exact arc of that twist for the step. There are no
//! acceleration limits: speed changes are instant, which keeps the path exactly the one written down.
//!
//! - `turn_then_drive`: at each waypoint turn in place at `turn_rate_rad_per_s` until facing the next,
//!   then drive straight at `speed_m_per_s` with a small heading correction, stopping exactly on it.
//! - `smooth`: pure pursuit with a look-ahead point `lookahead_m` along the current segment; curvature
//!   κ = 2·sin α / L, with speed reduced where |κ·v| would exceed the turn-rate limit; an intermediate
//!   waypoint counts as reached within the look-ahead, the last one within `goal_tolerance_m`.

use super::pose::Twist;
use super::scenario::{Robot, SteeringMode};
use asterism_model::{Pose2, wrap_angle};

/// Heading error (rad) below which turning in place ends and driving starts.
const ALIGNED_RAD: f64 = 1e-4;
/// Distance (m) at which `turn_then_drive` has arrived: it stops on the waypoint to rounding error.
const ARRIVED_M: f64 = 1e-9;
/// Heading error (rad) while driving that sends `turn_then_drive` back to turning in place.
const REALIGN_RAD: f64 = 0.2;

/// What the robot is doing now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Turning in place towards the current waypoint.
    Turning,
    /// Driving towards the current waypoint.
    Driving,
    /// Waiting at a reached waypoint (`pause_s`).
    Pausing,
    /// All waypoints reached; stands still.
    Finished,
}

/// The simulated robot: true pose, time and progress along the waypoints.
#[derive(Debug, Clone)]
pub struct RobotSim {
    cfg: Robot,
    pose: Pose2,
    twist: Twist,
    time_s: f64,
    next: usize,
    /// Laps of the waypoints finished.
    laps_done: u32,
    phase: Phase,
    pause_left_s: f64,
    /// Start of the current segment (m), for pure pursuit.
    segment_start: [f64; 2],
}

impl RobotSim {
    /// A robot at `cfg.start`, about to head for the first waypoint.
    pub fn new(cfg: &Robot) -> Self {
        let start = Pose2::new(cfg.start[0], cfg.start[1], cfg.start[2]);
        let phase = if cfg.waypoints.is_empty() {
            Phase::Finished
        } else {
            Phase::Turning
        };
        Self {
            cfg: cfg.clone(),
            pose: start,
            twist: Twist::default(),
            time_s: 0.0,
            next: 0,
            laps_done: 0,
            phase,
            pause_left_s: 0.0,
            segment_start: [start.x, start.y],
        }
    }

    /// True pose in the map frame.
    pub fn pose(&self) -> Pose2 {
        self.pose
    }

    /// Twist commanded during the last step (m/s, rad/s).
    pub fn twist(&self) -> Twist {
        self.twist
    }

    /// Simulated time (s since the scenario start).
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// Current phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Index of the waypoint being approached (= number reached so far in this lap).
    pub fn next_waypoint(&self) -> usize {
        self.next
    }

    /// Advances one controller step of `robot.step_s`; returns the body motion of the step as
    /// (arc length ds in m, heading change dθ in rad) — what the wheels had to do.
    pub fn step(&mut self) -> (f64, f64) {
        let dt = self.cfg.step_s;
        self.twist = self.command(dt);
        let (ds, dth) = (self.twist.v * dt, self.twist.omega * dt);
        self.pose = self.pose.advance(ds, dth);
        self.time_s += dt;
        (ds, dth)
    }

    /// The controller: chooses the twist for the next `dt` and updates the phase.
    fn command(&mut self, dt: f64) -> Twist {
        if self.phase == Phase::Pausing {
            self.pause_left_s -= dt;
            if self.pause_left_s <= 1e-12 {
                self.phase = Phase::Turning;
            }
            return Twist::default();
        }
        let Some(&target) = self.cfg.waypoints.get(self.next) else {
            self.phase = Phase::Finished;
            return Twist::default();
        };
        let (dx, dy) = (target[0] - self.pose.x, target[1] - self.pose.y);
        let dist = dx.hypot(dy);
        let last = self.next + 1 == self.cfg.waypoints.len();
        let reach = match self.cfg.mode {
            // turn-then-drive lands exactly on the waypoint (its last step is dist/dt long)
            SteeringMode::TurnThenDrive => ARRIVED_M,
            SteeringMode::Smooth if !last => self.cfg.lookahead_m.max(self.cfg.goal_tolerance_m),
            SteeringMode::Smooth => self.cfg.goal_tolerance_m,
        };
        if dist < reach {
            self.reached(target);
            return Twist::default();
        }
        let alpha = wrap_angle(dy.atan2(dx) - self.pose.theta);
        match self.cfg.mode {
            SteeringMode::TurnThenDrive => self.turn_then_drive(alpha, dist, dt),
            SteeringMode::Smooth => self.pursue(target, dt),
        }
    }

    fn reached(&mut self, target: [f64; 2]) {
        self.next += 1;
        self.segment_start = target;
        if self.next >= self.cfg.waypoints.len() {
            self.laps_done = self.laps_done.saturating_add(1);
            if self.cfg.laps == 0 || self.laps_done < self.cfg.laps {
                self.next = 0;
            }
        }
        self.phase = if self.next >= self.cfg.waypoints.len() {
            Phase::Finished
        } else if self.cfg.pause_s > 0.0 {
            self.pause_left_s = self.cfg.pause_s;
            Phase::Pausing
        } else {
            Phase::Turning
        };
    }

    fn turn_then_drive(&mut self, alpha: f64, dist: f64, dt: f64) -> Twist {
        let w_max = self.cfg.turn_rate_rad_per_s;
        if self.phase == Phase::Driving && alpha.abs() > REALIGN_RAD {
            self.phase = Phase::Turning;
        }
        if self.phase == Phase::Turning {
            if alpha.abs() <= ALIGNED_RAD {
                self.phase = Phase::Driving;
            } else {
                let omega = alpha.signum() * w_max.min(alpha.abs() / dt);
                return Twist { v: 0.0, omega };
            }
        }
        let v = self.cfg.speed_m_per_s.min(dist / dt);
        // Steer the heading error out over about 0.2 s: the straight line stays straight.
        let omega = (alpha / 0.2_f64.max(dt)).clamp(-w_max, w_max);
        Twist { v, omega }
    }

    fn pursue(&mut self, target: [f64; 2], dt: f64) -> Twist {
        let w_max = self.cfg.turn_rate_rad_per_s;
        let goal = self.lookahead_point(target);
        let (gx, gy) = (goal[0] - self.pose.x, goal[1] - self.pose.y);
        let l = gx.hypot(gy).max(1e-9);
        let alpha = wrap_angle(gy.atan2(gx) - self.pose.theta);
        if alpha.abs() > std::f64::consts::FRAC_PI_2 {
            self.phase = Phase::Turning;
            let omega = alpha.signum() * w_max.min(alpha.abs() / dt);
            return Twist { v: 0.0, omega };
        }
        self.phase = Phase::Driving;
        let kappa = 2.0 * alpha.sin() / l;
        let dist = (target[0] - self.pose.x).hypot(target[1] - self.pose.y);
        let mut v = self.cfg.speed_m_per_s.min(dist / dt);
        if (kappa * v).abs() > w_max {
            v = w_max / kappa.abs();
        }
        Twist {
            v,
            omega: kappa * v,
        }
    }

    /// The point `lookahead_m` ahead of the robot's projection onto the current segment, capped at the
    /// segment's end.
    fn lookahead_point(&self, target: [f64; 2]) -> [f64; 2] {
        let a = self.segment_start;
        let (sx, sy) = (target[0] - a[0], target[1] - a[1]);
        let len = sx.hypot(sy);
        if len < 1e-9 {
            return target;
        }
        let (ux, uy) = (sx / len, sy / len);
        let along = (self.pose.x - a[0]) * ux + (self.pose.y - a[1]) * uy;
        let s = (along + self.cfg.lookahead_m).min(len);
        [a[0] + s * ux, a[1] + s * uy]
    }

    /// Upper bound (s) on the time to finish the path, every lap of it: distance and turning at
    /// full rates, pauses, plus 1 s. Infinite when the laps are endless (`laps = 0`).
    pub fn path_time_estimate(cfg: &Robot) -> f64 {
        if cfg.laps == 0 && !cfg.waypoints.is_empty() {
            return f64::INFINITY;
        }
        let leg = |a: [f64; 2], b: &[f64; 2]| {
            (b[0] - a[0]).hypot(b[1] - a[1]) / cfg.speed_m_per_s
                + std::f64::consts::PI / cfg.turn_rate_rad_per_s
                + cfg.pause_s
        };
        let lap = |from: [f64; 2]| {
            let mut p = from;
            cfg.waypoints.iter().fold(0.0, |t, w| {
                let t = t + leg(p, w);
                p = *w;
                t
            })
        };
        let first = lap([cfg.start[0], cfg.start[1]]);
        let again = cfg.waypoints.last().map_or(0.0, |&last| lap(last));
        1.0 + first + f64::from(cfg.laps.saturating_sub(1)) * again
    }
}

#[cfg(test)]
mod tests;
