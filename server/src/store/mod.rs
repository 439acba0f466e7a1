//! SQLite storage through sqlx: maps, robots, API keys, last poses, pose
//! history, places and vocabularies. Migrations in `migrations/` are embedded and applied at start; the
//! database runs in WAL mode so readers never block the history writer.
//!
//! Nothing here is on the per-observation path: robot actors keep their state
//! in memory and the history writer batches rows (see `fleet::history`).

mod keys;
mod maps;
mod places;
mod poses;
mod robots;
mod surveys;

use std::path::Path;
use std::str::FromStr;
use std::time::Duration;

use anyhow::Context;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{Row, SqlitePool};

pub use keys::{ApiKeyRecord, Role};
pub use maps::{LandmarkEdit, MapRecord};
pub use places::{PlaceRecord, SampleRecord};
pub use poses::{HistoryCursor, LinkState, StoredPose};
pub use robots::RobotRecord;
pub use surveys::{SurveyCounts, SurveyFrameRow, SurveyRecord};

/// Handle on the database; cheap to clone.
///
/// Reads go through a pool of [`READERS`] connections, which WAL mode lets run beside a write.
/// Every write goes through one connection of its own, so writers queue in arrival order on
/// the pool's fair semaphore instead of meeting SQLite's write lock, whose busy handler makes
/// a loser sleep in growing steps of up to 100 ms (the tail latency of concurrent map edits).
#[derive(Clone, Debug)]
pub struct Store {
    pool: SqlitePool,
    writer: SqlitePool,
}

/// Read connections.
const READERS: u32 = 4;

/// WAL pages past which a committing writer checkpoints itself (SQLite's default is 1,000).
const BACKSTOP_CHECKPOINT_PAGES: u32 = 16_384;

/// Time between the background checkpoints.
const CHECKPOINT_PERIOD: Duration = Duration::from_secs(1);

/// Failures of write operations that callers turn into 404/409 answers.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The row to change does not exist.
    #[error("not found")]
    NotFound,
    /// A row with that id exists already.
    #[error("already exists")]
    Exists,
    /// Other rows still refer to it.
    #[error("{0}")]
    InUse(String),
    /// The database failed.
    #[error(transparent)]
    Db(#[from] sqlx::Error),
}

impl Store {
    /// Opens (creating it if missing, readable by its owner only) the SQLite file at `path` and
    /// applies the migrations.
    pub async fn open(path: &Path) -> anyhow::Result<Self> {
        create_private(path)?;
        let url = format!("sqlite://{}", path.display());
        let options = SqliteConnectOptions::from_str(&url)
            .with_context(|| format!("database path {}", path.display()))?
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Normal)
            .foreign_keys(true)
            .busy_timeout(Duration::from_secs(5))
            // Checkpoints run beside the writer (`spawn_checkpointer`); a commit runs one itself
            // only when the WAL outgrows this many pages (4 KiB each), should those fall behind.
            .pragma("wal_autocheckpoint", BACKSTOP_CHECKPOINT_PAGES.to_string());
        let writer = SqlitePoolOptions::new()
            .max_connections(1)
            .connect_with(options.clone())
            .await
            .with_context(|| format!("opening database {}", path.display()))?;
        sqlx::migrate!("../migrations")
            .run(&writer)
            .await
            .context("applying database migrations")?;
        let pool = SqlitePoolOptions::new()
            .max_connections(READERS)
            .connect_with(options)
            .await
            .with_context(|| format!("opening database {}", path.display()))?;
        Ok(Self { pool, writer })
    }

    /// Copies the WAL's committed pages into the database file without waiting for readers or
    /// the writer (SQLite's PASSIVE checkpoint), on a read connection. A checkpoint run by the
    /// committing writer, as SQLite does by default every 1,000 pages, holds that commit and
    /// every write queued behind it for tens of milliseconds. Returns the WAL's pages and how
    /// many of them are in the database file now.
    pub async fn checkpoint(&self) -> Result<(i64, i64), sqlx::Error> {
        let row = sqlx::query("PRAGMA wal_checkpoint(PASSIVE)")
            .fetch_one(&self.pool)
            .await?;
        Ok((row.try_get(1)?, row.try_get(2)?))
    }

    /// Runs [`Store::checkpoint`] every second until the store closes.
    pub fn spawn_checkpointer(&self) -> tokio::task::JoinHandle<()> {
        let store = self.clone();
        tokio::spawn(async move {
            let mut every = tokio::time::interval(CHECKPOINT_PERIOD);
            every.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            loop {
                every.tick().await;
                if store.pool.is_closed() {
                    return;
                }
                match store.checkpoint().await {
                    Ok((wal, done)) if wal > done => {
                        tracing::debug!(
                            wal_pages = wal,
                            checkpointed = done,
                            "WAL checkpoint partial"
                        )
                    }
                    Ok(_) => {}
                    Err(e) if store.pool.is_closed() => return drop(e),
                    Err(e) => tracing::warn!(error = %e, "WAL checkpoint failed"),
                }
            }
        })
    }

    /// Closes every connection (after pending writes).
    pub async fn close(&self) {
        self.writer.close().await;
        self.pool.close().await;
    }
}

/// Creates an empty database file at `path` with mode 0600 when there is none: it holds key and
/// token hashes and every robot's history, so other users of the machine must not read it
/// (SQLite gives its `-wal` and `-shm` files the same mode).
fn create_private(path: &Path) -> anyhow::Result<()> {
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create_new(true);
    #[cfg(unix)]
    std::os::unix::fs::OpenOptionsExt::mode(&mut options, 0o600);
    match options.open(path) {
        Ok(_) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Ok(()),
        Err(e) => Err(e).with_context(|| format!("creating database {}", path.display())),
    }
}

/// Why the database cannot write, when `e` is a storage fault rather than a bug: SQLite's
/// `SQLITE_FULL`, `SQLITE_READONLY`, `SQLITE_IOERR`, `SQLITE_CANTOPEN` (and their extended codes,
/// whose low byte is the primary code), or an I/O error of the driver.
pub fn storage_fault(e: &sqlx::Error) -> Option<&'static str> {
    match e {
        sqlx::Error::Io(_) => Some("an I/O error"),
        sqlx::Error::Database(d) => {
            let code: i64 = d.code()?.parse().ok()?;
            match code & 0xff {
                13 => Some("the disk is full"),
                8 => Some("the database is read-only"),
                10 => Some("a disk I/O error"),
                14 => Some("the database file cannot be opened"),
                _ => None,
            }
        }
        _ => None,
    }
}

impl Store {
    /// Writes one row of the `readiness` table: the probe `/readyz` makes, so that it answers 503
    /// while the database cannot write and 200 again as soon as it can.
    pub async fn probe_write(&self) -> Result<(), sqlx::Error> {
        sqlx::query("INSERT OR REPLACE INTO readiness (id, checked_ns) VALUES (1, ?)")
            .bind(now_ns())
            .execute(&self.writer)
            .await
            .map(|_| ())
    }
}

/// Whether a sqlx error is a UNIQUE / PRIMARY KEY violation.
fn is_unique_violation(e: &sqlx::Error) -> bool {
    matches!(e, sqlx::Error::Database(d) if d.is_unique_violation())
}

/// Current time in UNIX-epoch nanoseconds.
pub fn now_ns() -> i64 {
    let now = time::OffsetDateTime::now_utc().unix_timestamp_nanos();
    i64::try_from(now).unwrap_or(i64::MAX)
}

#[cfg(test)]
mod tests;
