//! Landmarks in a robot's frame: identification against the map (or the recognized place's part
//! of it), the fixes and single-LED points it gives the EKF, and relocalization.

use std::sync::Arc;

use asterism_localize::filter::{Ekf, UpdateOutcome, off_axis_shape};
use asterism_localize::locate::tilt::{TiltParams, TiltSample};
use asterism_localize::locate::{Identification, LandmarkIndex, Sighting, identify};
use nalgebra::{Matrix2, Matrix3, Vector3};

use super::Localizer;
use crate::fleet::map_snapshot::MapSnapshot;
use crate::fleet::visual::ceiling_height;

impl Localizer {
    /// Identifies landmarks and feeds fixes or single-LED points to the EKF.
    pub(super) fn apply_landmarks(&mut self, map: &MapSnapshot, stamp_ns: i64) {
        self.landmarks_identified = 0;
        self.landmark_ids.clear();
        self.fix = None;
        self.ceiling_height_m = None;
        if self.detections.is_empty() {
            return;
        }
        let restricted = self.restricted_index(map);
        let index = restricted.as_deref().unwrap_or(&map.index);
        let id = self.identify_in(index, restricted.is_some());
        self.note_identified(index, &id);
        if let Some(fix) = &id.combined {
            // The solver's covariance knows only the centroid noise: add what it does not see.
            let d = self.ceiling_height_m.unwrap_or(0.0);
            let errors = self.fix_errors.with_survey(map.survey_sigma_m);
            let bearings = id
                .sightings
                .iter()
                .flat_map(|s| s.pairs.iter().map(|&(_, det)| self.detections[det].bearing));
            let shape = off_axis_shape(bearings, fix.pose.z);
            self.fix = Some((fix.pose, errors.single(&fix.cov, d, fix.leds, &shape)));
            let fused = errors.for_ekf(&fix.cov, d, fix.leds, &shape);
            self.note_bias_landmarks(index, &id.sightings);
            // Only a fix the filter took teaches the camera's tilt: a gated one may be a
            // misidentification.
            if self.apply_fix(fix.pose, fused, stamp_ns) {
                self.learn_tilt(index, &id.sightings, &fix.pose, map.survey_sigma_m);
            }
        }
        self.apply_points(&id, stamp_ns);
    }

    /// Identifies the frame's detections in `index`, around the filter's prediction. When the
    /// index is the recognized room's (`restricted`) and nothing fits the prediction, the robot
    /// was carried away: identify again without it, and let the gate and the relocalizer judge
    /// the fixes.
    fn identify_in(&self, index: &LandmarkIndex, restricted: bool) -> Identification {
        let prediction = self.ekf.as_ref().map(|e| (e.state(), e.covariance()));
        let id = identify(
            index,
            &self.detections,
            &self.mount,
            prediction.as_ref().map(|(x, p)| (x, p)),
            &self.identify_params,
        );
        if restricted && prediction.is_some() && id.sightings.is_empty() && id.points.is_empty() {
            return identify(
                index,
                &self.detections,
                &self.mount,
                None,
                &self.identify_params,
            );
        }
        id
    }

    /// Counts what the frame identified and refused, and keeps the ids of the landmarks in view
    /// and the ceiling height they give.
    fn note_identified(&mut self, index: &LandmarkIndex, id: &Identification) {
        self.landmarks_identified =
            u32::try_from(id.sightings.len() + id.points.len()).unwrap_or(u32::MAX);
        self.tally.ambiguous += id.rejected.ambiguous as u64;
        self.tally.inconsistent += u64::from(id.rejected.combined_inconsistent);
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
    }

    /// Lone LEDs are not part of the combined fix: each updates the filter through its bearing
    /// (gated inside the EKF).
    fn apply_points(&mut self, id: &Identification, stamp_ns: i64) {
        if let Some(ekf) = &mut self.ekf {
            for p in &id.points {
                if ekf
                    .update_point(&p.map_xy, &p.base_xy, &p.cov)
                    .is_accepted()
                {
                    self.tally.points_accepted += 1;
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
    fn restricted_index(&mut self, map: &MapSnapshot) -> Option<Arc<LandmarkIndex>> {
        let place = self.place.as_ref()?.id.clone()?;
        let index = self.place_index(&place, map)?;
        tracing::debug!(robot = %self.robot_id, place, "identifying among the recognized place's landmarks");
        Some(index)
    }

    /// The identification index restricted to the landmarks of `place` and of the places adjacent
    /// to it on `map`, built once per place and map version; `None` when those places list no
    /// landmark of the map.
    fn place_index(&mut self, place: &str, map: &MapSnapshot) -> Option<Arc<LandmarkIndex>> {
        if let Some((p, v, index)) = &self.place_index
            && p == place
            && *v == map.version
        {
            return Some(index.clone());
        }
        let ids = self.places.landmarks_near(place)?;
        let index = Arc::new(map.subset(&ids)?);
        self.place_index = Some((place.to_string(), map.version, index.clone()));
        Some(index)
    }

    /// Counts a fixed frame's identified LEDs towards the camera's tilt.
    fn learn_tilt(
        &mut self,
        index: &LandmarkIndex,
        sightings: &[Sighting],
        pose: &Vector3<f64>,
        survey_sigma_m: Option<f64>,
    ) {
        let Some(params) = &self.tilt_params else {
            return;
        };
        let params = TiltParams {
            survey_sigma_m: survey_sigma_m.unwrap_or(params.survey_sigma_m),
            ..*params
        };
        let samples: Vec<TiltSample> = sightings
            .iter()
            .flat_map(|s| {
                let leds = &index.landmark(s.landmark).leds;
                s.pairs
                    .iter()
                    .map(move |&(led, det)| (leds[led].position, det))
            })
            .map(|(map, det)| TiltSample {
                map,
                bearing: self.detections[det].bearing,
                sigma_rad: self.detections[det].sigma_rad,
            })
            .collect();
        let camera = self.mount.offset_m;
        self.tilt
            .add_frame(pose, &camera, &samples, &self.tilt_applied, &params);
    }

    /// With the bias considered, keeps the landmarks of this fix; when it shares none with the
    /// last fix's, the filter's considered bias is another one.
    fn note_bias_landmarks(&mut self, index: &LandmarkIndex, sightings: &[Sighting]) {
        if !self.fix_errors.considered {
            return;
        }
        let ids = || sightings.iter().map(|s| &index.landmark(s.landmark).id);
        if !ids().any(|id| self.bias_landmarks.contains(id))
            && let Some(ekf) = &mut self.ekf
        {
            ekf.new_bias();
        }
        self.bias_landmarks.clear();
        self.bias_landmarks.extend(ids().cloned());
    }

    /// Fuses (or starts the filter with) a fix whose covariance is `white` from fix to fix plus
    /// `shared` with the fixes around it (position, m²); true when the filter accepted it as an
    /// update. A new filter, and the relocalizer's, take the two together.
    fn apply_fix(
        &mut self,
        z: Vector3<f64>,
        (white, shared): (Matrix3<f64>, Matrix2<f64>),
        stamp_ns: i64,
    ) -> bool {
        let mut r = white;
        let mut xy = r.fixed_view_mut::<2, 2>(0, 0);
        xy += shared;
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
            return false;
        };
        match ekf.update_pose_biased(&z, &white, &shared) {
            UpdateOutcome::Accepted { .. } => {
                self.tally.fixes_accepted += 1;
                self.reloc.on_accepted_fix();
                self.last_fix_ns = Some(stamp_ns);
                return true;
            }
            UpdateOutcome::Gated { mahalanobis2 } => {
                self.tally.fixes_gated += 1;
                tracing::debug!(robot = %self.robot_id, mahalanobis2, "landmark fix gated as an outlier");
                if let Some((x, p)) = self.reloc.on_gated_fix(&z, &r) {
                    if let Err(e) = ekf.reset(x, p) {
                        tracing::warn!(robot = %self.robot_id, error = %e, "relocalization failed");
                        return false;
                    }
                    self.last_fix_ns = Some(stamp_ns);
                    self.tally.relocalizations += 1;
                    tracing::warn!(robot = %self.robot_id, x = x.x, y = x.y, theta = x.z, "relocalized: consistent fixes disagreed with the filter");
                }
            }
            UpdateOutcome::Rejected(reason) => {
                self.tally.fixes_rejected += 1;
                tracing::debug!(robot = %self.robot_id, %reason, "landmark fix rejected");
            }
        }
        false
    }
}
