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

use std::path::Path;
use std::str::FromStr;
use std::time::Duration;

use anyhow::Context;
use sqlx::SqlitePool;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};

pub use keys::{ApiKeyRecord, Role};
pub use maps::MapRecord;
pub use places::{PlaceRecord, SampleRecord};
pub use poses::{HistoryCursor, LinkState, StoredPose};
pub use robots::RobotRecord;

/// Handle on the database; cheap to clone.
#[derive(Clone, Debug)]
pub struct Store {
    pool: SqlitePool,
}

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
    /// Opens (creating it if missing) the SQLite file at `path` and applies the
    /// migrations.
    pub async fn open(path: &Path) -> anyhow::Result<Self> {
        let url = format!("sqlite://{}", path.display());
        let options = SqliteConnectOptions::from_str(&url)
            .with_context(|| format!("database path {}", path.display()))?
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Normal)
            .foreign_keys(true)
            .busy_timeout(Duration::from_secs(5));
        let pool = SqlitePoolOptions::new()
            .max_connections(4)
            .connect_with(options)
            .await
            .with_context(|| format!("opening database {}", path.display()))?;
        sqlx::migrate!("../migrations")
            .run(&pool)
            .await
            .context("applying database migrations")?;
        Ok(Self { pool })
    }

    /// Closes every connection (after pending writes).
    pub async fn close(&self) {
        self.pool.close().await;
    }

    /// Runs a trivial query, for `/readyz`.
    pub async fn ping(&self) -> Result<(), sqlx::Error> {
        sqlx::query("SELECT 1")
            .execute(&self.pool)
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
