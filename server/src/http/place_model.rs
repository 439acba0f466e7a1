//! The routes of the place models (built and cached by `places::PlaceModels`): model statistics,
//! recognition of posted word counts, export and import.

use std::collections::BTreeMap;

use asterism_localize::places::{PlaceScore, Scoring};
use axum::Json;
use axum::extract::{Path, Query, State};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::places::{PlaceBody, check_counts};
use super::{ApiJson, AppState};
use crate::error::{ApiError, ErrorBody};
use crate::places::{ModelError, SCORINGS};
use crate::store::PlaceRecord;

pub(super) fn routes() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(stats))
        .routes(routes!(recognize))
        .routes(routes!(export))
        .routes(routes!(import))
}

/// `?vocabulary=ID`.
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
struct VocabQuery {
    /// The vocabulary whose words the model is built on.
    vocabulary: String,
}

/// A place model's statistics and its calibrated rejection thresholds.
#[derive(Serialize, ToSchema)]
struct ModelView {
    /// Map id.
    map_id: String,
    /// Vocabulary id.
    vocabulary_id: String,
    /// The model's statistics.
    stats: asterism_localize::places::ModelStats,
    /// Rejection threshold per scoring (`leaf`, `hierarchical`, `l1`); null when not calibrated.
    thresholds: BTreeMap<String, Option<f64>>,
}

/// What an import replaced the places with.
#[derive(Serialize, ToSchema)]
struct Imported {
    /// Places stored.
    places: usize,
    /// Adjacency edges stored.
    edges: usize,
    /// Samples stored.
    samples: usize,
}

/// A map's place model over one vocabulary: statistics and thresholds.
#[utoipa::path(get, path = "/maps/{map}/places/model", tag = "places", operation_id = "place_model",
    params(("map" = String, Path, description = "Map id"), VocabQuery),
    responses(
        (status = 200, description = "The model", body = ModelView),
        (status = 409, description = "The map's places have no samples with this vocabulary",
            body = ErrorBody),
    ))]
async fn stats(
    State(state): State<AppState>,
    Path(map_id): Path<String>,
    Query(q): Query<VocabQuery>,
) -> Result<Json<ModelView>, ApiError> {
    let b = state
        .places
        .get(&state.store, &map_id, &q.vocabulary)
        .await?;
    Ok(Json(ModelView {
        map_id,
        vocabulary_id: q.vocabulary,
        stats: b.model.stats(),
        thresholds: b
            .thresholds
            .iter()
            .map(|(k, v)| ((*k).to_owned(), *v))
            .collect(),
    }))
}

/// `POST /maps/{map}/places/recognize`.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
struct RecognizeBody {
    /// The vocabulary the words belong to.
    vocabulary_id: String,
    /// Word → count of the observation(s) to recognize (keys are leaf word ids).
    #[schema(value_type = BTreeMap<String, u32>)]
    counts: BTreeMap<u32, u32>,
    /// `leaf` (default), `hierarchical` or `l1`.
    #[serde(default)]
    scoring: Scoring,
    /// Overrides the calibrated rejection threshold.
    #[serde(default)]
    threshold: Option<f64>,
}

/// What recognition answers.
#[derive(Debug, Serialize, ToSchema)]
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

/// Recognizes the place of posted word counts.
#[utoipa::path(post, path = "/maps/{map}/places/recognize", tag = "places", operation_id = "recognize_place",
    params(("map" = String, Path, description = "Map id")),
    request_body = RecognizeBody,
    responses(
        (status = 200, description = "The decision and every place's score", body = Recognition),
        (status = 409, description = "The map's places have no samples with this vocabulary",
            body = ErrorBody),
    ))]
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
#[derive(Debug, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
struct PlacesExport {
    /// The places.
    places: Vec<PlaceBody>,
    /// Undirected edges between place ids.
    #[serde(default)]
    adjacency: Vec<[String; 2]>,
    /// Every sample, with its place and vocabulary.
    #[serde(default)]
    samples: Vec<ExportedSample>,
}

/// One sample of an export.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
struct ExportedSample {
    /// Place id.
    place_id: String,
    /// Vocabulary id.
    vocabulary_id: String,
    /// Word → count (keys are leaf word ids).
    #[schema(value_type = BTreeMap<String, u32>)]
    counts: BTreeMap<u32, u32>,
}

/// Exports a map's places, adjacency and samples (for backup, or another server).
#[utoipa::path(get, path = "/maps/{map}/places/export", tag = "places", operation_id = "export_places",
    params(("map" = String, Path, description = "Map id")),
    responses((status = 200, description = "The export", body = PlacesExport)))]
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
/// whole export is checked before anything is replaced, and stored in one transaction: the map
/// keeps its old model unless all of the new one is stored.
#[utoipa::path(post, path = "/maps/{map}/places/import", tag = "places", operation_id = "import_places",
    params(("map" = String, Path, description = "Map id")),
    request_body = PlacesExport,
    responses((status = 200, description = "What was stored", body = Imported)))]
async fn import(
    State(state): State<AppState>,
    Path(map_id): Path<String>,
    ApiJson(body): ApiJson<PlacesExport>,
) -> Result<Json<Imported>, ApiError> {
    // The map first: an import into no map (even an empty one) is refused, not "imported".
    asterism_model::map::check_id("map", &map_id).map_err(|e| ApiError::Validation(vec![e]))?;
    if state.store.get_map(&map_id).await?.is_none() {
        return Err(ApiError::not_found("map", &map_id));
    }
    let edges = check_import(&state, &map_id, &body).await?;
    let now = crate::store::now_ns();
    let places: Vec<PlaceRecord> = body
        .places
        .iter()
        .map(|p| PlaceRecord {
            map_id: map_id.clone(),
            id: p.id.clone(),
            name: p.name.clone(),
            landmarks: p.landmarks.clone(),
            region: p.region.clone(),
            created_ns: now,
            updated_ns: now,
        })
        .collect();
    let samples: Vec<_> = body
        .samples
        .iter()
        .map(|s| (s.place_id.as_str(), s.vocabulary_id.as_str(), &s.counts))
        .collect();
    // One transaction: the map keeps its old model unless all of the new one is stored.
    state
        .store
        .import_place_model(&map_id, &places, &edges, &samples, now)
        .await
        .map_err(|e| match e {
            crate::store::StoreError::NotFound => ApiError::not_found("map", &map_id),
            e => super::maps::store_error(e),
        })?;
    state.places.invalidate(&map_id);
    tracing::info!(map = %map_id, places = body.places.len(), samples = body.samples.len(), "places imported");
    Ok(Json(Imported {
        places: body.places.len(),
        edges: edges.len(),
        samples: body.samples.len(),
    }))
}

/// Checks an import against the map, its vocabularies and itself before anything is stored; the
/// adjacency edges to store.
async fn check_import(
    state: &AppState,
    map_id: &str,
    body: &PlacesExport,
) -> Result<Vec<(String, String)>, ApiError> {
    for (i, s) in body.samples.iter().enumerate() {
        if !body.places.iter().any(|p| p.id == s.place_id) {
            return Err(ApiError::field(
                format!("samples[{i}].place_id"),
                format!("`{}` is not in `places`", s.place_id),
            ));
        }
        let v = super::vocabularies::load(
            state,
            &s.vocabulary_id,
            &format!("samples[{i}].vocabulary_id"),
        )
        .await?;
        check_counts(&format!("samples[{i}].counts"), &s.counts, &v)?;
    }
    for (i, p) in body.places.iter().enumerate() {
        if body.places[..i].iter().any(|q| q.id == p.id) {
            return Err(ApiError::field(
                format!("places[{i}].id"),
                format!("`{}` is in `places` twice", p.id),
            ));
        }
        super::places::check_place_at(state, map_id, p, &format!("places[{i}]")).await?;
    }
    let ids: Vec<&str> = body.places.iter().map(|p| p.id.as_str()).collect();
    super::places::check_edges(map_id, &ids, &body.adjacency, "adjacency")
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
