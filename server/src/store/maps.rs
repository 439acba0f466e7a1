//! Maps, landmarks and LEDs.

use sqlx::Row;

use super::{Store, StoreError, is_unique_violation, now_ns};
use asterism_model::map::{Landmark, Led, MapDocument, MapSummary};

/// A stored map with its version.
#[derive(Debug, Clone, PartialEq)]
pub struct MapRecord {
    /// The document as imported.
    pub doc: MapDocument,
    /// Grows on every change.
    pub version: i64,
}

impl Store {
    /// Lists every map with its landmark count.
    pub async fn list_maps(&self) -> Result<Vec<MapSummary>, sqlx::Error> {
        let rows = sqlx::query(
            "SELECT m.id, m.name, m.version, \
             (SELECT COUNT(*) FROM landmarks l WHERE l.map_id = m.id) AS n \
             FROM maps m ORDER BY m.id",
        )
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                Ok(MapSummary {
                    id: r.try_get("id")?,
                    name: r.try_get("name")?,
                    version: r.try_get("version")?,
                    landmarks: usize::try_from(r.try_get::<i64, _>("n")?).unwrap_or(0),
                })
            })
            .collect()
    }

    /// Loads one map document.
    pub async fn get_map(&self, id: &str) -> Result<Option<MapRecord>, sqlx::Error> {
        let Some(row) =
            sqlx::query("SELECT name, palette, max_led_spread_m, survey_sigma_m, version FROM maps WHERE id = $1")
                .bind(id)
                .fetch_optional(&self.pool)
                .await?
        else {
            return Ok(None);
        };
        let palette: String = row.try_get("palette")?;
        let palette: Vec<String> =
            serde_json::from_str(&palette).map_err(|e| sqlx::Error::Decode(Box::new(e)))?;
        let leds = sqlx::query(
            "SELECT l.id AS lid, d.colour, d.x, d.y, d.z FROM landmarks l \
             JOIN leds d ON d.map_id = l.map_id AND d.landmark_id = l.id \
             WHERE l.map_id = $1 ORDER BY l.ordinal, d.ordinal",
        )
        .bind(id)
        .fetch_all(&self.pool)
        .await?;
        let mut landmarks: Vec<Landmark> = Vec::new();
        for r in &leds {
            let lid: String = r.try_get("lid")?;
            let led = Led {
                colour: r.try_get("colour")?,
                x: r.try_get("x")?,
                y: r.try_get("y")?,
                z: r.try_get("z")?,
            };
            match landmarks.last_mut() {
                Some(last) if last.id == lid => last.leds.push(led),
                _ => landmarks.push(Landmark {
                    id: lid,
                    leds: vec![led],
                }),
            }
        }
        let doc = MapDocument {
            id: id.to_owned(),
            name: row.try_get("name")?,
            palette,
            max_led_spread_m: row.try_get("max_led_spread_m")?,
            survey_sigma_m: row.try_get("survey_sigma_m")?,
            landmarks,
        };
        Ok(Some(MapRecord {
            doc,
            version: row.try_get("version")?,
        }))
    }

    /// Ids of every map, for loading them at start.
    pub async fn map_ids(&self) -> Result<Vec<String>, sqlx::Error> {
        sqlx::query_scalar("SELECT id FROM maps ORDER BY id")
            .fetch_all(&self.pool)
            .await
    }

    /// Every map's id and version, by id (what a server compares its loaded maps with).
    pub async fn map_versions(&self) -> Result<Vec<(String, i64)>, sqlx::Error> {
        let rows = sqlx::query("SELECT id, version FROM maps ORDER BY id")
            .fetch_all(&self.pool)
            .await?;
        rows.iter()
            .map(|r| Ok((r.try_get("id")?, r.try_get("version")?)))
            .collect()
    }

    /// Stores a new map; `Exists` if the id is taken. Returns its version.
    pub async fn insert_map(&self, doc: &MapDocument) -> Result<i64, StoreError> {
        let mut tx = self.writer.begin().await?;
        let now = now_ns();
        let palette = serde_json::to_string(&doc.palette).unwrap_or_else(|_| "[]".into());
        let res = sqlx::query(
            "INSERT INTO maps (id, name, palette, max_led_spread_m, survey_sigma_m, version, \
             created_ns, updated_ns) VALUES ($1, $2, $3, $4, $5, 1, $6, $7)",
        )
        .bind(&doc.id)
        .bind(&doc.name)
        .bind(palette)
        .bind(doc.max_led_spread_m)
        .bind(doc.survey_sigma_m)
        .bind(now)
        .bind(now)
        .execute(&mut *tx)
        .await;
        match res {
            Err(e) if is_unique_violation(&e) => return Err(StoreError::Exists),
            other => other?,
        };
        insert_landmarks(&mut tx, &doc.id, &doc.landmarks).await?;
        tx.commit().await?;
        Ok(1)
    }

    /// Replaces an existing map whole; `NotFound` if there is none. Returns the
    /// new version.
    pub async fn replace_map(&self, doc: &MapDocument) -> Result<i64, StoreError> {
        let mut tx = self.writer.begin().await?;
        let version = replace_in(&mut tx, doc).await?;
        tx.commit().await?;
        Ok(version)
    }

    /// One landmark's change, written as that landmark's rows only (so an edit costs the same
    /// in a map of 10 landmarks as in one of 10,000), with the map's version bumped in the same
    /// transaction. `NotFound` when the map (or, for a replacement or deletion, the landmark)
    /// does not exist. Returns the new version.
    pub async fn edit_landmark(
        &self,
        map_id: &str,
        edit: LandmarkEdit<'_>,
    ) -> Result<i64, StoreError> {
        let mut tx = self.writer.begin().await?;
        let version: Option<i64> = sqlx::query_scalar(
            "UPDATE maps SET version = version + 1, updated_ns = $1 WHERE id = $2 RETURNING version",
        )
        .bind(now_ns())
        .bind(map_id)
        .fetch_optional(&mut *tx)
        .await?;
        let version = version.ok_or(StoreError::NotFound)?;
        match edit {
            LandmarkEdit::Add(landmark) => {
                let res = sqlx::query(
                    "INSERT INTO landmarks (map_id, id, ordinal) VALUES ($1, $2,                      (SELECT COALESCE(MAX(ordinal), -1) + 1 FROM landmarks WHERE map_id = $3))",
                )
                .bind(map_id)
                .bind(&landmark.id)
                .bind(map_id)
                .execute(&mut *tx)
                .await;
                match res {
                    Err(e) if is_unique_violation(&e) => return Err(StoreError::Exists),
                    other => other?,
                };
                insert_leds(&mut tx, map_id, std::slice::from_ref(landmark)).await?;
            }
            LandmarkEdit::Replace(landmark) => {
                let done = sqlx::query("DELETE FROM leds WHERE map_id = $1 AND landmark_id = $2")
                    .bind(map_id)
                    .bind(&landmark.id)
                    .execute(&mut *tx)
                    .await?;
                if done.rows_affected() == 0 {
                    return Err(StoreError::NotFound);
                }
                insert_leds(&mut tx, map_id, std::slice::from_ref(landmark)).await?;
            }
            LandmarkEdit::Delete(id) => {
                let done = sqlx::query("DELETE FROM landmarks WHERE map_id = $1 AND id = $2")
                    .bind(map_id)
                    .bind(id)
                    .execute(&mut *tx)
                    .await?;
                if done.rows_affected() == 0 {
                    return Err(StoreError::NotFound);
                }
            }
        }
        tx.commit().await?;
        Ok(version)
    }

    /// Deletes a map; `InUse` while robots are assigned to it.
    pub async fn delete_map(&self, id: &str) -> Result<(), StoreError> {
        // The transaction reads before it writes (see `begin_write`).
        let mut tx = self.begin_write().await?;
        let robots: Vec<String> =
            sqlx::query_scalar("SELECT id FROM robots WHERE map_id = $1 ORDER BY id LIMIT 5")
                .bind(id)
                .fetch_all(&mut *tx)
                .await?;
        if !robots.is_empty() {
            return Err(StoreError::InUse(format!(
                "map `{id}` is used by robots {}; delete or move them first",
                robots.join(", ")
            )));
        }
        let done = sqlx::query("DELETE FROM maps WHERE id = $1")
            .bind(id)
            .execute(&mut *tx)
            .await?;
        if done.rows_affected() == 0 {
            return Err(StoreError::NotFound);
        }
        tx.commit().await?;
        Ok(())
    }
}

/// Replaces the map `doc.id` whole inside the transaction `tx`; `NotFound` if there is none.
/// Returns the new version.
pub(super) async fn replace_in(
    tx: &mut sqlx::AnyConnection,
    doc: &MapDocument,
) -> Result<i64, StoreError> {
    let palette = serde_json::to_string(&doc.palette).unwrap_or_else(|_| "[]".into());
    let version: Option<i64> = sqlx::query_scalar(
        "UPDATE maps SET name = $1, palette = $2, max_led_spread_m = $3, survey_sigma_m = $4, \
         version = version + 1, updated_ns = $5 WHERE id = $6 RETURNING version",
    )
    .bind(&doc.name)
    .bind(palette)
    .bind(doc.max_led_spread_m)
    .bind(doc.survey_sigma_m)
    .bind(now_ns())
    .bind(&doc.id)
    .fetch_optional(&mut *tx)
    .await?;
    let version = version.ok_or(StoreError::NotFound)?;
    sqlx::query("DELETE FROM landmarks WHERE map_id = $1")
        .bind(&doc.id)
        .execute(&mut *tx)
        .await?;
    insert_landmarks(tx, &doc.id, &doc.landmarks).await?;
    Ok(version)
}

/// A change to one landmark of a map.
#[derive(Debug, Clone, Copy)]
pub enum LandmarkEdit<'a> {
    /// A new landmark, after the map's others.
    Add(&'a Landmark),
    /// New LEDs for the landmark of the same id, which keeps its place in the map.
    Replace(&'a Landmark),
    /// Removes the landmark of this id with its LEDs.
    Delete(&'a str),
}

/// Inserts landmarks and their LEDs with multi-row inserts.
async fn insert_landmarks(
    tx: &mut sqlx::AnyConnection,
    map_id: &str,
    landmarks: &[Landmark],
) -> Result<(), sqlx::Error> {
    // SQLite allows 32,766 bound parameters per statement, PostgreSQL 65,535; stay well below.
    let ordered: Vec<(i64, &Landmark)> = (0i64..).zip(landmarks.iter()).collect();
    for chunk in ordered.chunks(1000) {
        let sql = format!(
            "INSERT INTO landmarks (map_id, id, ordinal) {}",
            super::sql::values(chunk.len(), 3)
        );
        let mut q = sqlx::query(sqlx::AssertSqlSafe(sql));
        for (ordinal, l) in chunk {
            q = q.bind(map_id).bind(&l.id).bind(*ordinal);
        }
        q.execute(&mut *tx).await?;
    }
    insert_leds(tx, map_id, landmarks).await
}

/// Inserts the LEDs of `landmarks` (whose rows exist) with multi-row inserts.
async fn insert_leds(
    tx: &mut sqlx::AnyConnection,
    map_id: &str,
    landmarks: &[Landmark],
) -> Result<(), sqlx::Error> {
    let leds: Vec<(&str, usize, &Led)> = landmarks
        .iter()
        .flat_map(|l| {
            l.leds
                .iter()
                .enumerate()
                .map(|(j, d)| (l.id.as_str(), j, d))
        })
        .collect();
    for chunk in leds.chunks(1000) {
        let sql = format!(
            "INSERT INTO leds (map_id, landmark_id, ordinal, colour, x, y, z) {}",
            super::sql::values(chunk.len(), 7)
        );
        let mut q = sqlx::query(sqlx::AssertSqlSafe(sql));
        for (lid, j, d) in chunk {
            q = q
                .bind(map_id)
                .bind(*lid)
                .bind(i64::try_from(*j).unwrap_or(0))
                .bind(&d.colour)
                .bind(d.x)
                .bind(d.y)
                .bind(d.z);
        }
        q.execute(&mut *tx).await?;
    }
    Ok(())
}
