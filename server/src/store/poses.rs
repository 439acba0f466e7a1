//! Last poses (restored at start) and pose history (written in batches).

use std::collections::HashSet;

use serde::{Deserialize, Serialize};
use sqlx::Row;

use super::Store;

/// Where an edge session stood when its pose was stored, so a reconnect
/// after a restart continues from the same odometry baseline.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LinkState {
    /// The edge's session id (`Hello.session`).
    pub session: u64,
    /// Highest sequence number applied.
    pub last_seq: u64,
    /// Capture time of the odometry baseline, UNIX-epoch ns.
    pub odom_stamp_ns: i64,
    /// Cumulative odometry pose at the baseline (x m, y m, θ rad), odometry frame.
    pub odom: [f64; 3],
    /// Its covariance, row-major.
    pub odom_cov: [f64; 9],
}

/// Where a page of a robot's history ended: the last row's stamp and its row id. Opaque to
/// clients: [`HistoryCursor::encode`] gives 32 hex digits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HistoryCursor {
    /// The row's capture time, UNIX-epoch ns.
    pub stamp_ns: i64,
    /// The row's id, which orders rows of one stamp.
    pub row: i64,
}

impl HistoryCursor {
    /// The cursor as 32 lowercase hex digits.
    pub fn encode(&self) -> String {
        let mut bytes = [0u8; 16];
        bytes[..8].copy_from_slice(&self.stamp_ns.to_be_bytes());
        bytes[8..].copy_from_slice(&self.row.to_be_bytes());
        hex::encode(bytes)
    }

    /// Parses [`encode`](Self::encode)'s form; `None` for anything else.
    pub fn decode(text: &str) -> Option<Self> {
        let bytes: [u8; 16] = hex::decode(text).ok()?.try_into().ok()?;
        let (stamp, row) = bytes.split_at(8);
        Some(Self {
            stamp_ns: i64::from_be_bytes(stamp.try_into().ok()?),
            row: i64::from_be_bytes(row.try_into().ok()?),
        })
    }
}

/// One pose row: a robot's estimate at a capture time.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredPose {
    /// Robot id.
    pub robot_id: String,
    /// Map the pose is in.
    pub map_id: String,
    /// Map-frame position, metres.
    pub x: f64,
    /// Map-frame position, metres.
    pub y: f64,
    /// Heading, radians.
    pub theta: f64,
    /// Covariance over (x, y, θ), row-major.
    pub covariance: [f64; 9],
    /// Capture time the pose is valid at, UNIX-epoch nanoseconds.
    pub stamp_ns: i64,
    /// Tracking status name (`tracking`, …).
    pub status: String,
    /// Capture time of the last accepted fix, UNIX-epoch nanoseconds.
    pub last_fix_ns: Option<i64>,
    /// The edge session's state (kept with the last pose only).
    pub link: Option<LinkState>,
    /// The camera tilt learned so far (kept with the last pose only; `None` leaves the stored
    /// one as it is).
    pub camera_tilt: Option<asterism_localize::locate::tilt::TiltState>,
}

/// Rows per multi-row insert (at most 11 parameters each). Kept small: SQLite finds a numbered
/// parameter by a linear scan of the statement's names, and sqlx looks up every one when it
/// binds, so binding a statement of n parameters costs n² / 2 steps (500 rows took a quarter
/// of a busy server's CPU); at 32 rows a batch is a few statements, each prepared once and
/// cached (a batch's last, shorter chunk is one of 31 more).
const CHUNK: usize = 32;

fn cov_json(c: &[f64; 9]) -> String {
    serde_json::to_string(c).unwrap_or_else(|_| "[]".into())
}

fn decode(r: &sqlx::any::AnyRow, robot_id: Option<&str>) -> Result<StoredPose, sqlx::Error> {
    let cov: String = r.try_get("covariance")?;
    let covariance: [f64; 9] =
        serde_json::from_str(&cov).map_err(|e| sqlx::Error::Decode(Box::new(e)))?;
    Ok(StoredPose {
        robot_id: match robot_id {
            Some(id) => id.to_owned(),
            None => r.try_get("robot_id")?,
        },
        map_id: r.try_get("map_id")?,
        x: r.try_get("x")?,
        y: r.try_get("y")?,
        theta: r.try_get("theta")?,
        covariance,
        stamp_ns: r.try_get("stamp_ns")?,
        status: r.try_get("status")?,
        last_fix_ns: r.try_get("last_fix_ns").unwrap_or(None),
        link: r
            .try_get::<Option<String>, _>("link_state")
            .unwrap_or(None)
            .and_then(|s| serde_json::from_str(&s).ok()),
        camera_tilt: r
            .try_get::<Option<String>, _>("camera_tilt")
            .unwrap_or(None)
            .and_then(|s| serde_json::from_str(&s).ok()),
    })
}

impl Store {
    /// Writes a batch: every row into the history, and the newest row of each
    /// robot as its last pose, in one transaction with multi-row inserts.
    /// Rows of robots deleted meanwhile are skipped, as are last poses the fence refuses; the
    /// answer is the robots whose last pose was written (what may be acknowledged).
    pub async fn write_pose_batch(
        &self,
        history: &[StoredPose],
        latest: &[StoredPose],
    ) -> Result<HashSet<String>, sqlx::Error> {
        let mut tx = self.writer.begin().await?;
        for chunk in history.chunks(CHUNK) {
            let mut q = sqlx::query(sqlx::AssertSqlSafe(self.history_insert(chunk.len())));
            for (i, p) in (0i64..).zip(chunk) {
                q = q
                    .bind(&p.robot_id)
                    .bind(p.stamp_ns)
                    .bind(&p.map_id)
                    .bind(p.x)
                    .bind(p.y)
                    .bind(p.theta)
                    .bind(cov_json(&p.covariance))
                    .bind(&p.status)
                    .bind(i);
            }
            if let Some(owner) = &self.fence {
                q = q.bind(owner.as_ref());
            }
            q.execute(&mut *tx).await?;
        }
        let mut written = HashSet::with_capacity(latest.len());
        for chunk in latest.chunks(CHUNK) {
            let mut q = sqlx::query_scalar(sqlx::AssertSqlSafe(self.last_pose_upsert(chunk.len())));
            for p in chunk {
                q = q
                    .bind(&p.robot_id)
                    .bind(&p.map_id)
                    .bind(p.x)
                    .bind(p.y)
                    .bind(p.theta)
                    .bind(cov_json(&p.covariance))
                    .bind(p.stamp_ns)
                    .bind(&p.status)
                    .bind(p.last_fix_ns)
                    .bind(p.link.and_then(|l| serde_json::to_string(&l).ok()))
                    .bind(p.camera_tilt.and_then(|t| serde_json::to_string(&t).ok()));
            }
            if let Some(owner) = &self.fence {
                q = q.bind(owner.as_ref());
            }
            written.extend(q.fetch_all(&mut *tx).await?);
        }
        tx.commit().await?;
        Ok(written)
    }

    /// With a fence, the condition that lets a write of the robot in column `robot` land: no
    /// other server than the fence's (parameter `$param`) is the robot's last lease holder.
    fn fence_on(&self, robot: &str, param: usize) -> Option<String> {
        self.fence.as_ref().map(|_| {
            format!(
                "NOT EXISTS (SELECT 1 FROM robot_leases WHERE robot_leases.robot_id = {robot} \
                 AND robot_leases.owner <> ${param})"
            )
        })
    }

    /// The insert of `rows` history rows (9 parameters each). The ninth column orders the rows,
    /// so rows of one stamp keep their order in `rowid` (PostgreSQL's semi-join would not keep
    /// the VALUES order by itself). With a fence, a robot's rows land only while no other server
    /// is the last to have held its lease (the parameter after the rows), as its last pose does.
    fn history_insert(&self, rows: usize) -> String {
        let fence = self
            .fence_on("v.column1", rows * 9 + 1)
            .map_or_else(String::new, |f| format!(" AND {f}"));
        format!(
            "INSERT INTO pose_history (robot_id, stamp_ns, map_id, x, y, theta, covariance, status) \
             SELECT v.column1, v.column2, v.column3, v.column4, v.column5, v.column6, v.column7, \
             v.column8 FROM ({}) AS v WHERE v.column1 IN (SELECT id FROM robots){fence} \
             ORDER BY v.column9",
            super::sql::values(rows, 9)
        )
    }

    /// The upsert of `rows` last poses (11 parameters each), returning the robots written. With
    /// a fence, a robot's existing row changes only while no other server is the last to have
    /// held its lease (the fence's server is the parameter after the rows): the last holder
    /// owns the robot's state until another server takes the lease, even after releasing it.
    fn last_pose_upsert(&self, rows: usize) -> String {
        let fence = self
            .fence_on("excluded.robot_id", rows * 11 + 1)
            .map_or_else(String::new, |f| format!(" WHERE {f}"));
        format!(
            "INSERT INTO robot_last_pose (robot_id, map_id, x, y, theta, covariance, stamp_ns, status, \
             last_fix_ns, link_state, camera_tilt) \
             SELECT v.* FROM ({}) AS v WHERE v.column1 IN (SELECT id FROM robots) \
             ON CONFLICT (robot_id) DO UPDATE SET map_id = excluded.map_id, x = excluded.x, \
             y = excluded.y, theta = excluded.theta, covariance = excluded.covariance, \
             stamp_ns = excluded.stamp_ns, status = excluded.status, last_fix_ns = excluded.last_fix_ns, \
             link_state = excluded.link_state, \
             camera_tilt = COALESCE(excluded.camera_tilt, robot_last_pose.camera_tilt){fence} \
             RETURNING robot_id",
            super::sql::values(rows, 11)
        )
    }

    /// One robot's last pose, if it has one: what a server that takes over the robot continues
    /// from.
    pub async fn last_pose(&self, robot_id: &str) -> Result<Option<StoredPose>, sqlx::Error> {
        let row = sqlx::query(
            "SELECT robot_id, map_id, x, y, theta, covariance, stamp_ns, status, last_fix_ns, link_state, \
             camera_tilt FROM robot_last_pose WHERE robot_id = $1",
        )
        .bind(robot_id)
        .fetch_optional(&self.pool)
        .await?;
        row.as_ref().map(|r| decode(r, None)).transpose()
    }

    /// Every robot's last pose, for restoring filters at start.
    pub async fn last_poses(&self) -> Result<Vec<StoredPose>, sqlx::Error> {
        let rows = sqlx::query(
            "SELECT robot_id, map_id, x, y, theta, covariance, stamp_ns, status, last_fix_ns, link_state, \
             camera_tilt FROM robot_last_pose ORDER BY robot_id",
        )
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(|r| decode(r, None)).collect()
    }

    /// A robot's history rows with `since_ns ≤ stamp ≤ until_ns`, oldest first, at most `limit`.
    pub async fn trajectory(
        &self,
        robot_id: &str,
        since_ns: i64,
        until_ns: i64,
        limit: u32,
    ) -> Result<Vec<StoredPose>, sqlx::Error> {
        let page = self
            .trajectory_page(robot_id, since_ns, until_ns, None, limit)
            .await?;
        Ok(page.into_iter().map(|(_, p)| p).collect())
    }

    /// One page of a robot's history: rows with `since_ns ≤ stamp ≤ until_ns` after the row
    /// `after` (its [`HistoryCursor`]), oldest first, at most `limit`, each with its cursor.
    /// Rows of one stamp are ordered by insertion, so paging never skips or repeats a row.
    pub async fn trajectory_page(
        &self,
        robot_id: &str,
        since_ns: i64,
        until_ns: i64,
        after: Option<HistoryCursor>,
        limit: u32,
    ) -> Result<Vec<(HistoryCursor, StoredPose)>, sqlx::Error> {
        let after = after.unwrap_or(HistoryCursor {
            stamp_ns: i64::MIN,
            row: i64::MIN,
        });
        let rows = sqlx::query(
            "SELECT rowid, map_id, x, y, theta, covariance, stamp_ns, status FROM pose_history \
             WHERE robot_id = $1 AND stamp_ns >= $2 AND stamp_ns <= $3 AND (stamp_ns, rowid) > ($4, $5) \
             ORDER BY stamp_ns, rowid LIMIT $6",
        )
        .bind(robot_id)
        .bind(since_ns)
        .bind(until_ns)
        .bind(after.stamp_ns)
        .bind(after.row)
        .bind(i64::from(limit))
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                let pose = decode(r, Some(robot_id))?;
                let cursor = HistoryCursor {
                    stamp_ns: pose.stamp_ns,
                    row: r.try_get("rowid")?,
                };
                Ok((cursor, pose))
            })
            .collect()
    }

    /// Deletes history rows older than `before_ns`; returns how many.
    pub async fn prune_history(&self, before_ns: i64) -> Result<u64, sqlx::Error> {
        let done = sqlx::query("DELETE FROM pose_history WHERE stamp_ns < $1")
            .bind(before_ns)
            .execute(&self.writer)
            .await?;
        Ok(done.rows_affected())
    }
}
