//! Servers sharing one database and the robot leases they hold: a robot's filter runs on the
//! one server whose lease on it has not expired (see `cluster`).

use sqlx::Row;

use super::{Engine, Store, now_ns};

/// A server's registration.
#[derive(Debug, Clone, PartialEq)]
pub struct ServerRecord {
    /// Random id chosen at start (a restarted server is a new one).
    pub id: String,
    /// Host name, for people.
    pub name: String,
    /// The gRPC address it listens on, for people.
    pub grpc_addr: String,
    /// PostgreSQL: the session advisory lock it holds while it lives.
    pub lock_key: Option<i64>,
    /// UNIX-epoch ns.
    pub started_ns: i64,
    /// Last heartbeat, UNIX-epoch ns.
    pub heartbeat_ns: i64,
    /// When it stopped or was found dead, UNIX-epoch ns.
    pub stopped_ns: Option<i64>,
}

/// A robot's lease.
#[derive(Debug, Clone, PartialEq)]
pub struct LeaseRecord {
    /// The robot.
    pub robot_id: String,
    /// The server holding it.
    pub owner: String,
    /// When it lapses unless renewed, UNIX-epoch ns.
    pub expires_ns: i64,
    /// When its owner took it, UNIX-epoch ns.
    pub acquired_ns: i64,
    /// Grows each time the lease changes hands.
    pub epoch: i64,
}

/// What asking for a lease gave.
#[derive(Debug, Clone, PartialEq)]
pub enum Acquired {
    /// This server took it now (it was free, lapsed, or its owner is dead): the robot's state
    /// must be read back from the database before its stream goes on.
    Taken {
        /// The lease's epoch now.
        epoch: i64,
        /// The server that held it before, if any.
        from: Option<String>,
    },
    /// This server held it already and renewed it.
    Renewed,
    /// Another server holds it.
    Held(LeaseRecord),
}

/// The advisory-lock class of servers' liveness locks (PostgreSQL's two-key form: class, key).
const LIVENESS_CLASS: i32 = 0x4153_5452; // "ASTR"

fn decode_lease(r: &sqlx::any::AnyRow) -> Result<LeaseRecord, sqlx::Error> {
    Ok(LeaseRecord {
        robot_id: r.try_get("robot_id")?,
        owner: r.try_get("owner")?,
        expires_ns: r.try_get("expires_ns")?,
        acquired_ns: r.try_get("acquired_ns")?,
        epoch: r.try_get("epoch")?,
    })
}

fn decode_server(r: &sqlx::any::AnyRow) -> Result<ServerRecord, sqlx::Error> {
    Ok(ServerRecord {
        id: r.try_get("id")?,
        name: r.try_get("name")?,
        grpc_addr: r.try_get("grpc_addr")?,
        lock_key: r.try_get("lock_key")?,
        started_ns: r.try_get("started_ns")?,
        heartbeat_ns: r.try_get("heartbeat_ns")?,
        stopped_ns: r.try_get("stopped_ns")?,
    })
}

impl Store {
    /// Registers a starting server.
    pub async fn register_server(&self, s: &ServerRecord) -> Result<(), sqlx::Error> {
        sqlx::query(
            "INSERT INTO servers (id, name, grpc_addr, lock_key, started_ns, heartbeat_ns) \
             VALUES ($1, $2, $3, $4, $5, $6)",
        )
        .bind(&s.id)
        .bind(&s.name)
        .bind(&s.grpc_addr)
        .bind(s.lock_key)
        .bind(s.started_ns)
        .bind(s.heartbeat_ns)
        .execute(&self.writer)
        .await
        .map(drop)
    }

    /// Now on the clock that stamps leases and heartbeats, UNIX-epoch ns: PostgreSQL's, which
    /// every server sharing the database reads, so the servers' own clocks need not agree; on
    /// SQLite, whose file has one server, this machine's.
    pub async fn clock_ns(&self) -> Result<i64, sqlx::Error> {
        match self.engine {
            Engine::Sqlite => Ok(now_ns()),
            Engine::Postgres => {
                sqlx::query_scalar(
                    "SELECT CAST(EXTRACT(EPOCH FROM clock_timestamp()) * 1000000000 AS BIGINT)",
                )
                .fetch_one(&self.pool)
                .await
            }
        }
    }

    /// Every registered server, oldest first.
    pub async fn servers(&self) -> Result<Vec<ServerRecord>, sqlx::Error> {
        let rows = sqlx::query(
            "SELECT id, name, grpc_addr, lock_key, started_ns, heartbeat_ns, stopped_ns \
             FROM servers ORDER BY started_ns, id",
        )
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(decode_server).collect()
    }

    /// Marks server `id` stopped at `now_ns` (cleanly, or found dead) and lets its leases lapse.
    pub async fn stop_server(&self, id: &str, now_ns: i64) -> Result<(), sqlx::Error> {
        let mut tx = self.writer.begin().await?;
        sqlx::query("UPDATE servers SET stopped_ns = $1 WHERE id = $2 AND stopped_ns IS NULL")
            .bind(now_ns)
            .bind(id)
            .execute(&mut *tx)
            .await?;
        sqlx::query("UPDATE robot_leases SET expires_ns = 0 WHERE owner = $1")
            .bind(id)
            .execute(&mut *tx)
            .await?;
        tx.commit().await
    }

    /// Forgets servers stopped before `before_ns` (their rows are history only).
    pub async fn prune_servers(&self, before_ns: i64) -> Result<u64, sqlx::Error> {
        let done = sqlx::query("DELETE FROM servers WHERE stopped_ns < $1")
            .bind(before_ns)
            .execute(&self.writer)
            .await?;
        Ok(done.rows_affected())
    }

    /// Server `id`'s heartbeat: records `now_ns` (and that it lives, should another server have
    /// marked it stopped) and extends every lease it holds to
    /// `expires_ns` (not those it released). Returns the robots it still holds (a lease taken over by another server is
    /// not among them).
    pub async fn heartbeat(
        &self,
        id: &str,
        now_ns: i64,
        expires_ns: i64,
    ) -> Result<Vec<String>, sqlx::Error> {
        let mut tx = self.writer.begin().await?;
        // A server another took for dead while it lived (a long pause) is alive again.
        sqlx::query("UPDATE servers SET heartbeat_ns = $1, stopped_ns = NULL WHERE id = $2")
            .bind(now_ns)
            .bind(id)
            .execute(&mut *tx)
            .await?;
        let held: Vec<String> = sqlx::query_scalar(
            "UPDATE robot_leases SET expires_ns = $1 WHERE owner = $2 AND expires_ns <> 0 \
             RETURNING robot_id",
        )
        .bind(expires_ns)
        .bind(id)
        .fetch_all(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(held)
    }

    /// Asks for robot `robot_id`'s lease for server `owner` until `expires_ns`: granted when the
    /// robot has no lease, when it lapsed before `now_ns`, when `owner` holds it already, or when
    /// its holder is marked stopped. `Held` names the live holder otherwise.
    pub async fn acquire_lease(
        &self,
        robot_id: &str,
        owner: &str,
        now_ns: i64,
        expires_ns: i64,
    ) -> Result<Acquired, sqlx::Error> {
        let before = self.lease(robot_id).await?;
        let row = sqlx::query(
            "INSERT INTO robot_leases (robot_id, owner, expires_ns, acquired_ns, epoch) \
             SELECT $1, $2, $3, $4, 1 WHERE EXISTS (SELECT 1 FROM robots WHERE id = $1) \
             ON CONFLICT (robot_id) DO UPDATE SET owner = excluded.owner, \
             expires_ns = excluded.expires_ns, \
             acquired_ns = CASE WHEN robot_leases.owner = excluded.owner \
               THEN robot_leases.acquired_ns ELSE excluded.acquired_ns END, \
             epoch = CASE WHEN robot_leases.owner = excluded.owner \
               THEN robot_leases.epoch ELSE robot_leases.epoch + 1 END \
             WHERE robot_leases.owner = excluded.owner OR robot_leases.expires_ns < excluded.acquired_ns \
               OR robot_leases.owner IN (SELECT id FROM servers WHERE stopped_ns IS NOT NULL) \
             RETURNING owner, epoch, acquired_ns",
        )
        .bind(robot_id)
        .bind(owner)
        .bind(expires_ns)
        .bind(now_ns)
        .fetch_optional(&self.writer)
        .await?;
        match row {
            Some(r) => {
                let acquired: i64 = r.try_get("acquired_ns")?;
                let renewed =
                    acquired != now_ns && before.as_ref().is_some_and(|l| l.owner == owner);
                if renewed {
                    return Ok(Acquired::Renewed);
                }
                Ok(Acquired::Taken {
                    epoch: r.try_get("epoch")?,
                    from: before.map(|l| l.owner).filter(|o| o != owner),
                })
            }
            None => match self.lease(robot_id).await? {
                Some(held) => Ok(Acquired::Held(held)),
                // Released between the two statements, or the robot is gone.
                None => Err(sqlx::Error::RowNotFound),
            },
        }
    }

    /// Gives robot `robot_id`'s lease up, if `owner` holds it: it lapses at once (expiry 0) but
    /// keeps its owner and epoch, so the same server taking it again knows nobody held it
    /// meanwhile ([`Acquired::Renewed`]) and a write fenced on it still lands.
    pub async fn release_lease(&self, robot_id: &str, owner: &str) -> Result<bool, sqlx::Error> {
        let done = sqlx::query(
            "UPDATE robot_leases SET expires_ns = 0 WHERE robot_id = $1 AND owner = $2",
        )
        .bind(robot_id)
        .bind(owner)
        .execute(&self.writer)
        .await?;
        Ok(done.rows_affected() > 0)
    }

    /// Robot `robot_id`'s lease, if any server holds one.
    pub async fn lease(&self, robot_id: &str) -> Result<Option<LeaseRecord>, sqlx::Error> {
        let row = sqlx::query(
            "SELECT robot_id, owner, expires_ns, acquired_ns, epoch FROM robot_leases \
             WHERE robot_id = $1",
        )
        .bind(robot_id)
        .fetch_optional(&self.writer)
        .await?;
        row.as_ref().map(decode_lease).transpose()
    }

    /// Every lease, by robot.
    pub async fn leases(&self) -> Result<Vec<LeaseRecord>, sqlx::Error> {
        let rows = sqlx::query(
            "SELECT robot_id, owner, expires_ns, acquired_ns, epoch FROM robot_leases \
             ORDER BY robot_id",
        )
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(decode_lease).collect()
    }

    /// PostgreSQL: a connection of its own holding the session advisory lock `key`, which the
    /// database frees the moment that connection ends — its server's process exiting, killed
    /// or not; an error when another connection holds it. `None` on SQLite, which has no such
    /// locks (one server per file).
    pub async fn hold_liveness_lock(
        &self,
        key: i32,
    ) -> Result<Option<sqlx::AnyConnection>, sqlx::Error> {
        if self.engine != Engine::Postgres {
            return Ok(None);
        }
        let mut conn = self.pool.acquire().await?.detach();
        // Never waits: a backend of this server's broken connection may hold it a little longer.
        let taken: bool = sqlx::query_scalar("SELECT pg_try_advisory_lock($1, $2)")
            .bind(LIVENESS_CLASS)
            .bind(key)
            .fetch_one(&mut conn)
            .await?;
        if !taken {
            let _ = sqlx::Connection::close(conn).await;
            return Err(sqlx::Error::Protocol(format!(
                "liveness lock {key} is held by another connection"
            )));
        }
        Ok(Some(conn))
    }

    /// PostgreSQL: whether some connection holds the liveness lock `key` (its server lives).
    /// SQLite: `None` (unknown).
    pub async fn liveness_lock_held(&self, key: i32) -> Result<Option<bool>, sqlx::Error> {
        if self.engine != Engine::Postgres {
            return Ok(None);
        }
        // The two-key form: classid is the first key, objid the second, objsubid 2.
        let held: i64 = sqlx::query_scalar(
            "SELECT COUNT(*) FROM pg_locks WHERE locktype = 'advisory' AND granted \
             AND objsubid = 2 AND classid::bigint = $1 AND objid::bigint = $2",
        )
        .bind(i64::from(LIVENESS_CLASS))
        .bind(i64::from(key))
        .fetch_one(&self.pool)
        .await?;
        Ok(Some(held > 0))
    }
}
