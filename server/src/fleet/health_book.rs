//! The evidence about each map's landmarks, gathered from the robots' observations while they
//! localize (see `survey::health`), and the report of landmarks that died, moved or appeared.

use std::collections::HashMap;
use std::sync::Mutex;

use nalgebra::Vector3;

use super::input::ObservationInput;
use super::map_snapshot::MapSnapshot;
use super::snapshot::PoseSnapshot;
use crate::filter::TrackingStatus;
use crate::survey::health::{Appeared, HealthFrame, HealthParams, LandmarkHealth, MapHealth};

/// One observation in this many counts (by sequence number), so the evidence costs the fleet
/// little per observation; at 30 Hz that is still 10 frames a second per robot.
const SAMPLE_EVERY: u64 = 3;

/// Every map's evidence.
#[derive(Debug, Default)]
pub struct HealthBook {
    maps: Mutex<HashMap<String, (i64, MapHealth)>>,
    params: HealthParams,
}

impl HealthBook {
    /// Adds an applied observation and the pose it gave, when the robot was tracking on `map`.
    pub fn observe(
        &self,
        map: &MapSnapshot,
        pose: &PoseSnapshot,
        obs: &ObservationInput,
        camera: &Vector3<f64>,
    ) {
        if !obs.seq.is_multiple_of(SAMPLE_EVERY)
            || !pose.initialized
            || pose.status != TrackingStatus::Tracking
        {
            return;
        }
        let xy = pose.cov.fixed_view::<2, 2>(0, 0).into_owned();
        let sigma = xy.symmetric_eigenvalues().max().max(0.0).sqrt();
        let detections: Vec<(Vector3<f64>, u16)> = obs
            .leds
            .iter()
            .filter_map(|l| Some((l.bearing, *map.palette.get(&l.colour)?)))
            .collect();
        let frame = HealthFrame {
            pose: pose.pose,
            pose_sigma_m: sigma,
            camera: *camera,
            detections: &detections,
            identified: &pose.landmark_ids,
        };
        let mut maps = self.maps.lock().unwrap_or_else(|e| e.into_inner());
        let entry = maps
            .entry(map.id.clone())
            .or_insert_with(|| (map.version, MapHealth::default()));
        if entry.0 != map.version {
            // The map changed: evidence about its old positions no longer applies.
            *entry = (map.version, MapHealth::default());
        }
        entry.1.observe(&frame, map.index.landmarks(), &self.params);
    }

    /// The report of `map`: each landmark's verdict, and where LEDs appeared.
    pub fn report(&self, map: &MapSnapshot) -> (Vec<LandmarkHealth>, Vec<Appeared>) {
        let maps = self.maps.lock().unwrap_or_else(|e| e.into_inner());
        let empty = MapHealth::default();
        let health = match maps.get(&map.id) {
            Some((version, h)) if *version == map.version => h,
            _ => &empty,
        };
        health.report(map.index.landmarks(), &self.params)
    }

    /// Forgets the evidence of `map` (a fresh start after the site changed).
    pub fn reset(&self, map: &str) {
        self.maps
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .remove(map);
    }
}
