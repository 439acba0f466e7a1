//! Registered robots.

use sqlx::Row;

use super::{Store, StoreError, is_unique_violation};

/// A registered robot as stored.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotRecord {
    /// Robot id (`wheelchair-1`).
    pub id: String,
    /// Human-readable name.
    pub name: String,
    /// The map it localizes in.
    pub map_id: String,
    /// SHA-256 of its token, hex.
    pub token_hash: String,
    /// Registration time, UNIX-epoch nanoseconds.
    pub created_ns: i64,
}

fn decode(r: &sqlx::any::AnyRow) -> Result<RobotRecord, sqlx::Error> {
    Ok(RobotRecord {
        id: r.try_get("id")?,
        name: r.try_get("name")?,
        map_id: r.try_get("map_id")?,
        token_hash: r.try_get("token_hash")?,
        created_ns: r.try_get("created_ns")?,
    })
}

impl Store {
    /// Every robot, ordered by id.
    pub async fn list_robots(&self) -> Result<Vec<RobotRecord>, sqlx::Error> {
        let rows =
            sqlx::query("SELECT id, name, map_id, token_hash, created_ns FROM robots ORDER BY id")
                .fetch_all(&self.pool)
                .await?;
        rows.iter().map(decode).collect()
    }

    /// Stores a new robot; `Exists` if the id is taken, `NotFound` if its map
    /// does not exist.
    pub async fn insert_robot(&self, robot: &RobotRecord) -> Result<(), StoreError> {
        let res = sqlx::query(
            "INSERT INTO robots (id, name, map_id, token_hash, created_ns) \
             SELECT $1, $2, $3, $4, $5 WHERE EXISTS (SELECT 1 FROM maps WHERE id = $6)",
        )
        .bind(&robot.id)
        .bind(&robot.name)
        .bind(&robot.map_id)
        .bind(&robot.token_hash)
        .bind(robot.created_ns)
        .bind(&robot.map_id)
        .execute(&self.writer)
        .await;
        match res {
            Err(e) if is_unique_violation(&e) => Err(StoreError::Exists),
            Err(e) => Err(e.into()),
            Ok(done) if done.rows_affected() == 0 => Err(StoreError::NotFound),
            Ok(_) => Ok(()),
        }
    }

    /// Deletes a robot with its poses and history; `NotFound` if unknown.
    pub async fn delete_robot(&self, id: &str) -> Result<(), StoreError> {
        let done = sqlx::query("DELETE FROM robots WHERE id = $1")
            .bind(id)
            .execute(&self.writer)
            .await?;
        if done.rows_affected() == 0 {
            return Err(StoreError::NotFound);
        }
        Ok(())
    }
}
