//! A fleet streaming in the background: `bench fleet`'s synthetic robots (its hall, its paths,
//! its registration over REST, its gRPC link) streaming at a fixed rate until stopped, for the
//! live map page's benchmark and its browser test.

use std::net::SocketAddr;
use std::ops::Range;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use asterism_model::map::MapDocument;
use asterism_server::store;
use tokio::task::JoinHandle;

use crate::bench::fleet::{create_map, params, register_robots};
use crate::link;
use crate::synth::{SynthRobot, unique_map};

/// `bench fleet`'s hall: 12 × 12 three-LED landmarks 2 m apart, each with a colour signature
/// of its own, so every robot localizes from its first frame.
pub fn hall(id: &str) -> MapDocument {
    unique_map(id, 12, 12, 2.0)
}

/// Creates `bench fleet`'s hall as map `id` over REST.
pub async fn create_hall(api: &str, key: &str, id: &str) -> anyhow::Result<MapDocument> {
    let map = hall(id);
    create_map(api, key, &map).await?;
    Ok(map)
}

/// A registered robot: its index in the fleet (which picks its path), id and edge token.
#[derive(Debug, Clone)]
pub struct Registered {
    /// Index in the fleet: robot `i` drives `bench fleet`'s path `i`.
    pub index: usize,
    /// Robot id, `{prefix}-{i}`.
    pub id: String,
    /// Edge token.
    pub token: String,
}

/// Registers robots `{prefix}-{i}` named `{name} {i}` for each `i` of `indices` on map `map_id`.
pub async fn register(
    api: &str,
    key: &str,
    map_id: &str,
    (prefix, name): (&str, &str),
    indices: Range<usize>,
) -> anyhow::Result<Vec<Registered>> {
    let robots: Vec<(String, String)> = indices
        .clone()
        .map(|i| (format!("{prefix}-{i}"), format!("{name} {i}")))
        .collect();
    let tokens = register_robots(api, key, map_id, &robots).await?;
    Ok(indices
        .zip(robots)
        .zip(tokens)
        .map(|((index, (id, _)), token)| Registered { index, id, token })
        .collect())
}

/// Robots streaming until [`FleetLoad::stop`] (or until dropped: the tasks are aborted).
pub struct FleetLoad {
    tasks: Vec<JoinHandle<()>>,
    answered: Arc<AtomicU64>,
}

impl FleetLoad {
    /// Connects `robots` to the server at `grpc` one after another, as a fleet coming online
    /// does, then streams each at `rate_hz` with its frame phase spread over the period (cameras
    /// are not synchronized). A robot whose link fails stops; the others go on.
    pub async fn start(
        grpc: SocketAddr,
        map: &MapDocument,
        robots: &[Registered],
        rate_hz: f64,
    ) -> anyhow::Result<Self> {
        anyhow::ensure!(
            rate_hz > 0.0 && rate_hz <= 200.0,
            "the rate must be in (0, 200] Hz"
        );
        let answered = Arc::new(AtomicU64::new(0));
        let mut sessions = Vec::with_capacity(robots.len());
        for r in robots {
            let robot = SynthRobot::new(map, params(r.index, rate_hz), store::now_ns());
            let session = link::open(grpc, &r.token, robot.hello(&r.id)).await?;
            sessions.push((session, robot));
        }
        let n = sessions.len().max(1) as f64;
        let tasks = sessions
            .into_iter()
            .enumerate()
            .map(|(k, (session, robot))| {
                let phase = Duration::from_secs_f64(k as f64 / n / rate_hz);
                tokio::spawn(stream(session, robot, rate_hz, phase, answered.clone()))
            })
            .collect();
        Ok(Self { tasks, answered })
    }

    /// Observations answered so far, all robots together.
    pub fn answered(&self) -> u64 {
        self.answered.load(Ordering::Relaxed)
    }

    /// Stops every robot: their links close.
    pub async fn stop(mut self) {
        for t in &self.tasks {
            t.abort();
        }
        for t in self.tasks.drain(..) {
            let _ = t.await;
        }
    }
}

impl Drop for FleetLoad {
    fn drop(&mut self) {
        for t in &self.tasks {
            t.abort();
        }
    }
}

/// One robot: after its phase, an observation every period, each answer awaited.
async fn stream(
    mut session: link::LinkSession,
    mut robot: SynthRobot,
    rate_hz: f64,
    phase: Duration,
    answered: Arc<AtomicU64>,
) {
    tokio::time::sleep(phase).await;
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / rate_hz));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tick.tick().await;
        if session.observe(robot.next_observation()).await.is_err() {
            return;
        }
        if session.answers().await.is_err() {
            return;
        }
        answered.fetch_add(1, Ordering::Relaxed);
    }
}
