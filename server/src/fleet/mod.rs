//! The fleet: one actor per robot, the maps they localize against, and the
//! pose-history writer.
//!
//! The registries below are locked only when robots or maps are added,
//! removed or looked up at stream start — never per observation: a stream
//! keeps its robot's inbox for its whole life.

mod actor;
pub mod connection;
pub mod events;
pub mod health_book;
pub mod history;
mod input;
mod localizer;
mod map_snapshot;
mod observe;
mod params;
pub mod recorder;
mod session;
mod snapshot;
mod visual;

use std::collections::HashMap;
use std::sync::{Arc, Mutex, RwLock};

use tokio::sync::{mpsc, watch};
use tokio::task::JoinHandle;

pub use actor::{Command, Observed};
pub use connection::{Connection, ConnectionCell, ConnectionState};
pub use events::{Event, EventBody, EventHub, EventKind, Subscription};
pub use history::HistoryConfig;
pub use input::{LedInput, ObsCode, ObsError, ObservationInput, Words};
pub use localizer::Localizer;
pub use map_snapshot::MapSnapshot;
pub use observe::PlaceSource;
pub use params::FilterConfig;
pub use session::{MotionLimits, Session};
pub use snapshot::{PoseSnapshot, matrix_from_row_major, row_major};
pub use visual::OdomSource;

use crate::clock::Clock;
use crate::metrics::Metrics;
use crate::store::{RobotRecord, StoredPose};
use history::PoseRow;

/// What a stream or a REST handler needs of one robot.
#[derive(Debug, Clone)]
pub struct RobotLink {
    /// The stored registration.
    pub record: RobotRecord,
    /// The actor's inbox.
    pub inbox: mpsc::Sender<Command>,
    /// The latest pose.
    pub pose: watch::Receiver<Arc<PoseSnapshot>>,
    /// The edge link's connection, written by the robot's streams.
    pub connection: Arc<ConnectionCell>,
    /// The highest sequence number of the current edge session whose effect is stored: what
    /// the edge link acknowledges once the robot has a pose (see the proto's `Ack`).
    pub durable: watch::Receiver<history::DurableSeq>,
}

struct RobotEntry {
    link: RobotLink,
    task: JoinHandle<()>,
}

#[derive(Default)]
struct Registry {
    robots: HashMap<String, RobotEntry>,
    by_token: HashMap<String, String>,
    maps: HashMap<String, watch::Sender<Arc<MapSnapshot>>>,
}

/// The running fleet.
pub struct Fleet {
    registry: RwLock<Registry>,
    history: Mutex<Option<mpsc::Sender<PoseRow>>>,
    config: Arc<FilterConfig>,
    clock: Arc<dyn Clock>,
    history_interval_ns: i64,
    /// Where observations' visual words are scored; `None` scores none.
    places: Option<PlaceSource>,
    /// The events of every robot, for live streams.
    events: Arc<EventHub>,
    /// The server's metrics.
    metrics: Arc<Metrics>,
    /// Open surveys, which robots' applied observations are recorded into.
    surveys: Arc<recorder::SurveyRecorder>,
    /// Each map's evidence about its landmarks.
    health: Arc<health_book::HealthBook>,
    /// Turns true when the server starts shutting down: the edge streams end at once.
    stopping: watch::Sender<bool>,
}

/// Events a live stream may fall behind by before it is dropped, and that a reconnecting stream
/// can replay.
pub const EVENT_BUFFER: usize = 4096;

/// Why a robot could not be started.
#[derive(Debug, thiserror::Error)]
pub enum FleetError {
    /// Its map is not loaded.
    #[error("map `{0}` is not loaded")]
    UnknownMap(String),
    /// The server is shutting down.
    #[error("the server is shutting down")]
    ShuttingDown,
}

impl Fleet {
    /// An empty fleet writing pose rows to `history`.
    pub fn new(
        config: FilterConfig,
        clock: Arc<dyn Clock>,
        history: mpsc::Sender<PoseRow>,
        history_interval_ns: i64,
    ) -> Self {
        Self {
            registry: RwLock::new(Registry::default()),
            history: Mutex::new(Some(history)),
            config: Arc::new(config),
            clock,
            history_interval_ns,
            places: None,
            events: Arc::new(EventHub::new(EVENT_BUFFER)),
            metrics: Arc::new(Metrics::new()),
            surveys: Arc::default(),
            health: Arc::default(),
            stopping: watch::Sender::new(false),
        }
    }

    /// Turns true when the server starts shutting down (see [`Fleet::shutdown`]).
    pub fn stopping(&self) -> watch::Receiver<bool> {
        self.stopping.subscribe()
    }

    /// Counts into `metrics` (shared with the history writer) instead of a registry of its own.
    pub fn with_metrics(mut self, metrics: Arc<Metrics>) -> Self {
        self.metrics = metrics;
        self
    }

    /// Records robots' observations into the surveys `surveys` has open.
    pub fn with_surveys(mut self, surveys: Arc<recorder::SurveyRecorder>) -> Self {
        self.surveys = surveys;
        self
    }

    /// The survey recorder.
    pub fn surveys(&self) -> &Arc<recorder::SurveyRecorder> {
        &self.surveys
    }

    /// The maps' landmark evidence.
    pub fn health(&self) -> &Arc<health_book::HealthBook> {
        &self.health
    }

    /// The server's metrics.
    pub fn metrics(&self) -> &Arc<Metrics> {
        &self.metrics
    }

    /// Keeps `events` events for live streams instead of [`EVENT_BUFFER`].
    pub fn with_event_buffer(mut self, events: usize) -> Self {
        self.events = Arc::new(EventHub::new(events));
        self
    }

    /// The events of every robot.
    pub fn events(&self) -> &Arc<EventHub> {
        &self.events
    }

    /// Publishes `robot`'s current connection as an event (its state changed).
    pub fn connection_changed(&self, robot: &RobotLink) {
        let connection = robot.connection.borrow().clone();
        let robot_id: Arc<str> = robot.record.id.as_str().into();
        let map_id: Arc<str> = robot.record.map_id.as_str().into();
        self.events.publish(
            &robot_id,
            &map_id,
            EventKind::Connection,
            EventBody::Connection(connection),
        );
    }

    /// Scores observations' visual words with the place models of `source`.
    pub fn with_places(mut self, source: PlaceSource) -> Self {
        self.places = Some(source);
        self
    }

    /// The server clock.
    pub fn clock(&self) -> &Arc<dyn Clock> {
        &self.clock
    }

    /// The shared filter settings.
    pub fn config(&self) -> &FilterConfig {
        &self.config
    }

    fn read(&self) -> std::sync::RwLockReadGuard<'_, Registry> {
        self.registry.read().unwrap_or_else(|e| e.into_inner())
    }

    fn write(&self) -> std::sync::RwLockWriteGuard<'_, Registry> {
        self.registry.write().unwrap_or_else(|e| e.into_inner())
    }

    /// Loads or replaces a map; robots on it use the new version from their
    /// next observation on.
    pub fn set_map(&self, snapshot: MapSnapshot) {
        let id = snapshot.id.clone();
        let snapshot = Arc::new(snapshot);
        let mut reg = self.write();
        match reg.maps.get(&id) {
            Some(tx) => {
                tx.send_replace(snapshot);
            }
            None => {
                reg.maps.insert(id, watch::channel(snapshot).0);
            }
        }
    }

    /// The current snapshot of map `id`, if it is loaded.
    pub fn map_snapshot(&self, id: &str) -> Option<Arc<MapSnapshot>> {
        self.read().maps.get(id).map(|tx| tx.borrow().clone())
    }

    /// Every loaded map's snapshot.
    pub fn map_snapshots(&self) -> Vec<Arc<MapSnapshot>> {
        self.read()
            .maps
            .values()
            .map(|tx| tx.borrow().clone())
            .collect()
    }

    /// Every [`health_book::SUMMARY_EVERY`], publishes a `map_health` event for each map whose
    /// died, moved or appeared landmarks changed. Runs until aborted.
    pub fn spawn_health_watch(self: &Arc<Self>) -> tokio::task::JoinHandle<()> {
        let fleet = Arc::downgrade(self);
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(health_book::SUMMARY_EVERY);
            tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            let nobody: Arc<str> = Arc::from("");
            loop {
                tick.tick().await;
                let Some(fleet) = fleet.upgrade() else { return };
                for map in fleet.map_snapshots() {
                    let Some(summary) = fleet.health.changed_summary(&map) else {
                        continue;
                    };
                    tracing::info!(
                        map = %map.id, died = ?summary.died, moved = ?summary.moved,
                        appeared = summary.appeared, "map health changed"
                    );
                    let map_id: Arc<str> = Arc::from(map.id.as_str());
                    let body = EventBody::MapHealth(Arc::new(summary));
                    fleet
                        .events
                        .publish(&nobody, &map_id, EventKind::MapHealth, body);
                }
            }
        })
    }

    /// Forgets a map (no robot may be on it).
    pub fn remove_map(&self, id: &str) {
        self.write().maps.remove(id);
        self.health.remove(id);
    }

    /// Starts the actor of a robot, restoring its last pose when given.
    pub fn add_robot(
        &self,
        record: RobotRecord,
        restored: Option<StoredPose>,
    ) -> Result<RobotLink, FleetError> {
        self.start_robot(record, restored, false)
            .map(|l| l.expect("always started"))
    }

    /// Starts the actor of a robot registered or changed on another server, unless the robot
    /// runs here already with this very registration (started meanwhile by a REST call here):
    /// checked under the registry's lock, so a running actor and its streams are never replaced
    /// for nothing. `None` when it was left alone.
    pub fn adopt_robot(
        &self,
        record: RobotRecord,
        restored: Option<StoredPose>,
    ) -> Result<Option<RobotLink>, FleetError> {
        self.start_robot(record, restored, true)
    }

    fn start_robot(
        &self,
        record: RobotRecord,
        restored: Option<StoredPose>,
        unless_current: bool,
    ) -> Result<Option<RobotLink>, FleetError> {
        let history = self
            .history
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
            .ok_or(FleetError::ShuttingDown)?;
        let mut reg = self.write();
        if unless_current
            && reg
                .robots
                .get(&record.id)
                .is_some_and(|e| e.link.record == record)
        {
            return Ok(None);
        }
        let map = reg
            .maps
            .get(&record.map_id)
            .ok_or_else(|| FleetError::UnknownMap(record.map_id.clone()))?
            .subscribe();
        let stored = history::DurableSeq::of(restored.as_ref().and_then(|p| p.link.as_ref()));
        let (durable_tx, durable) = watch::channel(stored);
        let (inbox, pose, task) = actor::spawn(actor::ActorSetup {
            robot_id: record.id.as_str().into(),
            map,
            config: self.config.clone(),
            restored,
            history,
            clock: self.clock.clone(),
            history_interval_ns: self.history_interval_ns,
            events: self.events.clone(),
            metrics: self.metrics.clone(),
            durable: Arc::new(durable_tx),
            surveys: self.surveys.clone(),
            health: self.health.clone(),
        });
        // A re-registered robot keeps its connection: its stream may still be open.
        let connection = reg.robots.get(&record.id).map_or_else(
            || Arc::new(watch::channel(Connection::default()).0),
            |e| e.link.connection.clone(),
        );
        let link = RobotLink {
            record: record.clone(),
            inbox,
            pose,
            connection,
            durable,
        };
        reg.by_token
            .insert(record.token_hash.clone(), record.id.clone());
        let entry = RobotEntry {
            link: link.clone(),
            task,
        };
        if let Some(old) = reg.robots.insert(record.id.clone(), entry) {
            old.task.abort();
            if old.link.record.token_hash != record.token_hash {
                reg.by_token.remove(&old.link.record.token_hash);
            }
        }
        Ok(Some(link))
    }

    /// Stops and forgets a robot's actor.
    pub fn remove_robot(&self, id: &str) {
        let entry = {
            let mut reg = self.write();
            let entry = reg.robots.remove(id);
            if let Some(e) = &entry {
                reg.by_token.remove(&e.link.record.token_hash);
            }
            entry
        };
        self.metrics.robot_removed(id);
        if let Some(e) = entry {
            // Aborted rather than asked: a full inbox must not keep a deleted
            // robot running. Its stream ends when the inbox closes.
            e.task.abort();
        }
        let history = self
            .history
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone();
        if let Some(tx) = history {
            let _ = tx.try_send(PoseRow::Forget(id.to_owned()));
        }
    }

    /// Waits until every pose row handed to the history writer before the call is stored;
    /// false when some could not be written yet (the writer keeps them and tries again).
    pub async fn flush_history(&self) -> bool {
        let history = self
            .history
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone();
        match history {
            Some(tx) => history::flush_barrier(&tx, PoseRow::Flush).await,
            None => true,
        }
    }

    /// The robot with this id.
    pub fn robot(&self, id: &str) -> Option<RobotLink> {
        self.read().robots.get(id).map(|e| e.link.clone())
    }

    /// The latest pose of the robot with this id, without copying its registration (REST's pose
    /// reads).
    pub fn pose_of(&self, id: &str) -> Option<Arc<PoseSnapshot>> {
        self.read()
            .robots
            .get(id)
            .map(|e| e.link.pose.borrow().clone())
    }

    /// The robot whose token hashes to `token_hash`.
    pub fn robot_by_token_hash(&self, token_hash: &str) -> Option<RobotLink> {
        let reg = self.read();
        let id = reg.by_token.get(token_hash)?;
        reg.robots.get(id).map(|e| e.link.clone())
    }

    /// Every robot, ordered by id.
    pub fn robots(&self) -> Vec<RobotLink> {
        let reg = self.read();
        let mut all: Vec<RobotLink> = reg.robots.values().map(|e| e.link.clone()).collect();
        all.sort_by(|a, b| a.record.id.cmp(&b.record.id));
        all
    }

    /// Ends the edge streams (their edges reconnect, to another server where there is one),
    /// stops every actor and releases the history channel, so the writer flushes and ends.
    pub async fn shutdown(&self) {
        self.stopping.send_replace(true);
        self.history
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .take();
        let entries: Vec<RobotEntry> = {
            let mut reg = self.write();
            reg.by_token.clear();
            reg.robots.drain().map(|(_, e)| e).collect()
        };
        for e in &entries {
            let _ = e.link.inbox.send(Command::Stop).await;
        }
        for e in entries {
            let _ = e.task.await;
        }
    }
}
