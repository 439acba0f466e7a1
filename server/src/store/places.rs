//! Places (rooms), their adjacency and training samples, and vocabularies of visual words.

use std::collections::BTreeMap;

use sqlx::Row;

use super::{Store, StoreError, is_unique_violation};

/// A place as stored.
#[derive(Debug, Clone, PartialEq)]
pub struct PlaceRecord {
    /// Map the place belongs to.
    pub map_id: String,
    /// Place id (`robot-lab`).
    pub id: String,
    /// Human-readable name.
    pub name: String,
    /// Ids of the map's landmarks inside the place.
    pub landmarks: Vec<String>,
    /// Region of the map the place covers, a polygon of (x, y) in metres; `None` when not drawn.
    pub region: Option<Vec<[f64; 2]>>,
    /// Creation time, UNIX-epoch ns.
    pub created_ns: i64,
    /// Last change, UNIX-epoch ns.
    pub updated_ns: i64,
}

/// One training sample: the visual-word counts of one observation at a place.
#[derive(Debug, Clone, PartialEq)]
pub struct SampleRecord {
    /// Place it was recorded at.
    pub place_id: String,
    /// Vocabulary the words belong to.
    pub vocabulary_id: String,
    /// Word → count.
    pub counts: BTreeMap<u32, u32>,
}

fn decode_place(r: &sqlx::any::AnyRow) -> Result<PlaceRecord, sqlx::Error> {
    let json = |col: &str| -> Result<Option<String>, sqlx::Error> { r.try_get(col) };
    let bad = |e: serde_json::Error| sqlx::Error::Decode(Box::new(e));
    let landmarks: String = r.try_get("landmarks")?;
    Ok(PlaceRecord {
        map_id: r.try_get("map_id")?,
        id: r.try_get("id")?,
        name: r.try_get("name")?,
        landmarks: serde_json::from_str(&landmarks).map_err(bad)?,
        region: json("region")?
            .map(|s| serde_json::from_str(&s))
            .transpose()
            .map_err(bad)?,
        created_ns: r.try_get("created_ns")?,
        updated_ns: r.try_get("updated_ns")?,
    })
}

impl Store {
    /// The places of `map_id`, ordered by id.
    pub async fn list_places(&self, map_id: &str) -> Result<Vec<PlaceRecord>, sqlx::Error> {
        let rows = sqlx::query(
            "SELECT map_id, id, name, landmarks, region, created_ns, updated_ns \
             FROM places WHERE map_id = $1 ORDER BY id",
        )
        .bind(map_id)
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(decode_place).collect()
    }

    /// One place, `None` when unknown.
    pub async fn get_place(
        &self,
        map_id: &str,
        id: &str,
    ) -> Result<Option<PlaceRecord>, sqlx::Error> {
        let row = sqlx::query(
            "SELECT map_id, id, name, landmarks, region, created_ns, updated_ns \
             FROM places WHERE map_id = $1 AND id = $2",
        )
        .bind(map_id)
        .bind(id)
        .fetch_optional(&self.pool)
        .await?;
        row.as_ref().map(decode_place).transpose()
    }

    /// Stores a new place (`Exists` if the id is taken, `NotFound` if the map is unknown) or, with
    /// `replace`, overwrites an existing one (`NotFound` if it does not exist).
    pub async fn put_place(&self, p: &PlaceRecord, replace: bool) -> Result<(), StoreError> {
        let landmarks = serde_json::to_string(&p.landmarks).expect("strings serialize");
        let region = p
            .region
            .as_ref()
            .map(|r| serde_json::to_string(r).expect("numbers serialize"));
        let res = if replace {
            sqlx::query(
                "UPDATE places SET name = $1, landmarks = $2, region = $3, updated_ns = $4 \
                 WHERE map_id = $5 AND id = $6",
            )
            .bind(&p.name)
            .bind(&landmarks)
            .bind(&region)
            .bind(p.updated_ns)
            .bind(&p.map_id)
            .bind(&p.id)
            .execute(&self.writer)
            .await
            .map(|done| done.rows_affected())
        } else {
            let mut conn = self.writer.acquire().await?;
            insert_place(&mut conn, p).await
        };
        match res {
            Err(e) if is_unique_violation(&e) => Err(StoreError::Exists),
            Err(e) => Err(e.into()),
            Ok(0) => Err(StoreError::NotFound),
            Ok(_) => Ok(()),
        }
    }

    /// Deletes a place with its samples and edges; `NotFound` if unknown.
    pub async fn delete_place(&self, map_id: &str, id: &str) -> Result<(), StoreError> {
        let done = sqlx::query("DELETE FROM places WHERE map_id = $1 AND id = $2")
            .bind(map_id)
            .bind(id)
            .execute(&self.writer)
            .await?;
        if done.rows_affected() == 0 {
            return Err(StoreError::NotFound);
        }
        Ok(())
    }

    /// Replaces the adjacency edges of `map_id` (each pair once, either order).
    pub async fn set_adjacency(
        &self,
        map_id: &str,
        edges: &[(String, String)],
    ) -> Result<(), StoreError> {
        let mut tx = self.writer.begin().await?;
        replace_edges(&mut tx, map_id, edges).await?;
        tx.commit().await?;
        Ok(())
    }

    /// Replaces the place model of `map_id` in one transaction: every place (with its samples and
    /// edges) goes, then `places`, `edges` and `samples` (place, vocabulary, counts) are stored;
    /// nothing changes when any of it fails. `NotFound` if the map is unknown, `InUse` for an edge
    /// or sample naming an unknown place or vocabulary.
    pub async fn import_place_model(
        &self,
        map_id: &str,
        places: &[PlaceRecord],
        edges: &[(String, String)],
        samples: &[(&str, &str, &BTreeMap<u32, u32>)],
        now_ns: i64,
    ) -> Result<(), StoreError> {
        let mut tx = self.writer.begin().await?;
        sqlx::query("DELETE FROM places WHERE map_id = $1")
            .bind(map_id)
            .execute(&mut *tx)
            .await?;
        for p in places {
            match insert_place(&mut tx, p).await {
                Err(e) if is_unique_violation(&e) => {
                    return Err(StoreError::InUse(format!("place `{}` twice", p.id)));
                }
                Err(e) => return Err(e.into()),
                Ok(0) => return Err(StoreError::NotFound),
                Ok(_) => {}
            }
        }
        replace_edges(&mut tx, map_id, edges).await?;
        for &(place, vocabulary, counts) in samples {
            insert_sample(&mut tx, (map_id, place, vocabulary), counts, now_ns)
                .await
                .map_err(|e| match e {
                    StoreError::NotFound => StoreError::InUse(format!(
                        "sample of `{place}` in `{vocabulary}`: unknown place or vocabulary"
                    )),
                    e => e,
                })?;
        }
        tx.commit().await?;
        Ok(())
    }

    /// The adjacency edges of `map_id`, each with a < b.
    pub async fn adjacency(&self, map_id: &str) -> Result<Vec<(String, String)>, sqlx::Error> {
        let rows = sqlx::query("SELECT a, b FROM place_adjacency WHERE map_id = $1 ORDER BY a, b")
            .bind(map_id)
            .fetch_all(&self.pool)
            .await?;
        rows.iter()
            .map(|r| Ok((r.try_get("a")?, r.try_get("b")?)))
            .collect()
    }

    /// Adds training samples to a place; returns how many it has in that vocabulary now.
    pub async fn add_samples(
        &self,
        map_id: &str,
        place_id: &str,
        vocabulary_id: &str,
        samples: &[BTreeMap<u32, u32>],
        now_ns: i64,
    ) -> Result<u64, StoreError> {
        let mut tx = self.writer.begin().await?;
        for counts in samples {
            insert_sample(&mut tx, (map_id, place_id, vocabulary_id), counts, now_ns).await?;
        }
        let n: i64 = sqlx::query_scalar(
            "SELECT COUNT(*) FROM place_samples WHERE map_id = $1 AND place_id = $2 AND vocabulary_id = $3",
        )
        .bind(map_id)
        .bind(place_id)
        .bind(vocabulary_id)
        .fetch_one(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(u64::try_from(n).unwrap_or(0))
    }

    /// Every training sample of the places of `map_id` in `vocabulary_id`, by place then age.
    pub async fn samples(
        &self,
        map_id: &str,
        vocabulary_id: &str,
    ) -> Result<Vec<SampleRecord>, sqlx::Error> {
        let rows = sqlx::query(
            "SELECT place_id, vocabulary_id, counts FROM place_samples \
             WHERE map_id = $1 AND vocabulary_id = $2 ORDER BY place_id, id",
        )
        .bind(map_id)
        .bind(vocabulary_id)
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                let counts: String = r.try_get("counts")?;
                Ok(SampleRecord {
                    place_id: r.try_get("place_id")?,
                    vocabulary_id: r.try_get("vocabulary_id")?,
                    counts: serde_json::from_str(&counts)
                        .map_err(|e| sqlx::Error::Decode(Box::new(e)))?,
                })
            })
            .collect()
    }

    /// Deletes every sample of a place (before re-recording it); returns how many.
    pub async fn clear_samples(&self, map_id: &str, place_id: &str) -> Result<u64, sqlx::Error> {
        let done = sqlx::query("DELETE FROM place_samples WHERE map_id = $1 AND place_id = $2")
            .bind(map_id)
            .bind(place_id)
            .execute(&self.writer)
            .await?;
        Ok(done.rows_affected())
    }

    /// Stores a vocabulary document (JSON); `Exists` if the id is taken.
    pub async fn insert_vocabulary(
        &self,
        id: &str,
        document: &str,
        now_ns: i64,
    ) -> Result<(), StoreError> {
        let res =
            sqlx::query("INSERT INTO vocabularies (id, document, created_ns) VALUES ($1, $2, $3)")
                .bind(id)
                .bind(document)
                .bind(now_ns)
                .execute(&self.writer)
                .await;
        match res {
            Err(e) if is_unique_violation(&e) => Err(StoreError::Exists),
            Err(e) => Err(e.into()),
            Ok(_) => Ok(()),
        }
    }

    /// A vocabulary document, `None` when unknown.
    pub async fn vocabulary(&self, id: &str) -> Result<Option<String>, sqlx::Error> {
        sqlx::query_scalar("SELECT document FROM vocabularies WHERE id = $1")
            .bind(id)
            .fetch_optional(&self.pool)
            .await
    }

    /// Ids and creation times of every vocabulary.
    pub async fn list_vocabularies(&self) -> Result<Vec<(String, i64)>, sqlx::Error> {
        let rows = sqlx::query("SELECT id, created_ns FROM vocabularies ORDER BY id")
            .fetch_all(&self.pool)
            .await?;
        rows.iter()
            .map(|r| Ok((r.try_get("id")?, r.try_get("created_ns")?)))
            .collect()
    }

    /// Deletes a vocabulary and the samples recorded in it; `NotFound` if unknown.
    pub async fn delete_vocabulary(&self, id: &str) -> Result<(), StoreError> {
        let done = sqlx::query("DELETE FROM vocabularies WHERE id = $1")
            .bind(id)
            .execute(&self.writer)
            .await?;
        if done.rows_affected() == 0 {
            return Err(StoreError::NotFound);
        }
        Ok(())
    }

    /// A fingerprint of each map's places and training samples, and of the vocabularies
    /// (`""`): counts and latest change times, which change with every edit (what a server
    /// compares its place models with).
    pub async fn place_fingerprints(&self) -> Result<Vec<(String, [i64; 4])>, sqlx::Error> {
        let rows = sqlx::query(
            "SELECT m.id AS map_id, \
             (SELECT COUNT(*) FROM places p WHERE p.map_id = m.id) AS places, \
             (SELECT COALESCE(MAX(p.updated_ns), 0) FROM places p WHERE p.map_id = m.id) AS edited, \
             (SELECT COUNT(*) FROM place_samples s WHERE s.map_id = m.id) AS samples, \
             (SELECT COALESCE(MAX(s.id), 0) FROM place_samples s WHERE s.map_id = m.id) AS sampled \
             FROM maps m UNION ALL SELECT '', COUNT(*), COALESCE(MAX(created_ns), 0), 0, 0 \
             FROM vocabularies ORDER BY 1",
        )
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                let n = |c: &str| r.try_get::<i64, _>(c);
                Ok((
                    r.try_get("map_id")?,
                    [n("places")?, n("edited")?, n("samples")?, n("sampled")?],
                ))
            })
            .collect()
    }
}

/// Inserts `p` on `conn` unless its map is unknown; the rows inserted (0 or 1).
async fn insert_place(conn: &mut sqlx::AnyConnection, p: &PlaceRecord) -> Result<u64, sqlx::Error> {
    let landmarks = serde_json::to_string(&p.landmarks).expect("strings serialize");
    let region = p
        .region
        .as_ref()
        .map(|r| serde_json::to_string(r).expect("numbers serialize"));
    let done = sqlx::query(
        "INSERT INTO places (map_id, id, name, landmarks, region, created_ns, updated_ns) \
         SELECT $1, $2, $3, $4, $5, $6, $7 WHERE EXISTS (SELECT 1 FROM maps WHERE id = $8)",
    )
    .bind(&p.map_id)
    .bind(&p.id)
    .bind(&p.name)
    .bind(&landmarks)
    .bind(&region)
    .bind(p.created_ns)
    .bind(p.updated_ns)
    .bind(&p.map_id)
    .execute(conn)
    .await?;
    Ok(done.rows_affected())
}

/// Replaces the adjacency edges of `map_id` on `conn` (each pair once, either order); `InUse`
/// for an edge naming an unknown place.
async fn replace_edges(
    conn: &mut sqlx::AnyConnection,
    map_id: &str,
    edges: &[(String, String)],
) -> Result<(), StoreError> {
    sqlx::query("DELETE FROM place_adjacency WHERE map_id = $1")
        .bind(map_id)
        .execute(&mut *conn)
        .await?;
    for (a, b) in edges {
        let (a, b) = if a < b { (a, b) } else { (b, a) };
        let res = sqlx::query(
            "INSERT INTO place_adjacency (map_id, a, b) VALUES ($1, $2, $3) ON CONFLICT DO NOTHING",
        )
        .bind(map_id)
        .bind(a)
        .bind(b)
        .execute(&mut *conn)
        .await;
        match res {
            Err(sqlx::Error::Database(d)) if d.is_foreign_key_violation() => {
                return Err(StoreError::InUse(format!("edge {a}–{b}: unknown place")));
            }
            Err(e) => return Err(e.into()),
            Ok(_) => {}
        }
    }
    Ok(())
}

/// Inserts one training sample of `(map, place, vocabulary)` on `conn`; `NotFound` when the
/// place or the vocabulary is unknown.
async fn insert_sample(
    conn: &mut sqlx::AnyConnection,
    (map_id, place_id, vocabulary_id): (&str, &str, &str),
    counts: &BTreeMap<u32, u32>,
    now_ns: i64,
) -> Result<(), StoreError> {
    let res = sqlx::query(
        "INSERT INTO place_samples (map_id, place_id, vocabulary_id, counts, created_ns) \
         VALUES ($1, $2, $3, $4, $5)",
    )
    .bind(map_id)
    .bind(place_id)
    .bind(vocabulary_id)
    .bind(serde_json::to_string(counts).expect("numbers serialize"))
    .bind(now_ns)
    .execute(conn)
    .await;
    match res {
        Err(sqlx::Error::Database(d)) if d.is_foreign_key_violation() => Err(StoreError::NotFound),
        Err(e) => Err(e.into()),
        Ok(_) => Ok(()),
    }
}
