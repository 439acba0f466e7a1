//! Place models built from the stored samples, cached per (map, vocabulary) and rebuilt after any
//! change of the map's places, adjacency or samples (retraining needs no restart); and the routes
//! that use them: model statistics, recognition of posted word counts, export and import.

use std::collections::{BTreeMap, HashMap};
use std::sync::{Arc, Mutex};

use axum::Json;
use axum::Router;
use axum::extract::{Path, Query, State};
use axum::routing::{get, post};
use serde::{Deserialize, Serialize};

use super::places::{PlaceBody, check_counts};
use super::{ApiJson, AppState};
use crate::error::ApiError;
use crate::places::{
    Adjacency, CalibrationParams, PlaceModel, PlaceScore, Sample, Scoring, Threshold, Vocabulary,
};
use crate::store::{PlaceRecord, Store};

/// One built model with what recognition needs beside it.
pub struct BuiltModel {
    /// The vocabulary the samples are in.
    pub vocabulary: Vocabulary,
    /// TF-IDF model of the map's places.
    pub model: PlaceModel,
    /// Calibrated rejection threshold per scoring (`None` when no training sample is recognised).
    pub thresholds: BTreeMap<&'static str, Option<f64>>,
    /// The map's adjacency edges.
    pub adjacency: Arc<Adjacency>,
    /// Place names by id.
    pub names: Arc<BTreeMap<String, String>>,
    /// Each place's landmark ids.
    pub landmarks: Arc<BTreeMap<String, Vec<String>>>,
    /// Training samples the model was built from.
    pub samples: usize,
    /// Distinguishes this build from every other one (robots restart their place memory).
    pub generation: u64,
}

/// Builds so far, for [`BuiltModel::generation`].
static BUILDS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// A cache entry: a model, or why there is none (remembered too, so a robot sending words to a map
/// without trained places costs no database read per observation).
#[derive(Clone)]
enum Cached {
    Built(Arc<BuiltModel>),
    /// The vocabulary does not exist.
    NoVocabulary(String),
    /// The map has no samples in the vocabulary.
    NoSamples(String),
}

impl Cached {
    fn into_result(self) -> Result<Arc<BuiltModel>, ApiError> {
        match self {
            Cached::Built(b) => Ok(b),
            Cached::NoVocabulary(m) => Err(ApiError::field("vocabulary_id", m)),
            Cached::NoSamples(m) => Err(ApiError::Conflict(m)),
        }
    }
}

/// The cache; cheap to share.
#[derive(Default)]
pub struct PlaceModels {
    built: Mutex<HashMap<(String, String), Cached>>,
}

const SCORINGS: [(Scoring, &str); 3] = [
    (Scoring::Leaf, "leaf"),
    (Scoring::Hierarchical, "hierarchical"),
    (Scoring::L1, "l1"),
];

impl PlaceModels {
    /// Drops the models of `map_id` (its places, edges or samples changed).
    pub fn invalidate(&self, map_id: &str) {
        self.lock().retain(|(m, _), _| m != map_id);
    }

    /// Drops every model (a vocabulary was added or deleted).
    pub fn invalidate_all(&self) {
        self.lock().clear();
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<(String, String), Cached>> {
        self.built.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The model of `map_id` in `vocabulary_id`, built from the store when not cached.
    pub async fn get(
        &self,
        store: &Store,
        map_id: &str,
        vocabulary_id: &str,
    ) -> Result<Arc<BuiltModel>, ApiError> {
        let key = (map_id.to_string(), vocabulary_id.to_string());
        if let Some(c) = self.lock().get(&key) {
            return c.clone().into_result();
        }
        let Some(doc) = store.vocabulary(vocabulary_id).await? else {
            let missing =
                Cached::NoVocabulary(format!("vocabulary `{vocabulary_id}` does not exist"));
            self.lock().insert(key, missing.clone());
            return missing.into_result();
        };
        let vocabulary: Vocabulary = serde_json::from_str(&doc)
            .map_err(|e| ApiError::Internal(anyhow::anyhow!("stored vocabulary: {e}")))?;
        let samples: Vec<Sample> = store
            .samples(map_id, vocabulary_id)
            .await?
            .into_iter()
            .map(|s| (s.place_id, s.counts))
            .collect();
        if samples.is_empty() {
            let missing = Cached::NoSamples(format!(
                "map `{map_id}` has no training samples in vocabulary `{vocabulary_id}`: record some first"
            ));
            self.lock().insert(key, missing.clone());
            return missing.into_result();
        }
        let edges = store.adjacency(map_id).await?;
        let places = store.list_places(map_id).await?;
        let landmarks = places
            .iter()
            .map(|p| (p.id.clone(), p.landmarks.clone()))
            .collect();
        let names = places.into_iter().map(|p| (p.id, p.name)).collect();
        let built = tokio::task::spawn_blocking(move || {
            build(vocabulary, &samples, &edges, (names, landmarks))
        })
        .await
        .map_err(|e| ApiError::Internal(anyhow::anyhow!("{e}")))??;
        tracing::info!(map = %map_id, vocabulary = %vocabulary_id, places = built.model.places().len(), samples = built.samples, "place model built");
        let built = Arc::new(built);
        self.lock().insert(key, Cached::Built(built.clone()));
        Ok(built)
    }
}

fn build(
    vocabulary: Vocabulary,
    samples: &[Sample],
    edges: &[(String, String)],
    (names, landmarks): (BTreeMap<String, String>, BTreeMap<String, Vec<String>>),
) -> Result<BuiltModel, ApiError> {
    let model = PlaceModel::build_from_vocabulary(&vocabulary, samples)
        .map_err(|e| ApiError::Internal(anyhow::anyhow!("stored samples: {e}")))?;
    let thresholds = SCORINGS
        .iter()
        .map(|(scoring, name)| {
            let params = CalibrationParams {
                scoring: *scoring,
                ..CalibrationParams::default()
            };
            (
                *name,
                Threshold::calibrate(&model, samples, &params)
                    .ok()
                    .map(|t| t.value),
            )
        })
        .collect();
    Ok(BuiltModel {
        vocabulary,
        thresholds,
        adjacency: Arc::new(Adjacency::new(
            edges.iter().map(|(a, b)| (a.as_str(), b.as_str())),
        )),
        names: Arc::new(names),
        landmarks: Arc::new(landmarks),
        samples: samples.len(),
        generation: BUILDS.fetch_add(1, std::sync::atomic::Ordering::Relaxed),
        model,
    })
}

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
