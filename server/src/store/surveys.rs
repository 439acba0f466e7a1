//! Survey sessions, their recorded frames, and earlier map versions.

use sqlx::Row;

use super::{Store, StoreError, is_unique_violation, now_ns};
use asterism_model::map::MapDocument;

/// A survey session as stored.
#[derive(Debug, Clone, PartialEq)]
pub struct SurveyRecord {
    /// Its id (`s-…`).
    pub id: String,
    /// The map it surveys.
    pub map_id: String,
    /// `recording`, `solving`, `solved`, `failed` or `applied`.
    pub status: String,
    /// Landmarks of the map whose positions anchor it.
    pub reference_ids: Vec<String>,
    /// Where new LEDs are first placed, metres; `None` for the references' height or 3 m.
    pub ceiling_height_m: Option<f64>,
    /// UNIX-epoch ns.
    pub created_ns: i64,
    /// UNIX-epoch ns of the last change.
    pub updated_ns: i64,
    /// The estimate as JSON, once solved.
    pub result: Option<String>,
    /// Why solving failed.
    pub error: Option<String>,
}

/// One recorded frame.
#[derive(Debug, Clone, PartialEq)]
pub struct SurveyFrameRow {
    /// The robot that saw it.
    pub robot_id: String,
    /// Capture time, edge clock, UNIX-epoch ns.
    pub capture_ns: i64,
    /// Cumulative odometry (x m, y m, θ rad).
    pub odom: [f64; 3],
    /// Camera offset in the base frame, metres.
    pub camera: [f64; 3],
    /// (colour, bearing x, y, z, σ rad) of each LED.
    pub leds: Vec<(String, f64, f64, f64, f64)>,
}

/// Counts of what a survey recorded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SurveyCounts {
    /// Frames.
    pub frames: i64,
    /// Distinct robots.
    pub robots: i64,
}

/// What [`Store::apply_survey`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SurveyApply {
    /// The proposal is the map now, at this version.
    Applied {
        /// The map's new version.
        version: i64,
    },
    /// Nothing changed: the map is no longer at the expected version.
    MapChanged {
        /// The version it is at.
        version: i64,
    },
    /// Nothing changed: the survey is no longer `solved` (applied or solved again meanwhile).
    NotSolved,
}

fn record(r: &sqlx::any::AnyRow) -> Result<SurveyRecord, sqlx::Error> {
    let refs: String = r.try_get("reference_ids")?;
    Ok(SurveyRecord {
        id: r.try_get("id")?,
        map_id: r.try_get("map_id")?,
        status: r.try_get("status")?,
        reference_ids: serde_json::from_str(&refs).map_err(|e| sqlx::Error::Decode(Box::new(e)))?,
        ceiling_height_m: r.try_get("ceiling_height_m")?,
        created_ns: r.try_get("created_ns")?,
        updated_ns: r.try_get("updated_ns")?,
        result: r.try_get("result")?,
        error: r.try_get("error")?,
    })
}

/// The columns of a [`SurveyRecord`], for `concat!` into static queries.
macro_rules! columns {
    () => {
        "id, map_id, status, reference_ids, ceiling_height_m, created_ns, updated_ns, result, error"
    };
}

impl Store {
    /// Stores a new survey; `Exists` if the id is taken, `NotFound` if the map is unknown.
    pub async fn insert_survey(&self, s: &SurveyRecord) -> Result<(), StoreError> {
        let refs = serde_json::to_string(&s.reference_ids).unwrap_or_else(|_| "[]".into());
        let res = sqlx::query(
            "INSERT INTO surveys (id, map_id, status, reference_ids, ceiling_height_m, created_ns, \
             updated_ns) SELECT $1, $2, $3, $4, $5, $6, $7 WHERE EXISTS (SELECT 1 FROM maps WHERE id = $8)",
        )
        .bind(&s.id)
        .bind(&s.map_id)
        .bind(&s.status)
        .bind(refs)
        .bind(s.ceiling_height_m)
        .bind(s.created_ns)
        .bind(s.updated_ns)
        .bind(&s.map_id)
        .execute(&self.writer)
        .await;
        match res {
            Err(e) if is_unique_violation(&e) => Err(StoreError::Exists),
            Err(e) => Err(e.into()),
            Ok(done) if done.rows_affected() == 0 => Err(StoreError::NotFound),
            Ok(_) => Ok(()),
        }
    }

    /// One survey of a map.
    pub async fn get_survey(
        &self,
        map_id: &str,
        id: &str,
    ) -> Result<Option<SurveyRecord>, sqlx::Error> {
        let row = sqlx::query(concat!(
            "SELECT ",
            columns!(),
            " FROM surveys WHERE map_id = $1 AND id = $2"
        ))
        .bind(map_id)
        .bind(id)
        .fetch_optional(&self.pool)
        .await?;
        row.as_ref().map(record).transpose()
    }

    /// A map's surveys, oldest first.
    pub async fn list_surveys(&self, map_id: &str) -> Result<Vec<SurveyRecord>, sqlx::Error> {
        let rows = sqlx::query(concat!(
            "SELECT ",
            columns!(),
            " FROM surveys WHERE map_id = $1 ORDER BY created_ns, id"
        ))
        .bind(map_id)
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(record).collect()
    }

    /// Surveys still recording, for the recorder at start.
    pub async fn recording_surveys(&self) -> Result<Vec<SurveyRecord>, sqlx::Error> {
        let rows = sqlx::query(concat!(
            "SELECT ",
            columns!(),
            " FROM surveys WHERE status = 'recording' ORDER BY created_ns"
        ))
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(record).collect()
    }

    /// Sets a survey's status with its result or error; `NotFound` if it is gone.
    pub async fn finish_survey(
        &self,
        id: &str,
        status: &str,
        result: Option<&str>,
        error: Option<&str>,
    ) -> Result<(), StoreError> {
        let done = sqlx::query(
            "UPDATE surveys SET status = $1, result = $2, error = $3, updated_ns = $4 WHERE id = $5",
        )
        .bind(status)
        .bind(result)
        .bind(error)
        .bind(now_ns())
        .bind(id)
        .execute(&self.writer)
        .await?;
        if done.rows_affected() == 0 {
            return Err(StoreError::NotFound);
        }
        Ok(())
    }

    /// Stops a recording survey for its solve (status `solving`); false when it was not recording.
    pub async fn stop_recording(&self, id: &str) -> Result<bool, sqlx::Error> {
        let done = sqlx::query(
            "UPDATE surveys SET status = 'solving', updated_ns = $1 \
             WHERE id = $2 AND status = 'recording'",
        )
        .bind(now_ns())
        .bind(id)
        .execute(&self.writer)
        .await?;
        Ok(done.rows_affected() > 0)
    }

    /// The ids of the surveys being solved.
    pub async fn solving_surveys(&self) -> Result<Vec<String>, sqlx::Error> {
        sqlx::query_scalar("SELECT id FROM surveys WHERE status = 'solving' ORDER BY id")
            .fetch_all(&self.pool)
            .await
    }

    /// Notes that `server_id` stopped recording `survey_id` and stored every frame it held of it
    /// (a survey deleted meanwhile needs no note).
    pub async fn note_survey_flushed(
        &self,
        survey_id: &str,
        server_id: &str,
    ) -> Result<(), sqlx::Error> {
        let res = sqlx::query(
            "INSERT INTO survey_flushes (survey_id, server_id) VALUES ($1, $2) \
             ON CONFLICT DO NOTHING",
        )
        .bind(survey_id)
        .bind(server_id)
        .execute(&self.writer)
        .await;
        match res {
            Err(sqlx::Error::Database(d)) if d.is_foreign_key_violation() => Ok(()),
            Err(e) => Err(e),
            Ok(_) => Ok(()),
        }
    }

    /// The servers that noted [`Store::note_survey_flushed`] for `survey_id`.
    pub async fn survey_flushes(&self, survey_id: &str) -> Result<Vec<String>, sqlx::Error> {
        sqlx::query_scalar(
            "SELECT server_id FROM survey_flushes WHERE survey_id = $1 ORDER BY server_id",
        )
        .bind(survey_id)
        .fetch_all(&self.pool)
        .await
    }

    /// Deletes a survey with its frames; `NotFound` if unknown.
    pub async fn delete_survey(&self, map_id: &str, id: &str) -> Result<(), StoreError> {
        let done = sqlx::query("DELETE FROM surveys WHERE map_id = $1 AND id = $2")
            .bind(map_id)
            .bind(id)
            .execute(&self.writer)
            .await?;
        if done.rows_affected() == 0 {
            return Err(StoreError::NotFound);
        }
        Ok(())
    }

    /// Appends frames to a survey (a frame recorded twice, as after a replay, is kept once).
    pub async fn add_survey_frames(
        &self,
        survey_id: &str,
        frames: &[SurveyFrameRow],
    ) -> Result<(), sqlx::Error> {
        let mut tx = self.writer.begin().await?;
        // 11 parameters a row; SQLite allows 32,766 a statement.
        for chunk in frames.chunks(500) {
            let sql = format!(
                "INSERT INTO survey_frames (survey_id, robot_id, capture_ns, odom_x, odom_y, \
                 odom_theta, camera_x, camera_y, camera_z, leds) {} ON CONFLICT DO NOTHING",
                super::sql::values(chunk.len(), 10)
            );
            let mut q = sqlx::query(sqlx::AssertSqlSafe(sql));
            for f in chunk {
                let leds = serde_json::to_string(&f.leds).unwrap_or_else(|_| "[]".into());
                q = q
                    .bind(survey_id)
                    .bind(&f.robot_id)
                    .bind(f.capture_ns)
                    .bind(f.odom[0])
                    .bind(f.odom[1])
                    .bind(f.odom[2])
                    .bind(f.camera[0])
                    .bind(f.camera[1])
                    .bind(f.camera[2])
                    .bind(leds);
            }
            q.execute(&mut *tx).await?;
        }
        tx.commit().await
    }

    /// Every frame of a survey, each robot's in capture order.
    pub async fn survey_frames(&self, survey_id: &str) -> Result<Vec<SurveyFrameRow>, sqlx::Error> {
        let rows = sqlx::query(
            "SELECT robot_id, capture_ns, odom_x, odom_y, odom_theta, camera_x, camera_y, \
             camera_z, leds FROM survey_frames WHERE survey_id = $1 ORDER BY robot_id, capture_ns",
        )
        .bind(survey_id)
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                let leds: String = r.try_get("leds")?;
                Ok(SurveyFrameRow {
                    robot_id: r.try_get("robot_id")?,
                    capture_ns: r.try_get("capture_ns")?,
                    odom: [
                        r.try_get("odom_x")?,
                        r.try_get("odom_y")?,
                        r.try_get("odom_theta")?,
                    ],
                    camera: [
                        r.try_get("camera_x")?,
                        r.try_get("camera_y")?,
                        r.try_get("camera_z")?,
                    ],
                    leds: serde_json::from_str(&leds)
                        .map_err(|e| sqlx::Error::Decode(Box::new(e)))?,
                })
            })
            .collect()
    }

    /// How many frames and robots a survey recorded.
    pub async fn survey_counts(&self, survey_id: &str) -> Result<SurveyCounts, sqlx::Error> {
        let row = sqlx::query(
            "SELECT COUNT(*) AS frames, COUNT(DISTINCT robot_id) AS robots FROM survey_frames \
             WHERE survey_id = $1",
        )
        .bind(survey_id)
        .fetch_one(&self.pool)
        .await?;
        Ok(SurveyCounts {
            frames: row.try_get("frames")?,
            robots: row.try_get("robots")?,
        })
    }

    /// Replaces a map with `doc` if it is still at `expected_version` and survey `survey_id` is
    /// still `solved`, keeping the document it replaces as a version of its own and marking the
    /// survey applied, in one transaction (the map row is held at that version, so an edit on
    /// another server in between is found).
    pub async fn apply_survey(
        &self,
        survey_id: &str,
        doc: &MapDocument,
        expected_version: i64,
    ) -> Result<SurveyApply, StoreError> {
        let old = self.get_map(&doc.id).await?.ok_or(StoreError::NotFound)?;
        if old.version != expected_version {
            return Ok(SurveyApply::MapChanged {
                version: old.version,
            });
        }
        let saved =
            serde_json::to_string(&old.doc).map_err(|e| sqlx::Error::Decode(Box::new(e)))?;
        let mut tx = self.begin_write().await?;
        let held =
            sqlx::query("UPDATE maps SET updated_ns = updated_ns WHERE id = $1 AND version = $2")
                .bind(&doc.id)
                .bind(expected_version)
                .execute(&mut *tx)
                .await?;
        if held.rows_affected() == 0 {
            tx.rollback().await?;
            let version = self
                .get_map(&doc.id)
                .await?
                .ok_or(StoreError::NotFound)?
                .version;
            return Ok(SurveyApply::MapChanged { version });
        }
        let marked = sqlx::query(
            "UPDATE surveys SET status = 'applied', updated_ns = $1 \
             WHERE id = $2 AND status = 'solved'",
        )
        .bind(now_ns())
        .bind(survey_id)
        .execute(&mut *tx)
        .await?;
        if marked.rows_affected() == 0 {
            tx.rollback().await?;
            return Ok(SurveyApply::NotSolved);
        }
        sqlx::query(
            "INSERT INTO map_versions (map_id, version, document, saved_ns) VALUES ($1, $2, $3, $4) \
             ON CONFLICT (map_id, version) DO UPDATE SET document = excluded.document, \
             saved_ns = excluded.saved_ns",
        )
        .bind(&doc.id)
        .bind(old.version)
        .bind(saved)
        .bind(now_ns())
        .execute(&mut *tx)
        .await?;
        let version = super::maps::replace_in(&mut tx, doc).await?;
        tx.commit().await?;
        Ok(SurveyApply::Applied { version })
    }

    /// An earlier version of a map, kept when a survey replaced it.
    pub async fn map_version(
        &self,
        map_id: &str,
        version: i64,
    ) -> Result<Option<MapDocument>, sqlx::Error> {
        let doc: Option<String> = sqlx::query_scalar(
            "SELECT document FROM map_versions WHERE map_id = $1 AND version = $2",
        )
        .bind(map_id)
        .bind(version)
        .fetch_optional(&self.pool)
        .await?;
        doc.map(|d| serde_json::from_str(&d).map_err(|e| sqlx::Error::Decode(Box::new(e))))
            .transpose()
    }
}
