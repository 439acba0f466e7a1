//! The localization logic of one robot, without the task around it: sequence
//! and plausibility checks, EKF prediction from odometry increments, landmark
//! identification, fixes, relocalization and status.
//!
//! Plain synchronous code over the pure maths in `filter` and `locate`, so it
//! is tested without a runtime.

use asterism_model::CameraMount;
use std::sync::Arc;

use nalgebra::{Matrix3, Vector3};

use super::actor::ActorSetup;
use super::map_snapshot::MapSnapshot;
use super::params::FilterConfig;
use super::snapshot::{PoseSnapshot, matrix_from_row_major, row_major};
use super::visual::{OdomSource, VisualBaseline, ceiling_height};
use crate::filter::{
    Ekf, EkfParams, MotionInput, MotionParams, OdomReading, Relocalizer, StatusPolicy,
    TrackingStatus, UpdateOutcome,
};
use crate::locate::{Detection, IdentifyParams, identify};
use crate::store::LinkState;

/// One observation after validation at the transport boundary.
#[derive(Debug, Clone)]
pub struct ObservationInput {
    /// Per-stream sequence number.
    pub seq: u64,
    /// Capture time, edge clock, UNIX-epoch ns.
    pub capture_ns: i64,
    /// Cumulative odometry at capture time that the filter predicts with (`source` says which).
    pub odometry: OdomReading,
    /// Where `odometry` came from.
    pub source: OdomSource,
    /// Visual odometry sent beside the wheels, fused as a measurement of the increment.
    pub visual: Option<OdomReading>,
    /// Place scores of the observation's visual words, when it carried any.
    pub place: Option<super::PlaceEvidence>,
    /// LED detections.
    pub leds: Vec<LedInput>,
}

/// One LED detection: a unit bearing in the base frame and its colour name.
#[derive(Debug, Clone)]
pub struct LedInput {
    /// Unit direction from the camera to the LED, base frame.
    pub bearing: Vector3<f64>,
    /// Colour name from the map's palette.
    pub colour: String,
    /// Blob area, pixels.
    pub area_px: f32,
    /// One-sigma angular uncertainty, radians.
    pub sigma_rad: f64,
}

/// Why an observation was refused; the stream and the filter stay as they
/// were.
#[derive(Debug, Clone, PartialEq)]
pub struct ObsError {
    /// Stable code (`out_of_order`, `odometry_jump`, `unknown_colour`, …).
    pub code: &'static str,
    /// Field path (`seq`, `leds[2].colour`).
    pub field: String,
    /// For people.
    pub message: String,
}

impl ObsError {
    /// The refusal of an observation that came on a stream another stream of
    /// the same robot has replaced.
    pub fn superseded() -> Self {
        Self::new(
            "superseded",
            "",
            "another stream of this robot took over; this one is closed",
        )
    }

    /// The robot actor is gone (robot deleted or server stopping).
    pub fn unavailable() -> Self {
        Self::new("unavailable", "", "robot actor stopped")
    }

    /// Whether the stream must end after this refusal.
    pub fn ends_stream(&self) -> bool {
        matches!(self.code, "superseded" | "unavailable")
    }

    fn new(code: &'static str, field: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            code,
            field: field.into(),
            message: message.into(),
        }
    }
}

/// The filter state of one robot and everything needed to update it.
pub struct LocalizerState {
    robot_id: Arc<str>,
    map_id: Arc<str>,
    config: Arc<FilterConfig>,
    ekf_params: EkfParams,
    policy: StatusPolicy,
    identify_params: IdentifyParams,
    ekf: Option<Ekf>,
    reloc: Relocalizer,
    mount: CameraMount,
    session: u64,
    last_seq: Option<u64>,
    last_odom: Option<(i64, OdomReading)>,
    /// Source of `last_odom`; `None` after a restore (the stored baseline does not record it).
    last_source: Option<OdomSource>,
    visual: VisualBaseline,
    ceiling_height_m: Option<f64>,
    places: super::place::PlaceMemory,
    place: Option<super::PlaceView>,
    last_fix_ns: Option<i64>,
    stamp_ns: Option<i64>,
    status: TrackingStatus,
    seq: u64,
    landmarks_identified: u32,
    landmark_ids: Vec<String>,
    fix: Option<(Vector3<f64>, Matrix3<f64>)>,
    detections: Vec<Detection>,
}

impl LocalizerState {
    /// A state for the actor described by `setup`, restored from its last
    /// stored pose when there is one.
    pub fn new(setup: &ActorSetup) -> Self {
        let map_id: Arc<str> = setup.map.borrow().id.as_str().into();
        let config = setup.config.clone();
        let ekf_params = config.ekf_params();
        let mut state = Self {
            robot_id: setup.robot_id.clone(),
            map_id,
            // Config::validate checked these parameters before any actor starts.
            reloc: Relocalizer::new(config.relocalizer_params(), ekf_params)
                .expect("relocalizer parameters validated at start"),
            policy: config.status_policy(),
            identify_params: config.identify_params(),
            ekf_params,
            config,
            ekf: None,
            mount: CameraMount::default(),
            session: 0,
            last_seq: None,
            last_odom: None,
            last_source: None,
            visual: VisualBaseline::default(),
            ceiling_height_m: None,
            places: Default::default(),
            place: None,
            last_fix_ns: None,
            stamp_ns: None,
            status: TrackingStatus::Uninitialized,
            seq: 0,
            landmarks_identified: 0,
            landmark_ids: Vec::new(),
            fix: None,
            detections: Vec::new(),
        };
        if let Some(p) = &setup.restored {
            let cov = matrix_from_row_major(&p.covariance);
            match Ekf::new(Vector3::new(p.x, p.y, p.theta), cov, state.ekf_params) {
                Ok(ekf) => {
                    state.ekf = Some(ekf);
                    state.stamp_ns = Some(p.stamp_ns);
                    state.last_fix_ns = p.last_fix_ns;
                    state.status = TrackingStatus::DeadReckoning;
                    if let Some(link) = &p.link {
                        state.restore_link(link);
                    }
                }
                Err(e) => {
                    tracing::warn!(robot = %state.robot_id, error = %e, "stored pose unusable; starting uninitialized");
                }
            }
        }
        state
    }

    /// A new stream from the edge.
    ///
    /// A stream of the same non-zero `session` as before continues it: the
    /// odometry baseline and the sequence numbers carry on, so observations
    /// buffered across a reconnect or a server restart lose no motion and
    /// are not applied twice. Returns the highest sequence number the
    /// session has applied (0 when it starts afresh).
    pub fn stream_opened(&mut self, mount: CameraMount, session: u64) -> u64 {
        self.mount = mount;
        if session == 0 || session != self.session {
            self.session = session;
            self.last_seq = None;
            self.last_odom = None;
            self.last_source = None;
            self.visual.reset();
        }
        self.last_seq.unwrap_or(0)
    }

    fn restore_link(&mut self, link: &LinkState) {
        self.session = link.session;
        self.last_seq = Some(link.last_seq);
        let odom = OdomReading {
            x: link.odom[0],
            y: link.odom[1],
            theta: link.odom[2],
            cov: matrix_from_row_major(&link.odom_cov),
        };
        self.last_odom = Some((link.odom_stamp_ns, odom));
    }

    /// Highest sequence number of the session recorded (applied, or refused
    /// for good), 0 before any.
    pub fn recorded_seq(&self) -> u64 {
        self.last_seq.unwrap_or(0)
    }

    /// The session's state, stored with the last pose.
    pub fn link_state(&self) -> Option<LinkState> {
        let (stamp, odom) = self.last_odom.as_ref()?;
        Some(LinkState {
            session: self.session,
            last_seq: self.last_seq?,
            odom_stamp_ns: *stamp,
            odom: [odom.x, odom.y, odom.theta],
            odom_cov: row_major(&odom.cov),
        })
    }

    /// An operator's pose replaces the estimate (the caller validated it).
    pub fn set_pose(
        &mut self,
        pose: Vector3<f64>,
        cov: Matrix3<f64>,
        now_ns: i64,
    ) -> Result<(), String> {
        let ekf = Ekf::new(pose, cov, self.ekf_params).map_err(|e| e.to_string())?;
        self.ekf = Some(ekf);
        self.reloc.clear();
        // The stamp stays on the edge clock when there is one.
        self.stamp_ns = Some(self.stamp_ns.unwrap_or(now_ns));
        tracing::info!(robot = %self.robot_id, x = pose.x, y = pose.y, theta = pose.z, "pose set by operator");
        self.set_status(TrackingStatus::DeadReckoning, "operator set the pose");
        Ok(())
    }

    /// The snapshot to publish.
    pub fn snapshot(&self, now_ns: i64) -> PoseSnapshot {
        let mut s = PoseSnapshot::uninitialized(self.map_id.clone(), now_ns);
        if let Some(ekf) = &self.ekf {
            s.initialized = true;
            s.pose = ekf.state();
            s.cov = ekf.covariance();
        }
        s.stamp_ns = self.stamp_ns;
        s.last_fix_ns = self.last_fix_ns;
        s.status = self.status;
        s.seq = self.seq;
        s.landmarks_identified = self.landmarks_identified;
        s.landmark_ids.clone_from(&self.landmark_ids);
        s.fix = self.fix;
        s.ceiling_height_m = self.ceiling_height_m;
        s.place.clone_from(&self.place);
        s
    }

    /// Applies one observation against `map`; on error nothing but the
    /// sequence bookkeeping changes.
    pub fn observe(&mut self, obs: &ObservationInput, map: &MapSnapshot) -> Result<(), ObsError> {
        self.check_order(obs)?;
        let motion = self.check_motion(obs)?;
        if let Err(e) = self.resolve_colours(obs, map) {
            self.last_seq = Some(obs.seq);
            return Err(e);
        }
        self.last_seq = Some(obs.seq);
        self.last_odom = Some((obs.capture_ns, obs.odometry));
        self.last_source = Some(obs.source);
        self.seq = obs.seq;
        self.stamp_ns = Some(obs.capture_ns);
        if let (Some(ekf), Some(u)) = (&mut self.ekf, &motion) {
            if let Err(e) = ekf.predict(u) {
                tracing::warn!(robot = %self.robot_id, seq = obs.seq, error = %e, "prediction skipped");
            }
            self.reloc.predict(u);
        }
        if let Some(ev) = &obs.place
            && let Some(view) = self.places.decide(&self.robot_id, ev)
        {
            self.place = Some(view);
        }
        self.apply_landmarks(map, obs.capture_ns);
        self.update_status(obs.capture_ns);
        Ok(())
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
                "out_of_order",
                "seq",
                format!("{what} sequence number {} (last applied {last})", obs.seq),
            ));
        }
        if let Some((t0, _)) = &self.last_odom
            && obs.capture_ns <= *t0
        {
            return Err(ObsError::new(
                "out_of_order",
                "capture_time",
                "capture time is not after the previous observation's",
            ));
        }
        Ok(())
    }

    /// The odometry increment since the last observation, refused (and the
    /// baseline moved to this reading) when it is more than the robot can do.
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
        let dt = (obs.capture_ns - t0) as f64 * 1e-9;
        let c = &self.config;
        let max_s = c.max_speed_m_s * dt + c.jump_slack_m;
        let max_w = c.max_turn_rate_rad_s * dt + c.jump_slack_rad;
        let params = MotionParams {
            max_step_m: max_s,
            ..MotionParams::default()
        };
        let distance = (obs.odometry.x - prev.x).hypot(obs.odometry.y - prev.y);
        let u = MotionInput::from_odometry_with(prev, &obs.odometry, &params).ok();
        let omega = u.as_ref().map_or(0.0, |u| u.omega);
        if u.is_none() || distance > max_s || omega.abs() > max_w {
            self.last_seq = Some(obs.seq);
            self.last_odom = Some((obs.capture_ns, obs.odometry));
            self.last_source = Some(obs.source);
            self.visual.reset();
            tracing::warn!(robot = %self.robot_id, seq = obs.seq, distance, omega, dt, "odometry jump refused; baseline reset");
            return Err(ObsError::new(
                "odometry_jump",
                obs.source.field(),
                format!(
                    "odometry moved {distance:.3} m and {:.3} rad in {dt:.3} s, more than the robot can (limits {max_s:.3} m, {max_w:.3} rad); prediction skipped and odometry baseline reset",
                    omega.abs()
                ),
            ));
        }
        Ok(u.map(|u| {
            self.visual
                .fuse(&self.robot_id, obs.seq, u, obs.visual.as_ref(), &params)
        }))
    }

    fn resolve_colours(
        &mut self,
        obs: &ObservationInput,
        map: &MapSnapshot,
    ) -> Result<(), ObsError> {
        self.detections.clear();
        for (i, led) in obs.leds.iter().enumerate() {
            let Some(&colour) = map.palette.get(&led.colour) else {
                return Err(ObsError::new(
                    "unknown_colour",
                    format!("leds[{i}].colour"),
                    format!("`{}` is not in the palette of map `{}`", led.colour, map.id),
                ));
            };
            self.detections.push(Detection {
                bearing: led.bearing,
                colour,
                area_px: led.area_px,
                sigma_rad: led.sigma_rad,
            });
        }
        Ok(())
    }

    /// Identifies landmarks and feeds fixes or single-LED points to the EKF.
    fn apply_landmarks(&mut self, map: &MapSnapshot, stamp_ns: i64) {
        self.landmarks_identified = 0;
        self.landmark_ids.clear();
        self.fix = None;
        self.ceiling_height_m = None;
        if self.detections.is_empty() {
            return;
        }
        let prediction = self.ekf.as_ref().map(|e| (e.state(), e.covariance()));
        let restricted = self.restricted_index(map);
        let index = restricted.as_deref().unwrap_or(&map.index);
        let mut id = identify(
            index,
            &self.detections,
            &self.mount,
            prediction.as_ref().map(|(x, p)| (x, p)),
            &self.identify_params,
        );
        if restricted.is_some()
            && prediction.is_some()
            && id.sightings.is_empty()
            && id.points.is_empty()
        {
            // The recognized room's landmarks do not fit where the filter thinks the robot is (it
            // was carried away): identify them without the prediction, and let the gate and the
            // relocalizer judge the fixes.
            id = identify(
                index,
                &self.detections,
                &self.mount,
                None,
                &self.identify_params,
            );
        }
        self.landmarks_identified =
            u32::try_from(id.sightings.len() + id.points.len()).unwrap_or(u32::MAX);
        if id.rejected.ambiguous > 0 {
            tracing::debug!(robot = %self.robot_id, clusters = id.rejected.ambiguous, "ambiguous landmark signature; refused to guess");
        }
        if id.rejected.combined_inconsistent {
            tracing::debug!(robot = %self.robot_id, "landmarks in view disagree; no fix from this frame");
        }
        let landmarks = id.sightings.iter().map(|s| s.landmark);
        for i in landmarks.chain(id.points.iter().map(|p| p.landmark)) {
            let lid = &index.landmark(i).id;
            if !self.landmark_ids.contains(lid) {
                self.landmark_ids.push(lid.clone());
            }
        }
        let identified = id.sightings.iter().map(|s| s.landmark);
        self.ceiling_height_m = ceiling_height(
            index,
            identified.chain(id.points.iter().map(|p| p.landmark)),
            self.mount.offset_m.z,
        );
        if let Some(fix) = &id.combined {
            self.fix = Some((fix.pose, fix.cov));
            self.apply_fix(fix.pose, fix.cov, stamp_ns);
        }
        // Lone LEDs are not part of the combined fix: each updates the
        // filter through its bearing (gated inside the EKF).
        if let Some(ekf) = &mut self.ekf {
            for p in &id.points {
                if ekf
                    .update_point(&p.map_xy, &p.base_xy, &p.cov)
                    .is_accepted()
                {
                    self.last_fix_ns = Some(stamp_ns);
                }
            }
        }
    }

    /// Once the robot's words recognize its place, identification is restricted to the landmarks
    /// of that place and its neighbours, so maps may reuse colour signatures in different rooms:
    /// an uninitialized or lost robot is located in the right room, and a robot carried to another
    /// room is relocalized by that room's fixes. Without a recognized place (no words, unknown, or a
    /// place listing no landmarks) every landmark of the map is a candidate.
    fn restricted_index(&mut self, map: &MapSnapshot) -> Option<Arc<crate::locate::LandmarkIndex>> {
        let place = self.place.as_ref()?.id.clone()?;
        let index = self.places.place_index(&place, map)?;
        tracing::debug!(robot = %self.robot_id, place, "identifying among the recognized place's landmarks");
        Some(index)
    }

    fn apply_fix(&mut self, z: Vector3<f64>, r: Matrix3<f64>, stamp_ns: i64) {
        let Some(ekf) = &mut self.ekf else {
            match Ekf::new(z, r, self.ekf_params) {
                Ok(ekf) => {
                    self.ekf = Some(ekf);
                    self.last_fix_ns = Some(stamp_ns);
                    tracing::info!(robot = %self.robot_id, x = z.x, y = z.y, theta = z.z, "initialized from a landmark fix");
                }
                Err(e) => {
                    tracing::debug!(robot = %self.robot_id, error = %e, "fix unusable for initialization")
                }
            }
            return;
        };
        match ekf.update_pose(&z, &r) {
            UpdateOutcome::Accepted { .. } => {
                self.reloc.on_accepted_fix();
                self.last_fix_ns = Some(stamp_ns);
            }
            UpdateOutcome::Gated { mahalanobis2 } => {
                tracing::debug!(robot = %self.robot_id, mahalanobis2, "landmark fix gated as an outlier");
                if let Some((x, p)) = self.reloc.on_gated_fix(&z, &r) {
                    if let Err(e) = ekf.reset(x, p) {
                        tracing::warn!(robot = %self.robot_id, error = %e, "relocalization failed");
                        return;
                    }
                    self.last_fix_ns = Some(stamp_ns);
                    tracing::warn!(robot = %self.robot_id, x = x.x, y = x.y, theta = x.z, "relocalized: consistent fixes disagreed with the filter");
                }
            }
            UpdateOutcome::Rejected(reason) => {
                tracing::debug!(robot = %self.robot_id, %reason, "landmark fix rejected");
            }
        }
    }

    fn update_status(&mut self, stamp_ns: i64) {
        let Some(ekf) = &self.ekf else { return };
        let age = self
            .last_fix_ns
            .map(|t| (stamp_ns - t).max(0) as f64 * 1e-9);
        let (status, reason) = self.policy.classify(true, age, &ekf.covariance());
        self.set_status(status, reason);
    }

    fn set_status(&mut self, status: TrackingStatus, reason: &str) {
        if status != self.status {
            tracing::info!(robot = %self.robot_id, from = self.status.as_str(), to = status.as_str(), reason, "status changed");
            self.status = status;
        }
    }
}
