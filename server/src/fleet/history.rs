//! The pose-history writer: one task that batches pose rows from every robot
//! into multi-row inserts, keeps each robot's last pose, and prunes old rows.
//!
//! Robot actors hand rows over with `try_send` on a bounded channel, so a slow
//! disk never stalls localization; rows dropped under overload are counted
//! and logged. Actors send at most one row per robot per history interval,
//! and their newest pose when they stop. Dropping every sender makes the
//! writer flush and stop, which is how graceful shutdown keeps the last poses.
//!
//! After each batch is written, every robot's [`Durable`] sequence number moves to the last one
//! its stored pose records: the edge link acknowledges only up to it, so an observation the edge
//! may drop is one whose effect survives a crash.

use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::sync::Arc;
use std::time::Duration;

use tokio::sync::{mpsc, oneshot, watch};
use tokio::task::JoinHandle;

use crate::metrics::Metrics;
use crate::store::{Store, StoredPose, now_ns};

/// How pose history is written and kept.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HistoryConfig {
    /// Rows older than this many seconds are deleted (0 keeps everything).
    pub retention_s: u64,
    /// Rows per write batch.
    pub batch_rows: usize,
    /// Longest a row waits before being written, milliseconds.
    pub flush_interval_ms: u64,
    /// Keep one history row per robot at most this often, milliseconds
    /// (0 keeps every observation). Every pose still reaches REST and the
    /// edge at once.
    pub min_interval_ms: u64,
}

impl Default for HistoryConfig {
    fn default() -> Self {
        Self {
            retention_s: 7 * 24 * 3600,
            batch_rows: 1000,
            flush_interval_ms: 500,
            min_interval_ms: 100,
        }
    }
}

/// Capacity of the channel from robot actors to the writer, rows.
pub const CHANNEL_ROWS: usize = 65_536;

/// Most rows kept for a retry after a failed write; older ones are dropped.
const MAX_RETAINED: usize = 200_000;

/// The highest observation sequence number of a robot's current edge session whose effect is
/// stored (its last pose's link state). A new session numbers its observations afresh, so the
/// number belongs to its session: rows of an earlier session never move it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DurableSeq {
    /// The edge session (`Hello.session`) the number counts in.
    pub session: u64,
    /// Highest sequence number of that session whose effect is stored (0: none).
    pub seq: u64,
}

impl DurableSeq {
    /// Where a stored link state stands (nothing stored: session 0, nothing durable).
    pub fn of(link: Option<&crate::store::LinkState>) -> Self {
        link.map_or_else(Self::default, |l| Self {
            session: l.session,
            seq: l.last_seq,
        })
    }
}

/// A robot's [`DurableSeq`], updated by the writer after each batch.
pub type Durable = Arc<watch::Sender<DurableSeq>>;

/// What robot actors and the fleet send the writer.
#[derive(Debug)]
pub enum PoseRow {
    /// Append this pose to the history and keep it as the robot's last pose; once written, the
    /// robot's durable sequence number moves to the one its link state records.
    Pose(Box<StoredPose>, Option<Durable>),
    /// The robot was deleted: drop its pending rows, so a robot registered
    /// again under the same id does not inherit them.
    Forget(String),
    /// Write everything handed over before, then answer whether all of it is stored (an
    /// operator's pose is durable before its lease is let go).
    Flush(oneshot::Sender<bool>),
}

/// Asks a writer behind `tx` to store everything handed over before (the request `ask` makes
/// from the answer's sender) and waits: whether all of it is stored. A writer that has ended
/// (shutdown) stored what it could: true.
pub(super) async fn flush_barrier<T>(
    tx: &mpsc::Sender<T>,
    ask: impl FnOnce(oneshot::Sender<bool>) -> T,
) -> bool {
    let (done, stored) = oneshot::channel();
    if tx.send(ask(done)).await.is_err() {
        return true;
    }
    stored.await.unwrap_or(true)
}

/// Starts the writer; it runs until every sender of `rx` is dropped, then
/// flushes what it holds and returns.
pub fn spawn(
    store: Store,
    rx: mpsc::Receiver<PoseRow>,
    config: HistoryConfig,
    metrics: Arc<Metrics>,
) -> JoinHandle<()> {
    tokio::spawn(run(store, rx, config, metrics))
}

#[derive(Default)]
struct Pending {
    history: Vec<StoredPose>,
    /// Newest pose of each robot since the last flush, with where to confirm it.
    latest: HashMap<String, (StoredPose, Option<Durable>)>,
    /// Consecutive failed writes; while non-zero only the timer retries,
    /// with back-off, instead of every new row.
    failures: u32,
}

impl Pending {
    /// Nothing waits to be written.
    fn is_empty(&self) -> bool {
        self.history.is_empty() && self.latest.is_empty()
    }
}

async fn run(
    store: Store,
    mut rx: mpsc::Receiver<PoseRow>,
    config: HistoryConfig,
    metrics: Arc<Metrics>,
) {
    let batch = config.batch_rows.max(1);
    let period = Duration::from_millis(config.flush_interval_ms.max(10));
    let mut flush_every = tokio::time::interval(period);
    let mut prune_every = tokio::time::interval(Duration::from_secs(60));
    let mut pending = Pending::default();
    let mut ticks = 0u64;
    loop {
        tokio::select! {
            row = rx.recv() => match row {
                Some(row) => {
                    if let Some(done) = add(&mut pending, row) {
                        flush(&store, &mut pending, &metrics).await;
                        let _ = done.send(pending.is_empty());
                    } else if pending.history.len() >= batch && pending.failures == 0 {
                        flush(&store, &mut pending, &metrics).await;
                    }
                }
                None => break,
            },
            _ = flush_every.tick() => {
                // After failures, retry every 2^n ticks (at most every 64).
                ticks += 1;
                if ticks.is_multiple_of(1u64 << pending.failures.min(6)) {
                    flush(&store, &mut pending, &metrics).await;
                }
            }
            _ = prune_every.tick() => prune(&store, config.retention_s).await,
        }
    }
    flush(&store, &mut pending, &metrics).await;
    tracing::info!("pose history flushed");
}

/// Takes `row` into `pending`; a flush request is handed back for the caller to answer once it
/// has written.
fn add(pending: &mut Pending, row: PoseRow) -> Option<oneshot::Sender<bool>> {
    match row {
        PoseRow::Pose(pose, durable) => {
            pending
                .latest
                .insert(pose.robot_id.clone(), ((*pose).clone(), durable));
            pending.history.push(*pose);
        }
        PoseRow::Forget(id) => {
            pending.history.retain(|p| p.robot_id != id);
            pending.latest.remove(&id);
        }
        PoseRow::Flush(done) => return Some(done),
    }
    None
}

async fn flush(store: &Store, pending: &mut Pending, metrics: &Metrics) {
    if pending.history.is_empty() && pending.latest.is_empty() {
        return;
    }
    let latest: Vec<StoredPose> = pending.latest.values().map(|(p, _)| p.clone()).collect();
    let started = std::time::Instant::now();
    match store.write_pose_batch(&pending.history, &latest).await {
        Ok(written) => {
            metrics
                .history_write
                .observe(started.elapsed().as_secs_f64());
            metrics.history_batches.inc();
            // The fence refuses a robot's history rows with its last pose.
            let rows = pending
                .history
                .iter()
                .filter(|p| written.contains(&p.robot_id))
                .count();
            metrics.history_rows.inc_by(rows as u64);
            tracing::debug!(rows, robots = latest.len(), "pose batch written");
            // Only what was written is durable: a last pose the fence refused (another server
            // took the robot) is not acknowledged.
            for (pose, durable) in pending.latest.values() {
                if !written.contains(&pose.robot_id) {
                    continue;
                }
                if let (Some(d), Some(link)) = (durable, &pose.link) {
                    d.send_if_modified(|d| {
                        let newer = link.session == d.session && link.last_seq > d.seq;
                        if newer {
                            d.seq = link.last_seq;
                        }
                        newer
                    });
                }
            }
            pending.history.clear();
            pending.latest.clear();
            pending.failures = 0;
        }
        Err(e) => {
            metrics.history_retries.inc();
            metrics.note_db_error(&e);
            pending.failures = pending.failures.saturating_add(1);
            tracing::error!(error = %e, rows = pending.history.len(), failures = pending.failures, "writing pose history failed; will retry");
            if pending.history.len() > MAX_RETAINED {
                let drop = pending.history.len() - MAX_RETAINED;
                pending.history.drain(..drop);
                tracing::warn!(
                    dropped = drop,
                    "pose history backlog too long; oldest rows dropped"
                );
            }
        }
    }
}

async fn prune(store: &Store, retention_s: u64) {
    if retention_s == 0 {
        return;
    }
    let retention_ns = asterism_model::time::whole_s_to_ns(retention_s);
    match store
        .prune_history(now_ns().saturating_sub(retention_ns))
        .await
    {
        Ok(0) => {}
        Ok(n) => tracing::info!(rows = n, retention_s, "old pose history pruned"),
        Err(e) => tracing::warn!(error = %e, "pruning pose history failed"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::{LinkState, RobotRecord};

    /// A robot's durable sequence number moves only once its pose is written, to the sequence
    /// number its stored link state records.
    #[tokio::test]
    async fn the_durable_sequence_number_follows_the_written_pose() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join("h.db")).await.unwrap();
        let doc: asterism_model::map::MapDocument = serde_json::from_value(serde_json::json!({
            "id": "lab", "name": "Lab", "palette": ["red", "green"], "landmarks": []
        }))
        .unwrap();
        store.insert_map(&doc).await.unwrap();
        let record = RobotRecord {
            id: "rb".into(),
            name: "R".into(),
            map_id: "lab".into(),
            token_hash: "h".into(),
            created_ns: 1,
        };
        store.insert_robot(&record).await.unwrap();
        let (tx, rx) = mpsc::channel(16);
        let config = HistoryConfig {
            flush_interval_ms: 3_600_000,
            batch_rows: 2,
            ..HistoryConfig::default()
        };
        let writer = spawn(store.clone(), rx, config, Arc::new(Metrics::default()));
        let session = |seq: u64| DurableSeq { session: 5, seq };
        let (durable_tx, mut durable) = watch::channel(session(0));
        let durable_tx = Arc::new(durable_tx);
        let row = |seq: u64| {
            let link = LinkState {
                session: 5,
                last_seq: seq,
                odom_stamp_ns: 1,
                odom: [0.0; 3],
                odom_cov: [0.0; 9],
            };
            PoseRow::Pose(
                Box::new(StoredPose {
                    robot_id: "rb".into(),
                    map_id: "lab".into(),
                    x: 1.0,
                    y: 2.0,
                    theta: 0.0,
                    covariance: [1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-3],
                    stamp_ns: seq as i64 * 1_000_000,
                    status: "tracking".into(),
                    last_fix_ns: None,
                    link: Some(link),
                    camera_tilt: None,
                }),
                Some(durable_tx.clone()),
            )
        };
        // The flush timer's first tick is immediate: let it pass before the first row.
        tokio::time::sleep(Duration::from_millis(50)).await;
        tx.send(row(7)).await.unwrap();
        tokio::time::sleep(Duration::from_millis(100)).await;
        assert_eq!(
            *durable.borrow(),
            session(0),
            "one row waits for its batch: not stored, not durable"
        );
        tx.send(row(9)).await.unwrap();
        tokio::time::timeout(Duration::from_secs(5), durable.changed())
            .await
            .expect("the batch is written")
            .unwrap();
        assert_eq!(*durable.borrow(), session(9));
        let stored = store.last_poses().await.unwrap();
        assert_eq!(
            stored[0].link.as_ref().unwrap().last_seq,
            9,
            "what is durable is stored"
        );
        drop(tx);
        writer.await.unwrap();
    }
}
