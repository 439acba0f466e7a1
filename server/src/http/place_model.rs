//! The routes of the place models (built and cached by `places::PlaceModels`): model statistics,
//! recognition of posted word counts, export and import.

use std::collections::BTreeMap;

use axum::Json;
use axum::Router;
use axum::extract::{Path, Query, State};
use axum::routing::{get, post};
use serde::{Deserialize, Serialize};

use super::places::{PlaceBody, check_counts};
use super::{ApiJson, AppState};
use crate::error::ApiError;
use crate::places::{ModelError, PlaceScore, SCORINGS, Scoring};
use crate::store::PlaceRecord;

pub(super) fn routes() -> Router<AppState> {
    Router::new()
        .route("/maps/{map}/places/model", get(stats))
        .route("/maps/{map}/places/recognize", post(recognize))
        .route("/maps/{map}/places/export", get(export))
        .route("/maps/{map}/places/import", post(import))
}

/// `?vocabulary=ID`.
#[derive(Debug, Deserialize)]
struct VocabQuery {
    vocabulary: String,
}

async fn stats(
    State(state): State<AppState>,
    Path(map_id): Path<String>,
    Query(q): Query<VocabQuery>,
) -> Result<Json<serde_json::Value>, ApiError> {
    let b = state
        .places
        .get(&state.store, &map_id, &q.vocabulary)
        .await?;
    Ok(Json(serde_json::json!({
        "map_id": map_id,
        "vocabulary_id": q.vocabulary,
        "stats": b.model.stats(),
        "thresholds": b.thresholds,
    })))
}

/// `POST /maps/{map}/places/recognize`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RecognizeBody {
    vocabulary_id: String,
    /// Word → count of the observation(s) to recognize.
    counts: BTreeMap<u32, u32>,
    /// `leaf` (default), `hierarchical` or `l1`.
    #[serde(default)]
    scoring: Scoring,
    /// Overrides the calibrated rejection threshold.
    #[serde(default)]
    threshold: Option<f64>,
}

/// What recognition answers.
#[derive(Debug, Serialize)]
pub struct Recognition {
    /// Best place id, `None` when unknown.
    pub place: Option<String>,
    /// Its name.
    pub name: Option<String>,
    /// The best score (whether or not believed).
    pub score: Option<f64>,
    /// Second best and its score.
    pub runner_up: Option<PlaceScore>,
    /// True when the best score is below the threshold.
    pub unknown: bool,
    /// The threshold applied.
    pub threshold: Option<f64>,
    /// Every place's score, best first.
    pub scores: Vec<PlaceScore>,
}

async fn recognize(
    State(state): State<AppState>,
    Path(map_id): Path<String>,
    ApiJson(body): ApiJson<RecognizeBody>,
) -> Result<Json<Recognition>, ApiError> {
    if let Some(t) = body.threshold
        && !(t.is_finite() && t >= 0.0)
    {
        return Err(ApiError::field(
            "threshold",
            "must be a non-negative number",
        ));
    }
    let b = state
        .places
        .get(&state.store, &map_id, &body.vocabulary_id)
        .await?;
    check_counts("counts", &body.counts, &b.vocabulary)?;
    let scores = b.model.score(&body.counts, body.scoring);
    let name = SCORINGS
        .iter()
        .find(|(s, _)| *s == body.scoring)
        .map_or("leaf", |(_, n)| *n);
    let threshold = body.threshold.or(b.thresholds.get(name).copied().flatten());
    let best = scores.first().filter(|s| s.score > 0.0);
    let unknown = best.is_none_or(|s| threshold.is_some_and(|t| s.score < t));
    let place = best.filter(|_| !unknown).map(|s| s.place.clone());
    let name = match &place {
        Some(p) => state.store.get_place(&map_id, p).await?.map(|r| r.name),
        None => None,
    };
    Ok(Json(Recognition {
        place,
        name,
        score: best.map(|s| s.score),
        runner_up: scores.get(1).cloned(),
        unknown,
        threshold,
        scores,
    }))
}

/// Everything about a map's places, for backup and moving between servers.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct PlacesExport {
    places: Vec<PlaceBody>,
    #[serde(default)]
    adjacency: Vec<[String; 2]>,
    #[serde(default)]
    samples: Vec<ExportedSample>,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ExportedSample {
    place_id: String,
    vocabulary_id: String,
    counts: BTreeMap<u32, u32>,
}

async fn export(
    State(state): State<AppState>,
    Path(map_id): Path<String>,
) -> Result<Json<PlacesExport>, ApiError> {
    if state.store.get_map(&map_id).await?.is_none() {
        return Err(ApiError::not_found("map", &map_id));
    }
    let places = state.store.list_places(&map_id).await?;
    let mut samples = Vec::new();
    for (v, _) in state.store.list_vocabularies().await? {
        for s in state.store.samples(&map_id, &v).await? {
            samples.push(ExportedSample {
                place_id: s.place_id,
                vocabulary_id: s.vocabulary_id,
                counts: s.counts,
            });
        }
    }
    Ok(Json(PlacesExport {
        places: places.into_iter().map(PlaceBody::of).collect(),
        adjacency: state
            .store
            .adjacency(&map_id)
            .await?
            .into_iter()
            .map(|(a, b)| [a, b])
            .collect(),
        samples,
    }))
}

/// Replaces the map's places, edges and samples with an export (vocabularies must exist). The
/// whole export is checked before anything is replaced.
async fn import(
    State(state): State<AppState>,
    Path(map_id): Path<String>,
    ApiJson(body): ApiJson<PlacesExport>,
) -> Result<Json<serde_json::Value>, ApiError> {
    for (i, s) in body.samples.iter().enumerate() {
        if !body.places.iter().any(|p| p.id == s.place_id) {
            return Err(ApiError::field(
                format!("samples[{i}].place_id"),
                format!("`{}` is not in `places`", s.place_id),
            ));
        }
        let v = super::vocabularies::load(
            &state,
            &s.vocabulary_id,
            &format!("samples[{i}].vocabulary_id"),
        )
        .await?;
        check_counts(&format!("samples[{i}].counts"), &s.counts, &v)?;
    }
    for (i, p) in body.places.iter().enumerate() {
        super::places::check_place_at(&state, &map_id, p, &format!("places[{i}]")).await?;
    }
    let ids: Vec<&str> = body.places.iter().map(|p| p.id.as_str()).collect();
    let edges = super::places::check_edges(&map_id, &ids, &body.adjacency, "adjacency")?;
    for p in state.store.list_places(&map_id).await? {
        state
            .store
            .delete_place(&map_id, &p.id)
            .await
            .map_err(super::maps::store_error)?;
    }
    let now = crate::store::now_ns();
    for p in &body.places {
        let record = PlaceRecord {
            map_id: map_id.clone(),
            id: p.id.clone(),
            name: p.name.clone(),
            landmarks: p.landmarks.clone(),
            region: p.region.clone(),
            created_ns: now,
            updated_ns: now,
        };
        state
            .store
            .put_place(&record, false)
            .await
            .map_err(super::maps::store_error)?;
    }
    state
        .store
        .set_adjacency(&map_id, &edges)
        .await
        .map_err(super::maps::store_error)?;
    for s in &body.samples {
        state
            .store
            .add_samples(
                &map_id,
                &s.place_id,
                &s.vocabulary_id,
                std::slice::from_ref(&s.counts),
                now,
            )
            .await
            .map_err(super::maps::store_error)?;
    }
    state.places.invalidate(&map_id);
    tracing::info!(map = %map_id, places = body.places.len(), samples = body.samples.len(), "places imported");
    Ok(Json(
        serde_json::json!({ "places": body.places.len(), "edges": edges.len(), "samples": body.samples.len() }),
    ))
}

impl From<ModelError> for ApiError {
    fn from(e: ModelError) -> Self {
        match e {
            ModelError::NoVocabulary(_) => ApiError::field("vocabulary_id", e.to_string()),
            ModelError::NoSamples { .. } => ApiError::Conflict(e.to_string()),
            ModelError::Store(db) => db.into(),
            ModelError::Corrupt(_) => ApiError::Internal(anyhow::anyhow!(e)),
        }
    }
}
