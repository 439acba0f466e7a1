//! Survey recording: while a survey of a map is open, every observation a robot on that map has
//! applied is kept as a survey frame (odometry, camera offset, LED bearings with colour). Robot
//! actors hand frames over without waiting; one task writes them to the store in batches.

use std::collections::{HashMap, HashSet};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, RwLock};
use std::time::Duration;

use nalgebra::Vector3;
use tokio::sync::mpsc;
use tokio::task::JoinHandle;

use super::input::ObservationInput;
use crate::store::{Store, SurveyFrameRow};

/// Frames waiting for the writer before robots' frames are dropped (and counted).
pub const CHANNEL_FRAMES: usize = 16_384;

/// Time between the writer's batches.
const FLUSH_EVERY: Duration = Duration::from_millis(250);

/// What the writer is handed.
#[derive(Debug)]
enum Item {
    /// A frame of a survey.
    Frame(String, SurveyFrameRow),
    /// Store what came before, then answer whether all of it is stored.
    Flush(tokio::sync::oneshot::Sender<bool>),
}

/// The surveys recording, and those that never record again (being solved or solved).
#[derive(Debug, Default)]
struct Recording {
    /// Survey id by map id.
    by_map: HashMap<String, String>,
    /// Surveys ended by a solve: opening them again does nothing (a pass over the database that
    /// read them as recording before the solve cannot reopen them).
    ended: HashSet<String>,
}

/// Open surveys by map, and the way to the writer.
#[derive(Debug, Default)]
pub struct SurveyRecorder {
    /// Survey id by map id, and the surveys ended for good.
    open: RwLock<Recording>,
    /// `open.len()`, read on every observation without the lock.
    count: AtomicUsize,
    tx: Option<mpsc::Sender<Item>>,
    dropped: AtomicU64,
    /// Tells the writer to write what it holds and end.
    stop: Arc<tokio::sync::Notify>,
}

impl SurveyRecorder {
    /// A recorder whose frames `store` keeps, and the writer task (which ends once the recorder
    /// and every clone of its sender are dropped, after writing what it holds).
    pub fn spawn(store: Store) -> (Arc<Self>, JoinHandle<()>) {
        let (tx, rx) = mpsc::channel(CHANNEL_FRAMES);
        let recorder = Arc::new(Self {
            tx: Some(tx),
            ..Self::default()
        });
        let stop = recorder.stop.clone();
        (recorder, tokio::spawn(write(store, rx, stop)))
    }

    /// Makes the writer store the frames it was handed and end (at shutdown, after the robots
    /// stopped).
    pub fn finish(&self) {
        self.stop.notify_one();
    }

    /// Starts recording `survey` for the robots of `map` (replacing an open one).
    pub fn open(&self, map: &str, survey: &str) {
        let mut open = self.open.write().unwrap_or_else(|e| e.into_inner());
        if open.ended.contains(survey) {
            return;
        }
        open.by_map.insert(map.to_owned(), survey.to_owned());
        self.count.store(open.by_map.len(), Ordering::Release);
    }

    /// Stops recording `survey` (if it is the one open on its map). Once this returns, no frame
    /// of it is handed to the writer any more.
    pub fn close(&self, survey: &str) {
        let mut open = self.open.write().unwrap_or_else(|e| e.into_inner());
        open.by_map.retain(|_, s| s != survey);
        self.count.store(open.by_map.len(), Ordering::Release);
    }

    /// Stops recording `survey` for good (it is being solved): it is never opened again.
    pub fn end(&self, survey: &str) {
        let mut open = self.open.write().unwrap_or_else(|e| e.into_inner());
        open.by_map.retain(|_, s| s != survey);
        open.ended.insert(survey.to_owned());
        self.count.store(open.by_map.len(), Ordering::Release);
    }

    /// The survey recording on `map`, if any.
    pub fn survey_of(&self, map: &str) -> Option<String> {
        if self.count.load(Ordering::Acquire) == 0 {
            return None;
        }
        let open = self.open.read().unwrap_or_else(|e| e.into_inner());
        open.by_map.get(map).cloned()
    }

    /// Waits until every frame handed over before the call is stored (before a survey is
    /// solved); false when some could not be written (they are kept and tried again).
    pub async fn flush(&self) -> bool {
        match &self.tx {
            Some(tx) => super::history::flush_barrier(tx, Item::Flush).await,
            None => true,
        }
    }

    /// Keeps `obs` of `robot` (camera at `camera`, base frame) when a survey of `map` is open.
    pub fn record(&self, map: &str, robot: &str, obs: &ObservationInput, camera: &Vector3<f64>) {
        let Some(tx) = &self.tx else {
            return;
        };
        if self.count.load(Ordering::Acquire) == 0 {
            return;
        }
        // Held until the frame is handed over, so a `close` that returned has no frame of its
        // survey still on the way to the writer (the flush after it stores them all).
        let open = self.open.read().unwrap_or_else(|e| e.into_inner());
        let Some(survey) = open.by_map.get(map).cloned() else {
            return;
        };
        let row = SurveyFrameRow {
            robot_id: robot.to_owned(),
            capture_ns: obs.capture_ns,
            odom: [obs.odometry.x, obs.odometry.y, obs.odometry.theta],
            camera: [camera.x, camera.y, camera.z],
            leds: obs
                .leds
                .iter()
                .map(|l| {
                    (
                        l.colour.clone(),
                        l.bearing.x,
                        l.bearing.y,
                        l.bearing.z,
                        l.sigma_rad,
                    )
                })
                .collect(),
        };
        if tx.try_send(Item::Frame(survey, row)).is_err() {
            let n = self.dropped.fetch_add(1, Ordering::Relaxed) + 1;
            if n.is_power_of_two() {
                tracing::warn!(dropped = n, "survey frames dropped: the writer is behind");
            }
        }
    }
}

/// Writes frames in batches per survey until the channel closes or `stop` is notified.
async fn write(store: Store, mut rx: mpsc::Receiver<Item>, stop: Arc<tokio::sync::Notify>) {
    let mut pending: HashMap<String, Vec<SurveyFrameRow>> = HashMap::new();
    let mut tick = tokio::time::interval(FLUSH_EVERY);
    loop {
        tokio::select! {
            item = rx.recv() => match item {
                Some(Item::Frame(survey, row)) => pending.entry(survey).or_default().push(row),
                Some(Item::Flush(done)) => {
                    let _ = done.send(flush(&store, &mut pending).await);
                }
                None => break,
            },
            _ = tick.tick() => {
                flush(&store, &mut pending).await;
            }
            () = stop.notified() => break,
        }
    }
    while let Ok(item) = rx.try_recv() {
        match item {
            Item::Frame(survey, row) => pending.entry(survey).or_default().push(row),
            Item::Flush(done) => {
                let _ = done.send(flush(&store, &mut pending).await);
            }
        }
    }
    flush(&store, &mut pending).await;
}

/// Most frames kept per survey for a retry after failed writes; older ones are dropped.
const MAX_RETAINED: usize = 100_000;

/// Writes every survey's pending frames; whether all were stored. Frames whose write failed stay
/// pending for the next flush (the newest [`MAX_RETAINED`] per survey), except those of a survey
/// deleted meanwhile (its foreign key fails), which are not wanted.
async fn flush(store: &Store, pending: &mut HashMap<String, Vec<SurveyFrameRow>>) -> bool {
    let mut all = true;
    let mut kept = HashMap::new();
    for (survey, mut rows) in pending.drain() {
        let Err(e) = store.add_survey_frames(&survey, &rows).await else {
            continue;
        };
        let gone = e
            .as_database_error()
            .is_some_and(|d| d.is_foreign_key_violation());
        if gone {
            tracing::warn!(survey = %survey, frames = rows.len(), "survey frames not stored: the survey is gone");
            continue;
        }
        all = false;
        if rows.len() > MAX_RETAINED {
            let drop = rows.len() - MAX_RETAINED;
            rows.drain(..drop);
            tracing::warn!(survey = %survey, dropped = drop, "survey frame backlog too long; oldest frames dropped");
        }
        tracing::warn!(survey = %survey, frames = rows.len(), error = %e, "survey frames not stored; kept for the next try");
        kept.insert(survey, rows);
    }
    *pending = kept;
    all
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Frames whose write fails stay pending for the next flush and the flush says so; the
    /// frames of a survey that is gone (its foreign key fails) are dropped.
    #[tokio::test]
    async fn frames_that_fail_to_write_are_kept_and_those_of_a_gone_survey_are_not() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join("r.db")).await.unwrap();
        let row = SurveyFrameRow {
            robot_id: "rb".into(),
            capture_ns: 1,
            odom: [0.0; 3],
            camera: [0.0; 3],
            leds: vec![("red".into(), 0.0, 0.0, 1.0, 0.01)],
        };
        let mut pending = HashMap::from([("gone".to_owned(), vec![row.clone()])]);
        assert!(flush(&store, &mut pending).await, "nothing left to store");
        assert!(pending.is_empty(), "a gone survey's frames are not kept");
        store.close().await;
        pending.insert("s-1".into(), vec![row.clone(), row]);
        assert!(!flush(&store, &mut pending).await, "the database is closed");
        assert_eq!(pending["s-1"].len(), 2, "kept for the next try");
    }

    #[test]
    fn a_survey_ended_by_its_solve_is_never_opened_again() {
        let recorder = SurveyRecorder::default();
        recorder.open("lab", "s-1");
        assert_eq!(recorder.survey_of("lab").as_deref(), Some("s-1"));
        recorder.close("s-1");
        assert_eq!(recorder.survey_of("lab"), None);
        // Closed (deleted, or stopped elsewhere) it may open again; ended it may not.
        recorder.open("lab", "s-1");
        recorder.end("s-1");
        assert_eq!(recorder.survey_of("lab"), None);
        recorder.open("lab", "s-1");
        assert_eq!(
            recorder.survey_of("lab"),
            None,
            "a pass that read it as recording"
        );
        recorder.open("lab", "s-2");
        assert_eq!(recorder.survey_of("lab").as_deref(), Some("s-2"));
    }
}
