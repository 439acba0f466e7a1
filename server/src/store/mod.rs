//! Storage through sqlx's runtime-generic driver: maps, robots, API keys, last poses, pose
//! history, places, vocabularies, surveys and the servers' robot leases, on an embedded SQLite
//! file (the default: one server per site) or on PostgreSQL (several servers sharing one
//! database, see `docs/scaling.md`). Every query is written once, in the SQL both engines speak
//! (`$N` parameters, `ON CONFLICT`, `RETURNING`); the migrations differ only in column types
//! (`migrations/sqlite/`, `migrations/postgres/`) and are embedded and applied at start. SQLite
//! runs in WAL mode so readers never block the history writer.
//!
//! Nothing here is on the per-observation path: robot actors keep their state
//! in memory and the history writer batches rows (see `fleet::history`).

mod config;
mod keys;
mod leases;
mod location;
mod maps;
mod places;
mod poses;
mod robots;
#[cfg(any(test, feature = "test-support"))]
pub mod scratch;
mod sql;
mod surveys;

use std::path::Path;
use std::time::Duration;

use anyhow::Context;
use sqlx::any::AnyPoolOptions;
use sqlx::{AnyPool, Executor, Row};

pub use config::StorageConfig;
pub use keys::{ApiKeyRecord, Role};
pub use leases::{Acquired, LeaseRecord, ServerRecord};
pub use location::{Engine, Location};
pub use maps::{LandmarkEdit, MapRecord};
pub use places::{PlaceRecord, SampleRecord};
pub use poses::{HistoryCursor, LinkState, StoredPose};
pub use robots::RobotRecord;
pub use surveys::{SurveyApply, SurveyCounts, SurveyFrameRow, SurveyRecord};

/// Handle on the database; cheap to clone.
///
/// Reads go through a pool of [`READERS`] connections, which WAL mode lets run beside a write.
/// Every write goes through one connection of its own, so writers queue in arrival order on
/// the pool's fair semaphore instead of meeting SQLite's write lock, whose busy handler makes
/// a loser sleep in growing steps of up to 100 ms (the tail latency of concurrent map edits).
/// PostgreSQL keeps the same shape, so a server's writes stay in the order it made them.
#[derive(Clone, Debug)]
pub struct Store {
    pool: AnyPool,
    writer: AnyPool,
    engine: Engine,
    /// The writes that only the lease holder may make (see [`Store::fence_owner`]).
    fence: Option<std::sync::Arc<str>>,
    /// Longest a call waits for a connection, and the readiness probe's deadline.
    timeout: Duration,
}

/// Read connections.
const READERS: u32 = 4;

/// WAL pages past which a committing writer checkpoints itself (SQLite's default is 1,000).
const BACKSTOP_CHECKPOINT_PAGES: u32 = 16_384;

/// Time between the background checkpoints.
const CHECKPOINT_PERIOD: Duration = Duration::from_secs(1);

/// How long the first connection, which applies the migrations at start, may take to open.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(10);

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
    /// Opens the database at `location` — a SQLite file path (created if missing, readable by its
    /// owner only), a `sqlite://` URL or a `postgres://` URL — and applies the migrations, with
    /// the default `[storage]` settings.
    pub async fn open(location: &Path) -> anyhow::Result<Self> {
        Self::connect(&Location::parse(location)?, &StorageConfig::default()).await
    }

    /// [`Store::open`] with `storage`'s settings.
    pub async fn open_with(location: &Path, storage: &StorageConfig) -> anyhow::Result<Self> {
        Self::connect(&Location::parse(location)?, storage).await
    }

    /// Opens the database at `location` and applies the migrations. The migrations run on a
    /// connection of their own that may take [`CONNECT_TIMEOUT`] to open (a database that is
    /// still starting); the pools that serve requests wait at most `storage.timeout_ms` for a
    /// connection and open theirs when first needed.
    pub async fn connect(location: &Location, storage: &StorageConfig) -> anyhow::Result<Self> {
        sqlx::any::install_default_drivers();
        let (url, engine) = match location {
            Location::Sqlite(path) => {
                create_private(path)?;
                (format!("sqlite://{}", path.display()), Engine::Sqlite)
            }
            Location::Postgres(url) => (url.clone(), Engine::Postgres),
        };
        let shown = location.to_string();
        let migrator = pool_options(engine, 1, CONNECT_TIMEOUT)
            .connect(&url)
            .await
            .with_context(|| format!("opening database {shown}"))?;
        let migrated = match engine {
            Engine::Sqlite => sqlx::migrate!("../migrations/sqlite").run(&migrator).await,
            Engine::Postgres => {
                sqlx::migrate!("../migrations/postgres")
                    .run(&migrator)
                    .await
            }
        };
        migrator.close().await;
        migrated.context("applying database migrations")?;
        let timeout = storage.timeout();
        let open = |connections| {
            pool_options(engine, connections, timeout)
                .connect_lazy(&url)
                .with_context(|| format!("opening database {shown}"))
        };
        Ok(Self {
            writer: open(1)?,
            pool: open(READERS)?,
            engine,
            fence: None,
            timeout,
        })
    }

    /// Which engine this store runs on.
    pub fn engine(&self) -> Engine {
        self.engine
    }

    /// From now on, writes of robots' last poses by server `owner` land only while no other
    /// server is the last to have taken the robot's lease, so a server that lost a robot to
    /// another cannot overwrite the newer state with its own older one (several servers on one
    /// database).
    pub fn fence_owner(mut self, owner: &str) -> Self {
        self.fence = Some(owner.into());
        self
    }

    /// Begins a write transaction. SQLite's is IMMEDIATE: a transaction that reads before it
    /// writes would otherwise be refused its upgrade to a writer at once ("database is locked")
    /// when another writer came first, whatever the busy timeout.
    async fn begin_write(&self) -> Result<sqlx::Transaction<'static, sqlx::Any>, sqlx::Error> {
        match self.engine {
            Engine::Sqlite => self.writer.begin_with("BEGIN IMMEDIATE").await,
            Engine::Postgres => self.writer.begin().await,
        }
    }

    /// Copies the WAL's committed pages into the database file without waiting for readers or
    /// the writer (SQLite's PASSIVE checkpoint), on a read connection. A checkpoint run by the
    /// committing writer, as SQLite does by default every 1,000 pages, holds that commit and
    /// every write queued behind it for tens of milliseconds. Returns the WAL's pages and how
    /// many of them are in the database file now; PostgreSQL checkpoints by itself (0, 0).
    pub async fn checkpoint(&self) -> Result<(i64, i64), sqlx::Error> {
        if self.engine != Engine::Sqlite {
            return Ok((0, 0));
        }
        let row = sqlx::query("PRAGMA wal_checkpoint(PASSIVE)")
            .fetch_one(&self.pool)
            .await?;
        Ok((row.try_get(1)?, row.try_get(2)?))
    }

    /// Runs [`Store::checkpoint`] every second until the store closes (SQLite only).
    pub fn spawn_checkpointer(&self) -> tokio::task::JoinHandle<()> {
        let store = self.clone();
        tokio::spawn(async move {
            if store.engine != Engine::Sqlite {
                return;
            }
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

/// A pool of at most `connections` connections to `engine` that waits at most `acquire` for one
/// (reconnection attempts included); SQLite's get WAL mode, NORMAL synchronous, foreign keys, a
/// busy timeout of `acquire` too (another process holding the write lock delays a write that
/// long, no longer) and the backstop checkpoint size at connect.
fn pool_options(engine: Engine, connections: u32, acquire: Duration) -> AnyPoolOptions {
    let options = AnyPoolOptions::new()
        .max_connections(connections)
        .acquire_timeout(acquire);
    let busy_ms = acquire.as_millis();
    match engine {
        Engine::Postgres => options,
        Engine::Sqlite => options.after_connect(move |conn, _| {
            Box::pin(async move {
                // Checkpoints run beside the writer (`spawn_checkpointer`); a commit runs one
                // itself only when the WAL outgrows this many pages (4 KiB each).
                let pragmas = format!(
                    "PRAGMA journal_mode = WAL; PRAGMA synchronous = NORMAL; \
                     PRAGMA foreign_keys = ON; PRAGMA busy_timeout = {busy_ms}; \
                     PRAGMA wal_autocheckpoint = {BACKSTOP_CHECKPOINT_PAGES};"
                );
                conn.execute(sqlx::AssertSqlSafe(pragmas)).await.map(drop)
            })
        }),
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
/// `SQLITE_FULL`, `SQLITE_READONLY`, `SQLITE_IOERR`, `SQLITE_CANTOPEN`, `SQLITE_BUSY` and
/// `SQLITE_LOCKED` past the busy timeout (and their extended codes,
/// whose low byte is the primary code), PostgreSQL's insufficient-resources (`53…`), read-only
/// (`25006`), system-error (`58…`) and connection (`08…`) classes, an I/O error of the driver or a
/// pool that cannot reach the database.
pub fn storage_fault(e: &sqlx::Error) -> Option<&'static str> {
    match e {
        sqlx::Error::Io(_) => Some("an I/O error"),
        sqlx::Error::PoolTimedOut => {
            Some("the database did not answer in time (unreachable or locked)")
        }
        sqlx::Error::Database(d) if d.try_downcast_ref::<sqlx::sqlite::SqliteError>().is_none() => {
            postgres_fault(d.code()?.as_ref())
        }
        sqlx::Error::Database(d) => {
            let code: i64 = d.code()?.parse().ok()?;
            match code & 0xff {
                13 => Some("the disk is full"),
                5 | 6 => Some("another process holds the database's lock"),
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
    /// while the database cannot write and 200 again as soon as it can. It gives up after
    /// `storage.timeout_ms` (connection and query together) with [`sqlx::Error::PoolTimedOut`],
    /// so a database that hangs without refusing is reported as fast as one that is gone.
    pub async fn probe_write(&self) -> Result<(), sqlx::Error> {
        let probe = sqlx::query(
            "INSERT INTO readiness (id, checked_ns) VALUES (1, $1) \
             ON CONFLICT (id) DO UPDATE SET checked_ns = excluded.checked_ns",
        )
        .bind(now_ns())
        .execute(&self.writer);
        match tokio::time::timeout(self.timeout, probe).await {
            Ok(done) => done.map(drop),
            Err(_) => Err(sqlx::Error::PoolTimedOut),
        }
    }

    /// How long a call waits for a connection (`storage.timeout_ms`).
    pub fn timeout(&self) -> Duration {
        self.timeout
    }
}

/// What a PostgreSQL SQLSTATE `code` says of the storage, when it is a fault of it.
fn postgres_fault(code: &str) -> Option<&'static str> {
    match code {
        "53100" => Some("the disk is full"),
        "25006" => Some("the database is read-only"),
        c if c.starts_with("53") => Some("the database is out of resources"),
        c if c.starts_with("58") => Some("a disk I/O error"),
        c if c.starts_with("08") || c.starts_with("57P") => Some("the database cannot be reached"),
        _ => None,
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

/// Runs the test body `$name(engine)` once on SQLite and once on PostgreSQL (the store's tests).
#[cfg(test)]
macro_rules! on_both {
    ($name:ident) => {
        mod $name {
            #[tokio::test]
            async fn sqlite() {
                super::$name(super::Engine::Sqlite).await
            }
            #[tokio::test]
            async fn postgres() {
                super::$name(super::Engine::Postgres).await
            }
        }
    };
}

#[cfg(test)]
mod tests;
#[cfg(test)]
mod tests_leases;
#[cfg(test)]
mod tests_surveys;
