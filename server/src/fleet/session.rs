//! One robot's edge session: the sequence numbers and the odometry baseline of its stream, and
//! the checks an observation passes before it may move the filter (order, plausible motion).
//!
//! A stream of the same non-zero session id as before continues the session: the baseline and
//! the sequence numbers carry on, so observations buffered across a reconnect or a server restart
//! lose no motion and are never applied twice.
//!
//! Edge clocks jump: a stamp more than [`CLOCK_JUMP_NS`] before the previous one, with a newer
//! sequence number, is the edge clock stepping back (or the previous stamp having been wrong). It
//! is logged and the session re-based on it — no motion is predicted across the jump — instead
//! of every later observation being refused until the clock catches up. Sequence numbers may not
//! leap more than [`MAX_SEQ_STEP`] at once, so one bad number cannot end a session.

use std::sync::Arc;

use asterism_localize::filter::{MotionInput, MotionParams, OdomReading};

use super::input::{ObsCode, ObsError, ObservationInput};
use super::params::FilterConfig;
use super::snapshot::{matrix_from_row_major, row_major};
use super::visual::{OdomSource, VisualBaseline};
use crate::store::LinkState;

/// How far back a stamp must go to count as the edge clock jumping (1 s); a smaller step back is
/// an out-of-order observation.
pub const CLOCK_JUMP_NS: i64 = 1_000_000_000;

/// Largest step of the sequence number over the last applied one (2^32).
pub const MAX_SEQ_STEP: u64 = 1 << 32;

/// A robot's own top speed and turn rate, as its hello declares them (`motion_limits`); either
/// absent keeps the server's `[filter]` value for it.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct MotionLimits {
    /// Fastest the robot drives, m/s.
    pub max_speed_m_s: Option<f64>,
    /// Fastest the robot turns, rad/s.
    pub max_turn_rate_rad_s: Option<f64>,
}

/// The session state of one robot.
pub struct Session {
    robot_id: Arc<str>,
    /// Fastest plausible motion, from the filter settings.
    max_speed_m_s: f64,
    max_turn_rate_rad_s: f64,
    /// What the current stream's hello declared instead.
    declared: MotionLimits,
    jump_slack_m: f64,
    jump_slack_rad: f64,
    id: u64,
    last_seq: Option<u64>,
    last_odom: Option<(i64, OdomReading)>,
    /// Source of `last_odom`; `None` after a restore (the stored baseline does not record it).
    last_source: Option<OdomSource>,
    visual: VisualBaseline,
}

impl Session {
    /// A session of `robot_id` under `config`'s motion limits, continuing `restored` (the link
    /// state stored with the robot's last pose) when given.
    pub fn new(robot_id: Arc<str>, config: &FilterConfig, restored: Option<&LinkState>) -> Self {
        let mut session = Self {
            robot_id,
            max_speed_m_s: config.max_speed_m_s,
            max_turn_rate_rad_s: config.max_turn_rate_rad_s,
            declared: MotionLimits::default(),
            jump_slack_m: config.jump_slack_m,
            jump_slack_rad: config.jump_slack_rad,
            id: 0,
            last_seq: None,
            last_odom: None,
            last_source: None,
            visual: VisualBaseline::default(),
        };
        if let Some(link) = restored {
            session.id = link.session;
            session.last_seq = Some(link.last_seq);
            let odom = OdomReading {
                x: link.odom[0],
                y: link.odom[1],
                theta: link.odom[2],
                cov: matrix_from_row_major(&link.odom_cov),
            };
            session.last_odom = Some((link.odom_stamp_ns, odom));
        }
        session
    }

    /// A new stream from the edge with session id `id`: the same non-zero id continues, any other
    /// starts afresh. Returns the highest sequence number the session has applied (0 when new).
    pub fn stream_opened(&mut self, id: u64) -> u64 {
        if id == 0 || id != self.id {
            self.id = id;
            self.last_seq = None;
            self.last_odom = None;
            self.last_source = None;
            self.visual.reset();
        }
        self.last_seq.unwrap_or(0)
    }

    /// The top speed and turn rate the current stream's hello declared (each absent: the server's
    /// `[filter]` value).
    pub fn set_limits(&mut self, limits: MotionLimits) {
        self.declared = limits;
    }

    /// The top speed (m/s) the jump check allows and the setting it comes from.
    fn speed_limit(&self) -> (f64, &'static str) {
        match self.declared.max_speed_m_s {
            Some(v) => (
                v,
                "the robot's declared top speed (edge.toml [motion] max_speed_m_s)",
            ),
            None => (self.max_speed_m_s, "the server's filter.max_speed_m_s"),
        }
    }

    /// The turn rate (rad/s) the jump check allows and the setting it comes from.
    fn turn_limit(&self) -> (f64, &'static str) {
        match self.declared.max_turn_rate_rad_s {
            Some(v) => (
                v,
                "the robot's declared turn rate (edge.toml [motion] max_turn_rate_rad_s)",
            ),
            None => (
                self.max_turn_rate_rad_s,
                "the server's filter.max_turn_rate_rad_s",
            ),
        }
    }

    /// Highest sequence number recorded (applied, or refused for good), 0 before any.
    pub fn recorded_seq(&self) -> u64 {
        self.last_seq.unwrap_or(0)
    }

    /// The session's state, stored with the last pose.
    pub fn link_state(&self) -> Option<LinkState> {
        let (stamp, odom) = self.last_odom.as_ref()?;
        Some(LinkState {
            session: self.id,
            last_seq: self.last_seq?,
            odom_stamp_ns: *stamp,
            odom: [odom.x, odom.y, odom.theta],
            odom_cov: row_major(&odom.cov),
        })
    }

    /// Checks `obs` and returns the motion since the previous observation (`None` for the first
    /// one of a session, or after the odometry source changed). An out-of-order observation
    /// changes nothing; an odometry jump is recorded (its sequence number and its reading become
    /// the new baseline) and refused.
    pub fn check(&mut self, obs: &ObservationInput) -> Result<Option<MotionInput>, ObsError> {
        self.check_order(obs)?;
        if self.clock_jumped(obs) {
            tracing::warn!(robot = %self.robot_id, seq = obs.seq, back_s = self.last_odom.as_ref().map_or(0.0, |(t0, _)| (*t0 - obs.capture_ns) as f64 * 1e-9), "edge clock jumped back; session re-based, no motion predicted across the jump");
            self.last_odom = None;
            self.last_source = None;
            self.visual.reset();
        }
        self.check_motion(obs)
    }

    /// Whether `obs` (a newer sequence number) is stamped more than [`CLOCK_JUMP_NS`] before the
    /// previous observation.
    fn clock_jumped(&self, obs: &ObservationInput) -> bool {
        self.last_odom
            .as_ref()
            .is_some_and(|(t0, _)| t0.saturating_sub(obs.capture_ns) > CLOCK_JUMP_NS)
    }

    /// Records a refused observation's sequence number: it is acknowledged and not sent again.
    pub fn record_refused(&mut self, seq: u64) {
        self.last_seq = Some(seq);
    }

    /// Records an applied observation: its sequence number and the new odometry baseline.
    pub fn record(&mut self, obs: &ObservationInput) {
        self.last_seq = Some(obs.seq);
        self.last_odom = Some((obs.capture_ns, obs.odometry));
        self.last_source = Some(obs.source);
    }

    fn check_order(&self, obs: &ObservationInput) -> Result<(), ObsError> {
        if let Some(last) = self.last_seq
            && obs.seq <= last
        {
            let what = if obs.seq == last {
                "duplicate"
            } else {
                "out-of-order"
            };
            return Err(ObsError::new(
                ObsCode::OutOfOrder,
                "seq",
                format!("{what} sequence number {} (last applied {last})", obs.seq),
            ));
        }
        if let Some(last) = self.last_seq
            && obs.seq - last > MAX_SEQ_STEP
        {
            return Err(ObsError::invalid(
                "seq",
                format!(
                    "leaps from {last} to {}: more than 2^32 at once (start a new session to renumber)",
                    obs.seq
                ),
            ));
        }
        if let Some((t0, _)) = &self.last_odom
            && obs.capture_ns <= *t0
            && !self.clock_jumped(obs)
        {
            return Err(ObsError::new(
                ObsCode::OutOfOrder,
                "capture_time",
                "capture time is not after the previous observation's",
            ));
        }
        Ok(())
    }

    /// The odometry increment since the last observation, refused (and the baseline moved to this
    /// reading) when it is more than the robot can do.
    fn check_motion(&mut self, obs: &ObservationInput) -> Result<Option<MotionInput>, ObsError> {
        let Some((t0, prev)) = &self.last_odom else {
            self.visual.set(obs.visual.as_ref());
            return Ok(None);
        };
        if self.last_source.is_some_and(|s| s != obs.source) {
            tracing::info!(robot = %self.robot_id, seq = obs.seq, to = obs.source.field(), "odometry source changed; baseline reset, no prediction for this step");
            self.visual.set(obs.visual.as_ref());
            return Ok(None);
        }
        let dt = asterism_model::time::ns_to_s(obs.capture_ns - t0);
        let ((speed, speed_from), (turn, turn_from)) = (self.speed_limit(), self.turn_limit());
        let max_s = speed * dt + self.jump_slack_m;
        let max_w = turn * dt + self.jump_slack_rad;
        let params = MotionParams {
            max_step_m: max_s,
            ..MotionParams::default()
        };
        let distance = (obs.odometry.x - prev.x).hypot(obs.odometry.y - prev.y);
        let omega = asterism_model::wrap_angle(obs.odometry.theta - prev.theta);
        let u = MotionInput::from_odometry_with(prev, &obs.odometry, &params).ok();
        if u.is_none() || distance > max_s || omega.abs() > max_w {
            self.record(obs);
            self.visual.reset();
            tracing::warn!(robot = %self.robot_id, seq = obs.seq, distance, omega, dt, "odometry jump refused; baseline reset");
            let over = if distance > max_s {
                format!(
                    "{max_s:.3} m: {speed} m/s from {speed_from} over {dt:.3} s plus the server's filter.jump_slack_m; raise the robot's top speed if it really drives this fast"
                )
            } else {
                format!(
                    "{max_w:.3} rad: {turn} rad/s from {turn_from} over {dt:.3} s plus the server's filter.jump_slack_rad; raise the robot's turn rate if it really turns this fast"
                )
            };
            return Err(ObsError::new(
                ObsCode::OdometryJump,
                obs.source.field(),
                format!(
                    "odometry moved {distance:.3} m and {:.3} rad in {dt:.3} s, more than the robot can (limit {over}); prediction skipped and odometry baseline reset",
                    omega.abs()
                ),
            ));
        }
        Ok(u.map(|u| {
            self.visual
                .fuse(&self.robot_id, obs.seq, u, obs.visual.as_ref(), &params)
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix3;

    /// An observation `seq` at `t_s` seconds with wheel odometry at (x, 0, 0).
    fn obs(seq: u64, t_s: f64, x: f64) -> ObservationInput {
        ObservationInput {
            seq,
            capture_ns: asterism_model::time::s_to_ns(1.8e9 + t_s),
            odometry: OdomReading {
                x,
                y: 0.0,
                theta: 0.0,
                cov: Matrix3::identity() * 1e-4,
            },
            source: OdomSource::Wheels,
            visual: None,
            words: None,
            place: None,
            leds: Vec::new(),
        }
    }

    fn session() -> Session {
        Session::new("r1".into(), &FilterConfig::default(), None)
    }

    #[test]
    fn the_first_observation_has_no_motion_and_the_next_moves() {
        let mut s = session();
        assert_eq!(s.stream_opened(7), 0);
        assert!(s.check(&obs(1, 0.0, 0.0)).unwrap().is_none());
        s.record(&obs(1, 0.0, 0.0));
        let u = s.check(&obs(2, 0.1, 0.2)).unwrap().expect("motion");
        assert!((u.s - 0.2).abs() < 1e-12, "{u:?}");
        assert_eq!(s.recorded_seq(), 1);
    }

    #[test]
    fn duplicates_and_stale_times_are_out_of_order() {
        let mut s = session();
        s.stream_opened(7);
        s.record(&obs(3, 1.0, 0.0));
        let e = s.check(&obs(3, 2.0, 0.0)).unwrap_err();
        assert_eq!((e.code, e.field.as_str()), (ObsCode::OutOfOrder, "seq"));
        let e = s.check(&obs(4, 1.0, 0.0)).unwrap_err();
        assert_eq!(
            (e.code, e.field.as_str()),
            (ObsCode::OutOfOrder, "capture_time")
        );
        assert_eq!(s.recorded_seq(), 3);
    }

    #[test]
    fn the_edge_clock_going_back_rebases_the_session_and_a_seq_leap_is_refused() {
        let mut s = session();
        s.stream_opened(7);
        s.record(&obs(3, 100.0, 0.0));
        // 0.5 s back: out of order. 2 s back: the clock jumped; accepted with no motion.
        let e = s.check(&obs(4, 99.5, 0.0)).unwrap_err();
        assert_eq!(e.field, "capture_time");
        assert!(s.check(&obs(4, 98.0, 0.0)).unwrap().is_none());
        s.record(&obs(4, 98.0, 0.0));
        let u = s.check(&obs(5, 98.1, 0.1)).unwrap().expect("motion again");
        assert!((u.s - 0.1).abs() < 1e-9, "{u:?}");
        // A leap of more than 2^32 is refused and not recorded.
        let e = s.check(&obs(4 + (1 << 32) + 1, 98.2, 0.1)).unwrap_err();
        assert_eq!(
            (e.code, e.field.as_str()),
            (ObsCode::InvalidArgument, "seq")
        );
        assert_eq!(s.recorded_seq(), 4);
        assert!(
            s.check(&obs(4 + (1 << 32), 98.2, 0.1)).is_ok(),
            "exactly 2^32 is allowed"
        );
    }

    #[test]
    fn a_jump_is_refused_and_becomes_the_baseline() {
        let mut s = session();
        s.stream_opened(7);
        s.record(&obs(1, 0.0, 0.0));
        // 3 m/s and 0.05 m slack allow 0.35 m in 0.1 s, not 5 m.
        let e = s.check(&obs(2, 0.1, 5.0)).unwrap_err();
        assert_eq!(
            (e.code, e.field.as_str()),
            (ObsCode::OdometryJump, "wheel_odometry")
        );
        assert_eq!(s.recorded_seq(), 2);
        let u = s
            .check(&obs(3, 0.2, 5.1))
            .unwrap()
            .expect("motion from the new baseline");
        assert!((u.s - 0.1).abs() < 1e-9, "{u:?}");
    }

    #[test]
    fn a_jump_names_the_setting_and_a_robots_own_top_speed_lifts_it() {
        let mut s = session();
        s.stream_opened(7);
        s.record(&obs(1, 0.0, 0.0));
        // 0.2 m and a 0.5 rad turn in 1/30 s: 6 m/s is over the server's 3 m/s.
        let mut fast = obs(2, 1.0 / 30.0, 0.2);
        fast.odometry.theta = 0.5;
        let e = s.check(&fast).unwrap_err();
        assert!(
            e.message.contains("0.500 rad") && e.message.contains("filter.max_speed_m_s"),
            "the real turn and the setting: {}",
            e.message
        );
        // The robot declares 8 m/s in its hello: the same step passes.
        s.set_limits(MotionLimits {
            max_speed_m_s: Some(8.0),
            max_turn_rate_rad_s: None,
        });
        let mut next = obs(3, 2.0 / 30.0, 0.4);
        next.odometry.theta = 0.5;
        let u = s.check(&next).unwrap().expect("motion");
        // 0.2 m along x while heading 0.5 rad: forward 0.2 cos 0.5, sideways −0.2 sin 0.5.
        assert!((u.s - 0.2 * 0.5f64.cos()).abs() < 1e-9, "{u:?}");
        assert!((u.lateral + 0.2 * 0.5f64.sin()).abs() < 1e-9, "{u:?}");
        s.record(&next);
        // A turn faster than the server's turn rate names that setting instead.
        let mut spin = obs(4, 3.0 / 30.0, 0.4);
        spin.odometry.theta = 1.5;
        let e = s.check(&spin).unwrap_err();
        assert!(
            e.message.contains("filter.max_turn_rate_rad_s"),
            "{}",
            e.message
        );
    }

    #[test]
    fn the_same_session_continues_and_a_new_one_starts_afresh() {
        let mut s = session();
        s.stream_opened(7);
        s.record(&obs(5, 0.0, 1.0));
        let link = s.link_state().unwrap();
        assert_eq!((link.session, link.last_seq, link.odom[0]), (7, 5, 1.0));
        // A server restart: the stored link state continues the session.
        let mut restored = Session::new("r1".into(), &FilterConfig::default(), Some(&link));
        assert_eq!(restored.stream_opened(7), 5);
        assert!(restored.check(&obs(6, 0.1, 1.1)).unwrap().is_some());
        assert_eq!(restored.stream_opened(8), 0);
        assert!(restored.link_state().is_none());
    }
}
