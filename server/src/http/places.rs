//! Place routes: the rooms of a map (CRUD, adjacency, training samples, model statistics, export and
//! import, recognition of posted word counts) and the vocabularies of visual words (training from
//! uploaded descriptors, download by the edge).

use std::collections::BTreeMap;

use axum::Json;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::{ApiJson, AppState};
use crate::error::{ApiError, ErrorBody};
use crate::store::{PlaceRecord, StoreError};
use asterism_model::map;

/// Most places per map.
pub const MAX_PLACES: usize = 10_000;
/// Most samples in one upload.
pub const MAX_SAMPLES_PER_UPLOAD: usize = 10_000;
/// Most distinct words in one sample.
pub const MAX_WORDS_PER_SAMPLE: usize = 100_000;
/// Largest count of one word.
pub const MAX_COUNT: u32 = 1_000_000;
/// Most vertices of a place's region.
pub const MAX_REGION_VERTICES: usize = 1_000;

pub(super) fn routes() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(list, create))
        .routes(routes!(set_adjacency, adjacency))
        .routes(routes!(show, replace, remove))
        .routes(routes!(add_samples, clear_samples))
}

/// The places of a map.
#[derive(Serialize, ToSchema)]
struct PlaceList {
    /// Map id.
    map_id: String,
    /// Its places.
    places: Vec<PlaceBody>,
}

/// Samples recorded at a place.
#[derive(Serialize, ToSchema)]
struct SamplesAdded {
    /// Place id.
    place_id: String,
    /// Samples in this upload.
    added: usize,
    /// Samples the place now has.
    samples: u64,
}

/// Samples removed from a place.
#[derive(Serialize, ToSchema)]
struct SamplesCleared {
    /// Place id.
    place_id: String,
    /// Samples removed.
    removed: u64,
}

/// A place as the API shows and takes it.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PlaceBody {
    /// Place id (`robot-lab`): letters, digits, `-`, `_`, `.`, at most 64.
    pub id: String,
    /// Human-readable name.
    pub name: String,
    /// Ids of the map's landmarks inside the place.
    #[serde(default)]
    pub landmarks: Vec<String>,
    /// Map region: a polygon of at least 3 (x, y) vertices in metres, or absent.
    #[serde(default)]
    pub region: Option<Vec<[f64; 2]>>,
}

impl PlaceBody {
    fn record(self, map_id: &str, now_ns: i64) -> PlaceRecord {
        PlaceRecord {
            map_id: map_id.into(),
            id: self.id,
            name: self.name,
            landmarks: self.landmarks,
            region: self.region,
            created_ns: now_ns,
            updated_ns: now_ns,
        }
    }

    pub(super) fn of(r: PlaceRecord) -> Self {
        Self {
            id: r.id,
            name: r.name,
            landmarks: r.landmarks,
            region: r.region,
        }
    }
}

/// Checks a place against its map: id and name rules, landmarks that exist, a sane region.
async fn check_place(state: &AppState, map_id: &str, p: &PlaceBody) -> Result<(), ApiError> {
    check_place_at(state, map_id, p, "").await
}

/// [`check_place`] with the fields named under `prefix` (`places[2]`).
pub(super) async fn check_place_at(
    state: &AppState,
    map_id: &str,
    p: &PlaceBody,
    prefix: &str,
) -> Result<(), ApiError> {
    let at = |f: &str| {
        if prefix.is_empty() {
            f.to_string()
        } else {
            format!("{prefix}.{f}")
        }
    };
    map::check_id("id", &p.id).map_err(|mut e| {
        e.field = at("id");
        ApiError::Validation(vec![e])
    })?;
    map::check_name(&at("name"), &p.name).map_err(|e| ApiError::Validation(vec![e]))?;
    let record = state
        .store
        .get_map(map_id)
        .await?
        .ok_or_else(|| ApiError::not_found("map", map_id))?;
    for (i, l) in p.landmarks.iter().enumerate() {
        if !record.doc.landmarks.iter().any(|m| &m.id == l) {
            return Err(ApiError::field(
                at(&format!("landmarks[{i}]")),
                format!("`{l}` is not a landmark of map `{map_id}`"),
            ));
        }
    }
    if let Some(r) = &p.region {
        if r.len() < 3 || r.len() > MAX_REGION_VERTICES {
            return Err(ApiError::field(
                at("region"),
                format!("needs 3 to {MAX_REGION_VERTICES} vertices"),
            ));
        }
        if let Some(i) = r.iter().position(|v| {
            !v.iter()
                .all(|c| c.is_finite() && c.abs() <= map::MAX_COORD_M)
        }) {
            return Err(ApiError::field(
                at(&format!("region[{i}]")),
                "must be finite, within ±1e5 m",
            ));
        }
    }
    Ok(())
}

/// Checks the ids of a path (`(parameter, value)`), naming the first that breaks the id rule.
fn path_ids(ids: &[(&str, &str)]) -> Result<(), ApiError> {
    for (field, id) in ids {
        map::check_id(field, id).map_err(|e| ApiError::Validation(vec![e]))?;
    }
    Ok(())
}

/// Lists a map's places.
#[utoipa::path(get, path = "/maps/{map}/places", tag = "places", operation_id = "list_places",
    params(("map" = String, Path, description = "Map id")),
    responses((status = 200, description = "The places", body = PlaceList)))]
async fn list(
    State(state): State<AppState>,
    Path(map_id): Path<String>,
) -> Result<Json<PlaceList>, ApiError> {
    path_ids(&[("map", &map_id)])?;
    let places = state
        .store
        .list_places(&map_id)
        .await?
        .into_iter()
        .map(PlaceBody::of)
        .collect();
    Ok(Json(PlaceList { map_id, places }))
}

/// One place.
#[utoipa::path(get, path = "/maps/{map}/places/{id}", tag = "places", operation_id = "get_place",
    params(("map" = String, Path, description = "Map id"), ("id" = String, Path, description = "Place id")),
    responses((status = 200, description = "The place", body = PlaceBody)))]
async fn show(
    State(state): State<AppState>,
    Path((map_id, id)): Path<(String, String)>,
) -> Result<Json<PlaceBody>, ApiError> {
    path_ids(&[("map", &map_id), ("id", &id)])?;
    let p = state
        .store
        .get_place(&map_id, &id)
        .await?
        .ok_or_else(|| ApiError::not_found("place", &id))?;
    Ok(Json(PlaceBody::of(p)))
}

/// Creates a place on a map.
#[utoipa::path(post, path = "/maps/{map}/places", tag = "places", operation_id = "create_place",
    params(("map" = String, Path, description = "Map id")),
    request_body = PlaceBody,
    responses(
        (status = 201, description = "Created", body = PlaceBody),
        (status = 409, description = "A place with this id exists, or the map is full", body = ErrorBody),
    ))]
async fn create(
    State(state): State<AppState>,
    Path(map_id): Path<String>,
    ApiJson(body): ApiJson<PlaceBody>,
) -> Result<(StatusCode, Json<PlaceBody>), ApiError> {
    check_place(&state, &map_id, &body).await?;
    if state.store.list_places(&map_id).await?.len() >= MAX_PLACES {
        return Err(ApiError::Conflict(format!(
            "map `{map_id}` has {MAX_PLACES} places, the most allowed"
        )));
    }
    let record = body.clone().record(&map_id, crate::store::now_ns());
    match state.store.put_place(&record, false).await {
        Err(StoreError::Exists) => {
            return Err(ApiError::Conflict(format!(
                "place `{}` exists; PUT /v1/maps/{map_id}/places/{} replaces it",
                body.id, body.id
            )));
        }
        Err(StoreError::NotFound) => return Err(ApiError::not_found("map", &map_id)),
        other => other.map_err(super::maps::store_error)?,
    }
    state.places.invalidate(&map_id);
    tracing::info!(map = %map_id, place = %body.id, "place created");
    Ok((StatusCode::CREATED, Json(body)))
}

/// Replaces a place.
#[utoipa::path(put, path = "/maps/{map}/places/{id}", tag = "places", operation_id = "replace_place",
    params(("map" = String, Path, description = "Map id"), ("id" = String, Path, description = "Place id; must equal the body's `id`")),
    request_body = PlaceBody,
    responses((status = 200, description = "Stored", body = PlaceBody)))]
async fn replace(
    State(state): State<AppState>,
    Path((map_id, id)): Path<(String, String)>,
    ApiJson(body): ApiJson<PlaceBody>,
) -> Result<Json<PlaceBody>, ApiError> {
    if body.id != id {
        return Err(ApiError::field(
            "id",
            format!("must equal the place id in the path (`{id}`)"),
        ));
    }
    check_place(&state, &map_id, &body).await?;
    let record = body.clone().record(&map_id, crate::store::now_ns());
    match state.store.put_place(&record, true).await {
        Err(StoreError::NotFound) => return Err(ApiError::not_found("place", &id)),
        other => other.map_err(super::maps::store_error)?,
    }
    state.places.invalidate(&map_id);
    Ok(Json(body))
}

/// Deletes a place with its samples and adjacency edges.
#[utoipa::path(delete, path = "/maps/{map}/places/{id}", tag = "places", operation_id = "delete_place",
    params(("map" = String, Path, description = "Map id"), ("id" = String, Path, description = "Place id")),
    responses((status = 204, description = "Deleted")))]
async fn remove(
    State(state): State<AppState>,
    Path((map_id, id)): Path<(String, String)>,
) -> Result<StatusCode, ApiError> {
    match state.store.delete_place(&map_id, &id).await {
        Err(StoreError::NotFound) => return Err(ApiError::not_found("place", &id)),
        other => other.map_err(super::maps::store_error)?,
    }
    state.places.invalidate(&map_id);
    tracing::info!(map = %map_id, place = %id, "place deleted with its samples and edges");
    Ok(StatusCode::NO_CONTENT)
}

/// `PUT /maps/{map}/places/adjacency`: the whole edge list.
#[derive(Debug, Deserialize, Serialize, ToSchema)]
#[serde(deny_unknown_fields)]
struct AdjacencyBody {
    /// Undirected edges between place ids.
    edges: Vec<[String; 2]>,
}

/// Replaces a map's place adjacency (which rooms a robot can pass between).
#[utoipa::path(put, path = "/maps/{map}/places/adjacency", tag = "places", operation_id = "set_adjacency",
    params(("map" = String, Path, description = "Map id")),
    request_body = AdjacencyBody,
    responses((status = 200, description = "The stored edges", body = AdjacencyBody)))]
async fn set_adjacency(
    State(state): State<AppState>,
    Path(map_id): Path<String>,
    ApiJson(body): ApiJson<AdjacencyBody>,
) -> Result<Json<AdjacencyBody>, ApiError> {
    let places = state.store.list_places(&map_id).await?;
    let ids: Vec<&str> = places.iter().map(|p| p.id.as_str()).collect();
    let edges = check_edges(&map_id, &ids, &body.edges, "edges")?;
    state
        .store
        .set_adjacency(&map_id, &edges)
        .await
        .map_err(super::maps::store_error)?;
    state.places.invalidate(&map_id);
    adjacency(State(state), Path(map_id)).await
}

/// A map's place adjacency.
#[utoipa::path(get, path = "/maps/{map}/places/adjacency", tag = "places", operation_id = "get_adjacency",
    params(("map" = String, Path, description = "Map id")),
    responses((status = 200, description = "The edges", body = AdjacencyBody)))]
async fn adjacency(
    State(state): State<AppState>,
    Path(map_id): Path<String>,
) -> Result<Json<AdjacencyBody>, ApiError> {
    path_ids(&[("map", &map_id)])?;
    let edges = state.store.adjacency(&map_id).await?;
    Ok(Json(AdjacencyBody {
        edges: edges.into_iter().map(|(a, b)| [a, b]).collect(),
    }))
}

/// Checks adjacency edges against the place ids of `map_id` (`field` names the list): both ends
/// must be places, and no place is adjacent to itself.
pub(super) fn check_edges(
    map_id: &str,
    ids: &[&str],
    edges: &[[String; 2]],
    field: &str,
) -> Result<Vec<(String, String)>, ApiError> {
    for (i, [a, b]) in edges.iter().enumerate() {
        for (j, p) in [a, b].into_iter().enumerate() {
            if !ids.contains(&p.as_str()) {
                return Err(ApiError::field(
                    format!("{field}[{i}][{j}]"),
                    format!("`{p}` is not a place of map `{map_id}`"),
                ));
            }
        }
        if a == b {
            return Err(ApiError::field(
                format!("{field}[{i}]"),
                "a place is not adjacent to itself",
            ));
        }
    }
    Ok(edges.iter().map(|[a, b]| (a.clone(), b.clone())).collect())
}

/// `POST /maps/{map}/places/{id}/samples`: word counts recorded at the place.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
struct SamplesBody {
    /// The vocabulary the words belong to.
    vocabulary_id: String,
    /// One word → count object per observation (keys are leaf word ids).
    #[schema(value_type = Vec<BTreeMap<String, u32>>, min_items = 1, max_items = 10_000)]
    samples: Vec<BTreeMap<u32, u32>>,
}

/// Checks uploaded word counts: sizes, counts, and words that are leaves of `vocab`.
pub(super) fn check_counts(
    field: &str,
    counts: &BTreeMap<u32, u32>,
    vocab: &asterism_model::vocab::Vocabulary,
) -> Result<(), ApiError> {
    if counts.len() > MAX_WORDS_PER_SAMPLE {
        return Err(ApiError::field(
            field,
            format!("at most {MAX_WORDS_PER_SAMPLE} distinct words"),
        ));
    }
    for (w, n) in counts {
        if *n == 0 || *n > MAX_COUNT {
            return Err(ApiError::field(
                format!("{field}.{w}"),
                format!("count must be in 1..={MAX_COUNT}"),
            ));
        }
        if !vocab.is_leaf(*w) {
            return Err(ApiError::field(
                format!("{field}.{w}"),
                format!("not a leaf word of vocabulary `{}`", vocab.id),
            ));
        }
    }
    Ok(())
}

/// Records word-count samples at a place (what the place model trains on).
#[utoipa::path(post, path = "/maps/{map}/places/{id}/samples", tag = "places", operation_id = "add_samples",
    params(("map" = String, Path, description = "Map id"), ("id" = String, Path, description = "Place id")),
    request_body = SamplesBody,
    responses((status = 201, description = "Recorded", body = SamplesAdded)))]
async fn add_samples(
    State(state): State<AppState>,
    Path((map_id, id)): Path<(String, String)>,
    ApiJson(body): ApiJson<SamplesBody>,
) -> Result<(StatusCode, Json<SamplesAdded>), ApiError> {
    if body.samples.is_empty() || body.samples.len() > MAX_SAMPLES_PER_UPLOAD {
        return Err(ApiError::field(
            "samples",
            format!("needs 1 to {MAX_SAMPLES_PER_UPLOAD} samples"),
        ));
    }
    let vocab = super::vocabularies::load(&state, &body.vocabulary_id, "vocabulary_id").await?;
    for (i, s) in body.samples.iter().enumerate() {
        if s.is_empty() {
            return Err(ApiError::field(format!("samples[{i}]"), "has no words"));
        }
        check_counts(&format!("samples[{i}]"), s, &vocab)?;
    }
    let now = crate::store::now_ns();
    let total = match state
        .store
        .add_samples(&map_id, &id, &body.vocabulary_id, &body.samples, now)
        .await
    {
        Err(StoreError::NotFound) => return Err(ApiError::not_found("place", &id)),
        other => other.map_err(super::maps::store_error)?,
    };
    state.places.invalidate(&map_id);
    tracing::info!(map = %map_id, place = %id, added = body.samples.len(), total, "place samples recorded");
    Ok((
        StatusCode::CREATED,
        Json(SamplesAdded {
            place_id: id,
            added: body.samples.len(),
            samples: total,
        }),
    ))
}

/// Removes every sample of a place.
#[utoipa::path(delete, path = "/maps/{map}/places/{id}/samples", tag = "places", operation_id = "clear_samples",
    params(("map" = String, Path, description = "Map id"), ("id" = String, Path, description = "Place id")),
    responses((status = 200, description = "Removed", body = SamplesCleared)))]
async fn clear_samples(
    State(state): State<AppState>,
    Path((map_id, id)): Path<(String, String)>,
) -> Result<Json<SamplesCleared>, ApiError> {
    if state.store.get_place(&map_id, &id).await?.is_none() {
        return Err(ApiError::not_found("place", &id));
    }
    let removed = state.store.clear_samples(&map_id, &id).await?;
    state.places.invalidate(&map_id);
    Ok(Json(SamplesCleared {
        place_id: id,
        removed,
    }))
}
