//! The robot-side pose: the server's latest pose kept as a correction of the odometry frame
//! (`map → odom`), composed with every odometry sample, with its covariance, its status and the
//! hand-over to each new server pose. Pure: plain values in, plain values out; time is the
//! odometry's own stamps, so tests drive it by hand.

use asterism_model::Pose2;
use nalgebra::{Matrix3, Vector3};

use super::history::{OdomHistory, OdomPose, STAMP_TOLERANCE_S};
use super::se2::{compose_covariance, difference, increment_noise, mahalanobis2};
use super::{Estimate, Handover, PoseOutParams, PoseStatus, RobotPose, ServerPose, ServerStatus};

/// Why an odometry sample was not used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum OdomRefused {
    /// Its time, pose or covariance has a NaN or an infinity.
    #[error("odometry sample has a non-finite time, pose or covariance")]
    NonFinite,
    /// It is not newer than the newest sample (the same sample from a second feed, or one out of
    /// order).
    #[error("odometry sample is not newer than the newest")]
    NotNewer,
}

/// The server pose the output rests on, and the odometry it has been carried along.
#[derive(Debug, Clone)]
struct Anchor {
    server: ServerPose,
    /// `C = S ∘ O(t_s)⁻¹`: `map → odom`.
    correction: Pose2,
    /// The newest odometry sample the covariance has been propagated to.
    at: OdomPose,
    /// Covariance of `C ∘ O(at)` (m², m·rad, rad²).
    cov: Matrix3<f64>,
}

impl Anchor {
    /// The anchor of `server`, carried along the history to its newest sample; `None` when the
    /// history does not cover the server pose's stamp.
    fn new(server: ServerPose, history: &OdomHistory) -> Option<Self> {
        let o = history.at(server.stamp_s)?;
        // C = S ∘ O(t_s)⁻¹
        let correction = server.pose.compose(&Pose2::default().relative_to(&o.pose));
        let mut anchor = Self {
            correction,
            at: o,
            cov: server.covariance,
            server,
        };
        for s in history.after(anchor.at.t_s) {
            anchor.advance(s);
        }
        Some(anchor)
    }

    /// Carries the covariance over the odometry step to `s`: with `M = C ∘ O(at)` and the step
    /// `δ = O(at)⁻¹ ∘ O(s)`, `Σ ← J_M Σ J_Mᵀ + J_δ Q_δ J_δᵀ` ([`super::se2`]).
    fn advance(&mut self, s: &OdomPose) {
        let delta = s.pose.relative_to(&self.at.pose);
        let q = increment_noise(&self.at.pose, &self.at.cov, &s.pose, &s.cov);
        let m = self.pose();
        self.cov = compose_covariance(&m, &self.cov, &delta, &q);
        self.at = *s;
    }

    /// `C ∘ O(at)`: the pose in the map at the newest sample.
    fn pose(&self) -> Pose2 {
        self.correction.compose(&self.at.pose)
    }
}

/// A hand-over being blended: the published pose starts at the old one and reaches the new
/// anchor's linearly in time.
#[derive(Debug, Clone, Copy)]
struct Blend {
    /// Old published pose − new anchor's pose at `from_s` (m, m, rad; map frame).
    offset: Vector3<f64>,
    /// When the blend started and when it ends, s (odometry clock).
    from_s: f64,
    until_s: f64,
}

impl Blend {
    /// The offset still applied at `t_s`.
    fn remaining(&self, t_s: f64) -> Vector3<f64> {
        let span = self.until_s - self.from_s;
        let alpha = ((t_s - self.from_s) / span).clamp(0.0, 1.0);
        (1.0 - alpha) * self.offset
    }
}

/// The robot-side pose, one per odometry sample. See the module [`super`] for the maths, the
/// hand-over rule and the statuses.
#[derive(Debug, Clone)]
pub struct PoseTracker {
    params: PoseOutParams,
    history: OdomHistory,
    anchor: Option<Anchor>,
    blend: Option<Blend>,
    /// A server pose newer than the newest odometry, applied once the odometry reaches it.
    pending: Option<ServerPose>,
    /// The newest stamp of any server pose received, s.
    last_heard_s: Option<f64>,
    link_connected: bool,
}

impl PoseTracker {
    /// A tracker with nothing received yet (the link counts as down until told otherwise).
    pub fn new(params: PoseOutParams) -> Self {
        Self {
            history: OdomHistory::new(params.history_s),
            params,
            anchor: None,
            blend: None,
            pending: None,
            last_heard_s: None,
            link_connected: false,
        }
    }

    /// Whether the link to the server is open (reported in every pose; a closed link is never
    /// `tracking`).
    pub fn set_link(&mut self, connected: bool) {
        self.link_connected = connected;
    }

    /// The pose at a new odometry sample: `C ∘ O(t)` with its covariance and status. A sample
    /// more than `max_step_m` from the previous one is an odometry reset: the history and the
    /// correction are dropped and the pose is `uninitialized` until the next server pose.
    pub fn on_odometry(&mut self, sample: OdomPose) -> Result<RobotPose, OdomRefused> {
        if !sample.is_finite() {
            return Err(OdomRefused::NonFinite);
        }
        if let Some(newest) = self.history.newest() {
            if sample.t_s <= newest.t_s {
                return Err(OdomRefused::NotNewer);
            }
            let step = (sample.pose.x - newest.pose.x).hypot(sample.pose.y - newest.pose.y);
            if step > self.params.max_step_m {
                tracing::warn!(
                    step_m = step,
                    "odometry jumped: taken as a reset; the robot-side pose waits for the server"
                );
                self.reset();
            }
        }
        self.history.push(sample);
        if let Some(anchor) = &mut self.anchor {
            anchor.advance(&sample);
        }
        if self
            .pending
            .as_ref()
            .is_some_and(|p| p.stamp_s <= sample.t_s + STAMP_TOLERANCE_S)
            && let Some(server) = self.pending.take()
        {
            let outcome = self.hand_over(server);
            tracing::debug!(?outcome, "pending server pose applied");
        }
        Ok(self.output(&sample))
    }

    /// Takes a pose from the server. It becomes the new correction now when the odometry covers
    /// its stamp, or once the odometry reaches it; see [`Handover`] for what happened.
    pub fn on_server_pose(&mut self, server: ServerPose) -> Handover {
        let finite = server.stamp_s.is_finite()
            && server.pose.is_finite()
            && server.covariance.iter().all(|v| v.is_finite());
        if !finite {
            return Handover::Refused("non-finite stamp, pose or covariance");
        }
        self.last_heard_s = Some(
            self.last_heard_s
                .map_or(server.stamp_s, |t| t.max(server.stamp_s)),
        );
        if server.status == ServerStatus::Uninitialized {
            return Handover::Uninitialized;
        }
        let newer_than = |t: f64| server.stamp_s > t;
        if self
            .anchor
            .as_ref()
            .is_some_and(|a| !newer_than(a.server.stamp_s))
            || self
                .pending
                .as_ref()
                .is_some_and(|p| !newer_than(p.stamp_s))
        {
            return Handover::Stale;
        }
        let (Some(oldest), Some(newest)) = (self.history.oldest(), self.history.newest()) else {
            self.pending = Some(server);
            return Handover::Pending;
        };
        if server.stamp_s > newest.t_s + STAMP_TOLERANCE_S {
            self.pending = Some(server);
            return Handover::Pending;
        }
        if server.stamp_s < oldest.t_s {
            return Handover::OutOfHistory;
        }
        self.hand_over(server)
    }

    /// Replaces the anchor with `server`'s (its stamp within the history): at once when the jump
    /// from the pose published at the newest sample is within the gate (or there was none, or the
    /// map changed), else blended over `blend_s`.
    fn hand_over(&mut self, server: ServerPose) -> Handover {
        let same_map = self
            .anchor
            .as_ref()
            .is_some_and(|a| a.server.map_id == server.map_id);
        let Some(new) = Anchor::new(server, &self.history) else {
            return Handover::OutOfHistory;
        };
        let t_now = new.at.t_s;
        let before = self.published(t_now).filter(|_| same_map);
        let blending = self.blend.filter(|b| b.until_s > t_now);
        let new_pose = new.pose();
        let new_cov = new.cov;
        self.anchor = Some(new);
        let Some((pose, cov)) = before else {
            self.blend = None;
            return Handover::Initialized;
        };
        // e = published − new, d² = eᵀ (Σ_published + Σ_new)⁻¹ e
        let e = difference(&pose, &new_pose);
        let d2 = mahalanobis2(&e, &(cov + new_cov));
        let within = d2.map_or(e.norm() == 0.0, |d2| d2 <= self.params.gate_chi2);
        let d2 = d2.unwrap_or(f64::INFINITY);
        if (within && blending.is_none()) || self.params.blend_s <= 0.0 {
            self.blend = None;
            return Handover::Taken { mahalanobis2: d2 };
        }
        let until_s = blending.map_or(t_now + self.params.blend_s, |b| b.until_s);
        self.blend = Some(Blend {
            offset: e,
            from_s: t_now,
            until_s,
        });
        Handover::Blending {
            mahalanobis2: d2,
            offset: e,
        }
    }

    /// The pose published at `t_s` (the anchor's at its newest sample plus what is left of a
    /// blend) and its covariance (plus `r rᵀ` for the offset `r` left: the mean squared error of
    /// a pose `r` off).
    fn published(&self, t_s: f64) -> Option<(Pose2, Matrix3<f64>)> {
        let anchor = self.anchor.as_ref()?;
        let pose = anchor.pose();
        let Some(blend) = self.blend.filter(|b| b.until_s > t_s) else {
            return Some((pose, anchor.cov));
        };
        let r = blend.remaining(t_s);
        let shifted = Pose2::new(pose.x + r.x, pose.y + r.y, pose.theta + r.z);
        Some((shifted, anchor.cov + r * r.transpose()))
    }

    /// The status at odometry time `t_s`.
    fn status(&self, t_s: f64) -> PoseStatus {
        let Some(anchor) = &self.anchor else {
            return PoseStatus::Uninitialized;
        };
        let heard = self.last_heard_s.unwrap_or(anchor.server.stamp_s);
        if t_s - heard > self.params.link_timeout_s {
            return PoseStatus::LinkLost;
        }
        let recent = t_s - anchor.server.stamp_s <= self.params.tracking_age_s;
        match anchor.server.status {
            ServerStatus::Lost => PoseStatus::Lost,
            ServerStatus::Tracking if recent && self.link_connected => PoseStatus::Tracking,
            _ => PoseStatus::DeadReckoning,
        }
    }

    /// The output at `sample`, the newest odometry sample; ends a blend whose time is up.
    fn output(&mut self, sample: &OdomPose) -> RobotPose {
        let t = sample.t_s;
        let status = self.status(t);
        let blend_remaining_s = self.blend.map_or(0.0, |b| (b.until_s - t).max(0.0));
        let estimate = self
            .published(t)
            .zip(self.anchor.as_ref())
            .map(|((pose, cov), a)| {
                let age = t - a.server.stamp_s;
                Estimate {
                    pose,
                    covariance: cov,
                    // map → odom = pose ∘ odom⁻¹ (the correction itself outside a blend)
                    map_to_odom: pose.compose(&Pose2::default().relative_to(&sample.pose)),
                    server_seq: a.server.seq,
                    server_stamp_s: a.server.stamp_s,
                    server_status: a.server.status,
                    map_id: a.server.map_id.clone(),
                    server_age_s: age,
                    last_fix_age_s: a.server.last_fix_age_s.map(|f| f + age),
                    blend_remaining_s,
                }
            });
        if blend_remaining_s <= 0.0 {
            self.blend = None;
        }
        RobotPose {
            stamp_s: t,
            odom: sample.pose,
            status,
            link_connected: self.link_connected,
            estimate,
        }
    }

    /// Forgets the odometry and everything resting on it.
    fn reset(&mut self) {
        self.history.clear();
        self.anchor = None;
        self.blend = None;
        self.pending = None;
    }
}
