//! The localization of one robot, without the task around it: EKF prediction with the motion the
//! [`Session`](super::session::Session) accepted, landmark identification, fixes, relocalization,
//! tracking status and the robot's place memory.
//!
//! Plain synchronous code over the pure maths in `filter`, `locate` and `places`, built from plain
//! values, so it is tested without a runtime.

mod landmarks;
#[cfg(test)]
mod tests;

use std::sync::Arc;

use asterism_localize::filter::{
    Ekf, EkfParams, MotionInput, Relocalizer, StatusPolicy, TrackingStatus,
};
use asterism_localize::locate::tilt::{self, TiltCalibration, TiltEstimate, TiltParams};
use asterism_localize::locate::{Detection, IdentifyParams, LandmarkIndex};
use asterism_model::{CameraMount, Pose2};
use nalgebra::{Matrix3, Vector2, Vector3};

use super::input::{ObsCode, ObsError, ObservationInput};
use super::map_snapshot::MapSnapshot;
use super::params::FilterConfig;
use super::snapshot::{PoseSnapshot, matrix_from_row_major};
use crate::metrics::Tally;
use crate::places::{PlaceMemory, PlaceView};
use crate::store::StoredPose;

/// The filter state of one robot and everything needed to update it.
pub struct Localizer {
    robot_id: Arc<str>,
    map_id: Arc<str>,
    ekf_params: EkfParams,
    policy: StatusPolicy,
    identify_params: IdentifyParams,
    /// The server's `[filter]` error magnitudes.
    site_errors: asterism_localize::filter::FixErrors,
    /// The magnitudes for this robot's stream (its declared errors applied).
    fix_errors: asterism_localize::filter::FixErrors,
    ekf: Option<Ekf>,
    reloc: Relocalizer,
    mount: CameraMount,
    ceiling_height_m: Option<f64>,
    places: PlaceMemory,
    place: Option<PlaceView>,
    /// The identification index of the recognized place: (place, map version, index).
    place_index: Option<(String, i64, Arc<LandmarkIndex>)>,
    last_fix_ns: Option<i64>,
    stamp_ns: Option<i64>,
    status: TrackingStatus,
    seq: u64,
    landmarks_identified: u32,
    landmark_ids: Vec<String>,
    /// The landmarks of the last fix given to the filter: a fix sharing none of them carries
    /// another shared error.
    bias_landmarks: Vec<String>,
    fix: Option<(Vector3<f64>, Matrix3<f64>)>,
    detections: Vec<Detection>,
    /// What happened since the last [`Localizer::take_tally`], for the metrics.
    tally: Tally,
    /// How the camera's tilt is learned (`None`: not at all).
    tilt_params: Option<TiltParams>,
    /// The camera's tilt learned so far (reset when the robot's mount changes).
    tilt: TiltCalibration,
    /// The tilt correction applied to the current observation's bearings, rad.
    tilt_applied: Vector2<f64>,
    /// The camera mount the learned tilt belongs to: the stored one, else the first stream's. A
    /// stream that declares another forgets the tilt.
    tilt_mount: Option<CameraMount>,
}

impl Localizer {
    /// The localizer of `robot_id` on map `map_id` with the filter settings `config` (checked by
    /// `FilterConfig::validate` at start), restored from its last stored pose when there is one.
    pub fn new(
        robot_id: Arc<str>,
        map_id: Arc<str>,
        config: &FilterConfig,
        restored: Option<&StoredPose>,
    ) -> Self {
        let ekf_params = config.ekf_params();
        let mut localizer = Self {
            robot_id,
            map_id,
            reloc: Relocalizer::new(config.relocalizer_params(), ekf_params)
                .expect("relocalizer parameters validated at start"),
            policy: config.status_policy(),
            identify_params: config.identify_params(),
            site_errors: config.fix_errors(),
            fix_errors: config.fix_errors(),
            ekf_params,
            ekf: None,
            mount: CameraMount::default(),
            ceiling_height_m: None,
            places: PlaceMemory::default(),
            place: None,
            place_index: None,
            last_fix_ns: None,
            stamp_ns: None,
            status: TrackingStatus::Uninitialized,
            seq: 0,
            landmarks_identified: 0,
            landmark_ids: Vec::new(),
            bias_landmarks: Vec::new(),
            tally: Tally::default(),
            fix: None,
            detections: Vec::new(),
            tilt_params: config.tilt_params(),
            tilt: TiltCalibration::default(),
            tilt_applied: Vector2::zeros(),
            tilt_mount: None,
        };
        if let Some(p) = restored {
            localizer.restore(p);
        }
        localizer
    }

    fn restore(&mut self, p: &StoredPose) {
        if let Some(state) = &p.camera_tilt
            && let Some(t) = TiltCalibration::from_state(state)
        {
            self.tilt = t;
            self.tilt_mount = state.mount.map(mount_from);
        }
        let cov = matrix_from_row_major(&p.covariance);
        match Ekf::new(Vector3::new(p.x, p.y, p.theta), cov, self.ekf_params) {
            Ok(ekf) => {
                self.ekf = Some(ekf);
                self.stamp_ns = Some(p.stamp_ns);
                self.last_fix_ns = p.last_fix_ns;
                self.status = TrackingStatus::DeadReckoning;
            }
            Err(e) => {
                tracing::warn!(robot = %self.robot_id, error = %e, "stored pose unusable; starting uninitialized");
            }
        }
    }

    /// The camera mount of the robot's current stream, what it declared about its bearings'
    /// errors, its frame rate (Hz) and how far its IR trigger reaches.
    pub fn set_stream(
        &mut self,
        mount: CameraMount,
        declared: &asterism_localize::filter::DeclaredErrors,
        frame_rate_hz: f64,
        reach: Option<asterism_localize::locate::IrReach>,
    ) {
        self.identify_params.ir_reach = reach;
        // The tilt was learned with the stored mount or this server's earlier streams' (a state
        // stored without its mount takes the first stream's as that one).
        if self.tilt_mount.as_ref().is_some_and(|m| *m != mount)
            && self.tilt != TiltCalibration::default()
        {
            tracing::info!(robot = %self.robot_id, "camera mount changed; its learned tilt is forgotten");
            self.tilt = TiltCalibration::default();
        }
        self.tilt_mount = Some(mount);
        self.mount = mount;
        self.fix_errors = self.site_errors.for_robot(declared, frame_rate_hz);
        if let Some(p) = &mut self.tilt_params {
            p.rocking_sigma_rad = self.fix_errors.rocking_sigma_rad;
            p.rocking_frames = self.fix_errors.rocking_fixes;
        }
    }

    /// What the camera's self-calibration learned, to store with the last pose (self-calibration
    /// on).
    pub fn tilt_state(&self) -> Option<tilt::TiltState> {
        self.tilt_params.is_some().then(|| tilt::TiltState {
            mount: self.tilt_mount.as_ref().map(mount_array),
            ..self.tilt.state()
        })
    }

    /// The camera tilt learned from the robot's fixes, when self-calibration is on.
    pub fn tilt_estimate(&self) -> Option<TiltEstimate> {
        self.tilt_params.as_ref().map(|p| self.tilt.estimate(p))
    }

    /// The camera mount of the robot's current stream.
    pub fn mount(&self) -> &CameraMount {
        &self.mount
    }

    /// An operator's pose (map frame) replaces the estimate (the caller validated it).
    pub fn set_pose(&mut self, pose: Pose2, cov: Matrix3<f64>, now_ns: i64) -> Result<(), String> {
        let ekf = Ekf::new(pose.to_vector(), cov, self.ekf_params).map_err(|e| e.to_string())?;
        self.ekf = Some(ekf);
        self.reloc.clear();
        // The stamp stays on the edge clock when there is one.
        self.stamp_ns = Some(self.stamp_ns.unwrap_or(now_ns));
        tracing::info!(robot = %self.robot_id, x = pose.x, y = pose.y, theta = pose.theta, "pose set by operator");
        self.set_status(TrackingStatus::DeadReckoning, "operator set the pose");
        Ok(())
    }

    /// The snapshot to publish.
    pub fn snapshot(&self, now_ns: i64) -> PoseSnapshot {
        let mut s = PoseSnapshot::uninitialized(self.map_id.clone(), now_ns);
        if let Some(ekf) = &self.ekf {
            s.initialized = true;
            s.pose = Pose2::from_vector(&ekf.state());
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
        s.tilt = self.tilt_estimate();
        s
    }

    /// Looks up the observation's LED colours in `map`'s palette; refused (and nothing changes)
    /// when one is not in it. Call before [`apply`](Self::apply).
    pub fn resolve_colours(
        &mut self,
        obs: &ObservationInput,
        map: &MapSnapshot,
    ) -> Result<(), ObsError> {
        self.detections.clear();
        self.tilt_applied = self
            .tilt_estimate()
            .map_or(Vector2::zeros(), |e| e.tilt_rad);
        let turn = tilt::rotation(&self.tilt_applied);
        for (i, led) in obs.leds.iter().enumerate() {
            let Some(&colour) = map.palette.get(&led.colour) else {
                return Err(ObsError::new(
                    ObsCode::UnknownColour,
                    format!("leds[{i}].colour"),
                    format!("`{}` is not in the palette of map `{}`", led.colour, map.id),
                ));
            };
            self.detections.push(Detection {
                bearing: turn * led.bearing,
                colour,
                area_px: led.area_px,
                sigma_rad: led.sigma_rad,
            });
        }
        Ok(())
    }

    /// Applies one observation whose session checks passed: predicts with `motion`, decides on
    /// its place evidence, identifies its landmarks (resolved by
    /// [`resolve_colours`](Self::resolve_colours)) and updates the status.
    pub fn apply(
        &mut self,
        obs: &ObservationInput,
        motion: Option<&MotionInput>,
        map: &MapSnapshot,
    ) {
        self.seq = obs.seq;
        self.stamp_ns = Some(obs.capture_ns);
        if let (Some(ekf), Some(u)) = (&mut self.ekf, motion) {
            if let Err(e) = ekf.predict(u) {
                tracing::warn!(robot = %self.robot_id, seq = obs.seq, error = %e, "prediction skipped");
            }
            self.reloc.predict(u);
        }
        if let Some(ev) = &obs.place
            && let Some(view) = self.places.decide(&self.robot_id, ev)
        {
            self.count_place(&view);
            self.place = Some(view);
        }
        self.apply_landmarks(map, obs.capture_ns);
        self.update_status(obs.capture_ns);
    }

    /// What was counted since the last call: fixes, refusals, relocalizations, place decisions.
    pub fn take_tally(&mut self) -> Tally {
        std::mem::take(&mut self.tally)
    }

    fn count_place(&mut self, view: &PlaceView) {
        use asterism_localize::places::DecisionStatus;
        match view.status {
            DecisionStatus::Known => self.tally.places_known += 1,
            DecisionStatus::Unknown => self.tally.places_unknown += 1,
            DecisionStatus::ProbableNewPlace => self.tally.places_new += 1,
        }
    }

    fn update_status(&mut self, stamp_ns: i64) {
        let Some(ekf) = &self.ekf else { return };
        let age = self
            .last_fix_ns
            .map(|t| asterism_model::time::ns_to_s((stamp_ns - t).max(0)));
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

/// A mount as the stored tilt state keeps it: offset x, y, z (m), roll, pitch, yaw (rad).
fn mount_array(m: &CameraMount) -> [f64; 6] {
    let o = m.offset_m;
    [o.x, o.y, o.z, m.roll_rad, m.pitch_rad, m.yaw_rad]
}

/// The mount of [`mount_array`]'s numbers.
fn mount_from(a: [f64; 6]) -> CameraMount {
    CameraMount {
        offset_m: Vector3::new(a[0], a[1], a[2]),
        roll_rad: a[3],
        pitch_rad: a[4],
        yaw_rad: a[5],
    }
}
