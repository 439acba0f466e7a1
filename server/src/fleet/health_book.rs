//! The evidence about each map's landmarks, gathered from the robots' observations while they
//! localize (see `survey::health`), and the report of landmarks that died, moved or appeared.
//! A watch sums up the verdicts of every map with new evidence once a second; a summary whose
//! died, moved or appeared landmarks differ from the last one goes to the live streams.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, RwLock};

use asterism_localize::filter::TrackingStatus;
use asterism_localize::survey::health::{
    Appeared, HealthFrame, HealthParams, LandmarkHealth, MapHealth, Verdict,
};
use nalgebra::Vector3;

use super::input::ObservationInput;
use super::map_snapshot::MapSnapshot;
use super::snapshot::PoseSnapshot;

/// One observation in this many counts (by sequence number), so the evidence costs the fleet
/// little per observation; at 30 Hz that is still 10 frames a second per robot.
const SAMPLE_EVERY: u64 = 3;

/// How often the watch sums up the maps' verdicts.
pub const SUMMARY_EVERY: std::time::Duration = std::time::Duration::from_secs(1);

/// A map's verdicts summed up: what the live streams tell when landmarks die, move or appear.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct HealthSummary {
    /// The map version the evidence is about.
    pub version: i64,
    /// Landmarks seen where the map has them.
    pub ok: usize,
    /// Landmarks not expected often enough to judge yet.
    pub unobserved: usize,
    /// Landmarks that died, by id.
    pub died: Vec<String>,
    /// Landmarks that moved, by id.
    pub moved: Vec<String>,
    /// Places where LEDs appeared that no landmark explains.
    pub appeared: usize,
}

impl HealthSummary {
    /// The summary of a report of map version `version`.
    pub fn of(version: i64, report: &(Vec<LandmarkHealth>, Vec<Appeared>)) -> Self {
        let mut s = Self {
            version,
            appeared: report.1.len(),
            ..Self::default()
        };
        for l in &report.0 {
            match l.verdict {
                Verdict::Ok => s.ok += 1,
                Verdict::Unobserved => s.unobserved += 1,
                Verdict::Died => s.died.push(l.id.clone()),
                Verdict::Moved(_) => s.moved.push(l.id.clone()),
            }
        }
        s
    }

    /// Whether the two tell of different died, moved or appeared landmarks.
    fn differs(&self, other: &Self) -> bool {
        (self.version, &self.died, &self.moved, self.appeared)
            != (other.version, &other.died, &other.moved, other.appeared)
    }
}

/// One map's evidence and its last summary.
#[derive(Debug)]
struct MapEntry {
    version: i64,
    health: MapHealth,
    /// Evidence arrived since the last summary.
    fresh: bool,
    last: HealthSummary,
}

impl MapEntry {
    fn new(version: i64) -> Self {
        Self {
            version,
            health: MapHealth::default(),
            fresh: false,
            last: HealthSummary {
                version,
                ..HealthSummary::default()
            },
        }
    }

    /// Starts afresh when the map changed to `version`: evidence about its old positions no
    /// longer applies. The last summary stays, so the streams hear that its verdicts are gone.
    fn follow(&mut self, version: i64) {
        if self.version != version {
            let last = std::mem::take(&mut self.last);
            *self = Self {
                fresh: true,
                last,
                ..Self::new(version)
            };
        }
    }
}

/// Locks one map's entry (a poisoned lock only means an observer panicked: the evidence stands).
fn lock(entry: &Mutex<MapEntry>) -> std::sync::MutexGuard<'_, MapEntry> {
    entry.lock().unwrap_or_else(|e| e.into_inner())
}

/// Every map's evidence, each map under a lock of its own (the robots of one map, its summary and
/// its scrapes wait only for each other).
#[derive(Debug, Default)]
pub struct HealthBook {
    maps: RwLock<HashMap<String, Arc<Mutex<MapEntry>>>>,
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
        let entry = self.entry(map);
        let mut entry = lock(&entry);
        entry.follow(map.version);
        entry
            .health
            .observe(&frame, map.index.landmarks(), &self.params);
        entry.fresh = true;
    }

    /// The summary of `map` when evidence arrived since the last one and its died, moved or
    /// appeared landmarks changed; `None` otherwise.
    pub fn changed_summary(&self, map: &MapSnapshot) -> Option<HealthSummary> {
        let entry = self.existing(&map.id)?;
        let mut entry = lock(&entry);
        entry.follow(map.version);
        if !std::mem::take(&mut entry.fresh) {
            return None;
        }
        let report = entry.health.report(map.index.landmarks(), &self.params);
        let summary = HealthSummary::of(map.version, &report);
        if !summary.differs(&entry.last) {
            return None;
        }
        entry.last = summary.clone();
        Some(summary)
    }

    /// The report of `map`: each landmark's verdict, and where LEDs appeared.
    pub fn report(&self, map: &MapSnapshot) -> (Vec<LandmarkHealth>, Vec<Appeared>) {
        let landmarks = map.index.landmarks();
        if let Some(entry) = self.existing(&map.id) {
            let entry = lock(&entry);
            if entry.version == map.version {
                return entry.health.report(landmarks, &self.params);
            }
        }
        MapHealth::default().report(landmarks, &self.params)
    }

    /// Forgets the evidence of `map` (a fresh start after the site changed); the next summary
    /// tells the streams its verdicts are gone.
    pub fn reset(&self, map: &str) {
        if let Some(entry) = self.existing(map) {
            let mut entry = lock(&entry);
            entry.health = MapHealth::default();
            entry.fresh = true;
        }
    }

    /// Forgets `map` altogether (it was deleted).
    pub fn remove(&self, map: &str) {
        self.maps
            .write()
            .unwrap_or_else(|e| e.into_inner())
            .remove(map);
    }

    /// The entry of `map`, if it has one.
    fn existing(&self, map: &str) -> Option<Arc<Mutex<MapEntry>>> {
        let maps = self.maps.read().unwrap_or_else(|e| e.into_inner());
        maps.get(map).cloned()
    }

    /// The entry of `map`, made at its version when it has none.
    fn entry(&self, map: &MapSnapshot) -> Arc<Mutex<MapEntry>> {
        if let Some(entry) = self.existing(&map.id) {
            return entry;
        }
        let mut maps = self.maps.write().unwrap_or_else(|e| e.into_inner());
        maps.entry(map.id.clone())
            .or_insert_with(|| Arc::new(Mutex::new(MapEntry::new(map.version))))
            .clone()
    }
}
