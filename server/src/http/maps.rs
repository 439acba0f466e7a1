//! Map routes: CRUD of whole map documents (import = create or replace,
//! export = get) and of single landmarks.

use std::collections::HashSet;

use axum::Json;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use serde::Serialize;
use utoipa::ToSchema;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::{ApiJson, AppState};
use crate::error::{ApiError, ErrorBody, FieldError};
use crate::fleet::MapSnapshot;
use crate::store::{LandmarkEdit, StoreError};
use asterism_model::map::{self, Landmark, MapDocument, MapSummary, Warning};

pub(super) fn routes() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(list, create))
        .routes(routes!(export, replace, remove))
        .routes(routes!(add_landmark))
        .routes(routes!(update_landmark, delete_landmark))
}

/// Answer to a map change.
#[derive(Serialize, ToSchema)]
struct MapChanged {
    /// The stored document.
    map: MapDocument,
    /// Its version, which grows on every change.
    version: i64,
    /// Findings that did not stop it from being stored.
    warnings: Vec<Warning>,
}

/// The maps, for `GET /maps`.
#[derive(Serialize, ToSchema)]
struct MapList {
    maps: Vec<MapSummary>,
}

fn checked(field: &str, id: &str) -> Result<(), ApiError> {
    map::check_id(field, id).map_err(|e| ApiError::Validation(vec![e]))
}

/// Lists the maps.
#[utoipa::path(get, path = "/maps", tag = "maps", operation_id = "list_maps",
    responses((status = 200, description = "The maps", body = MapList)))]
async fn list(State(state): State<AppState>) -> Result<Json<MapList>, ApiError> {
    let maps = state.store.list_maps().await?;
    Ok(Json(MapList { maps }))
}

/// Exports a whole map document.
#[utoipa::path(get, path = "/maps/{id}", tag = "maps", operation_id = "get_map",
    params(("id" = String, Path, description = "Map id")),
    responses((status = 200, description = "The map document", body = MapDocument)))]
async fn export(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<MapDocument>, ApiError> {
    checked("id", &id)?;
    let record = state
        .store
        .get_map(&id)
        .await?
        .ok_or_else(|| ApiError::not_found("map", &id))?;
    Ok(Json(record.doc))
}

/// Validates a document against the map rules and the identification index.
pub(super) fn validate(doc: &MapDocument) -> Result<(Vec<Warning>, MapSnapshot), ApiError> {
    let warnings = map::validate_map(doc).map_err(ApiError::Validation)?;
    let snapshot =
        MapSnapshot::build(doc, 0).map_err(|e| ApiError::field("landmarks", e.to_string()))?;
    Ok((warnings, snapshot))
}

/// Imports a new map document.
#[utoipa::path(post, path = "/maps", tag = "maps", operation_id = "create_map",
    request_body = MapDocument,
    responses(
        (status = 201, description = "Stored", body = MapChanged),
        (status = 409, description = "A map with this id exists", body = ErrorBody),
    ))]
async fn create(
    State(state): State<AppState>,
    ApiJson(doc): ApiJson<MapDocument>,
) -> Result<(StatusCode, Json<MapChanged>), ApiError> {
    let (warnings, mut snapshot) = validate(&doc)?;
    let _guard = state.locks.map(&doc.id).await;
    let version = match state.store.insert_map(&doc).await {
        Err(StoreError::Exists) => {
            return Err(ApiError::Conflict(format!(
                "map `{}` exists; PUT /v1/maps/{} replaces it",
                doc.id, doc.id
            )));
        }
        other => other.map_err(store_error)?,
    };
    snapshot.version = version;
    state.fleet.set_map(snapshot);
    tracing::info!(map = %doc.id, landmarks = doc.landmarks.len(), warnings = warnings.len(), "map created");
    Ok((
        StatusCode::CREATED,
        Json(MapChanged {
            map: doc,
            version,
            warnings,
        }),
    ))
}

/// Replaces a map document; the robots on it switch to the new version at once.
#[utoipa::path(put, path = "/maps/{id}", tag = "maps", operation_id = "replace_map",
    params(("id" = String, Path, description = "Map id; must equal the document's `id`")),
    request_body = MapDocument,
    responses((status = 200, description = "Stored", body = MapChanged)))]
async fn replace(
    State(state): State<AppState>,
    Path(id): Path<String>,
    ApiJson(doc): ApiJson<MapDocument>,
) -> Result<Json<MapChanged>, ApiError> {
    checked("id", &id)?;
    if doc.id != id {
        return Err(ApiError::field(
            "id",
            format!("must equal the map id in the path (`{id}`)"),
        ));
    }
    let _guard = state.locks.map(&id).await;
    store_map(&state, doc, Write::Whole).await.map(Json)
}

/// How a changed document reaches the database.
#[derive(Clone, Copy)]
enum Write<'a> {
    /// The whole document replaces the stored one.
    Whole,
    /// Only one landmark changed: its rows alone are written.
    Landmark(LandmarkEdit<'a>),
}

/// Validates and stores a changed document, then hands it to the fleet. The caller holds the
/// map's lock.
async fn store_map(
    state: &AppState,
    doc: MapDocument,
    write: Write<'_>,
) -> Result<MapChanged, ApiError> {
    let (warnings, mut snapshot) = validate(&doc)?;
    let stored = match write {
        Write::Whole => state.store.replace_map(&doc).await,
        Write::Landmark(edit) => state.store.edit_landmark(&doc.id, edit).await,
    };
    let version = match stored {
        Err(StoreError::NotFound) => return Err(ApiError::not_found("map", &doc.id)),
        other => other.map_err(store_error)?,
    };
    snapshot.version = version;
    state.fleet.set_map(snapshot);
    tracing::info!(map = %doc.id, version, landmarks = doc.landmarks.len(), "map changed");
    Ok(MapChanged {
        map: doc,
        version,
        warnings,
    })
}

/// Deletes a map that no robot uses.
#[utoipa::path(delete, path = "/maps/{id}", tag = "maps", operation_id = "delete_map",
    params(("id" = String, Path, description = "Map id")),
    responses(
        (status = 204, description = "Deleted"),
        (status = 409, description = "Robots still use it", body = ErrorBody),
    ))]
async fn remove(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<StatusCode, ApiError> {
    checked("id", &id)?;
    let _guard = state.locks.map(&id).await;
    match state.store.delete_map(&id).await {
        Err(StoreError::NotFound) => return Err(ApiError::not_found("map", &id)),
        Err(StoreError::InUse(why)) => return Err(ApiError::Conflict(why)),
        other => other.map_err(store_error)?,
    }
    state.fleet.remove_map(&id);
    tracing::info!(map = %id, "map deleted");
    Ok(StatusCode::NO_CONTENT)
}

/// The stored document of map `id`; 404 when there is none.
pub(super) async fn load(state: &AppState, id: &str) -> Result<MapDocument, ApiError> {
    checked("id", id)?;
    Ok(state
        .store
        .get_map(id)
        .await?
        .ok_or_else(|| ApiError::not_found("map", id))?
        .doc)
}

/// Checks one landmark on its own, so its errors name its own fields.
fn check_one(doc: &MapDocument, landmark: &Landmark) -> Result<(), ApiError> {
    let palette: HashSet<&str> = doc.palette.iter().map(String::as_str).collect();
    let mut errors: Vec<FieldError> = Vec::new();
    map::check_landmark("", landmark, &palette, doc.max_led_spread_m, &mut errors);
    for e in &mut errors {
        e.field = e.field.trim_start_matches('.').to_owned();
    }
    if errors.is_empty() {
        Ok(())
    } else {
        Err(ApiError::Validation(errors))
    }
}

/// Adds one landmark to a map.
#[utoipa::path(post, path = "/maps/{id}/landmarks", tag = "maps", operation_id = "add_landmark",
    params(("id" = String, Path, description = "Map id")),
    request_body = Landmark,
    responses(
        (status = 201, description = "Stored", body = MapChanged),
        (status = 409, description = "A landmark with this id exists", body = ErrorBody),
    ))]
async fn add_landmark(
    State(state): State<AppState>,
    Path(id): Path<String>,
    ApiJson(landmark): ApiJson<Landmark>,
) -> Result<(StatusCode, Json<MapChanged>), ApiError> {
    let _guard = state.locks.map(&id).await;
    let mut doc = load(&state, &id).await?;
    check_one(&doc, &landmark)?;
    if doc.landmarks.iter().any(|l| l.id == landmark.id) {
        return Err(ApiError::Conflict(format!(
            "landmark `{}` exists in map `{id}`; PUT replaces it",
            landmark.id
        )));
    }
    doc.landmarks.push(landmark);
    let added = doc.landmarks.last().cloned().expect("just pushed");
    let changed = store_map(&state, doc, Write::Landmark(LandmarkEdit::Add(&added))).await?;
    Ok((StatusCode::CREATED, Json(changed)))
}

/// Replaces one landmark of a map.
#[utoipa::path(put, path = "/maps/{id}/landmarks/{landmark_id}", tag = "maps",
    operation_id = "replace_landmark",
    params(("id" = String, Path, description = "Map id"),
        ("landmark_id" = String, Path, description = "Landmark id; must equal the body's `id`")),
    request_body = Landmark,
    responses((status = 200, description = "Stored", body = MapChanged)))]
async fn update_landmark(
    State(state): State<AppState>,
    Path((id, landmark_id)): Path<(String, String)>,
    ApiJson(landmark): ApiJson<Landmark>,
) -> Result<Json<MapChanged>, ApiError> {
    checked("landmark_id", &landmark_id)?;
    if landmark.id != landmark_id {
        return Err(ApiError::field(
            "id",
            format!("must equal the landmark id in the path (`{landmark_id}`)"),
        ));
    }
    let _guard = state.locks.map(&id).await;
    let mut doc = load(&state, &id).await?;
    check_one(&doc, &landmark)?;
    let slot = doc
        .landmarks
        .iter_mut()
        .find(|l| l.id == landmark_id)
        .ok_or_else(|| ApiError::not_found("landmark", &landmark_id))?;
    *slot = landmark.clone();
    store_map(
        &state,
        doc,
        Write::Landmark(LandmarkEdit::Replace(&landmark)),
    )
    .await
    .map(Json)
}

/// Deletes one landmark of a map.
#[utoipa::path(delete, path = "/maps/{id}/landmarks/{landmark_id}", tag = "maps",
    operation_id = "delete_landmark",
    params(("id" = String, Path, description = "Map id"),
        ("landmark_id" = String, Path, description = "Landmark id")),
    responses((status = 204, description = "Deleted")))]
async fn delete_landmark(
    State(state): State<AppState>,
    Path((id, landmark_id)): Path<(String, String)>,
) -> Result<StatusCode, ApiError> {
    checked("landmark_id", &landmark_id)?;
    let _guard = state.locks.map(&id).await;
    let mut doc = load(&state, &id).await?;
    let before = doc.landmarks.len();
    doc.landmarks.retain(|l| l.id != landmark_id);
    if doc.landmarks.len() == before {
        return Err(ApiError::not_found("landmark", &landmark_id));
    }
    store_map(
        &state,
        doc,
        Write::Landmark(LandmarkEdit::Delete(&landmark_id)),
    )
    .await?;
    Ok(StatusCode::NO_CONTENT)
}

/// Maps storage failures that handlers do not treat specially.
pub(super) fn store_error(e: StoreError) -> ApiError {
    match e {
        StoreError::Db(e) => e.into(),
        StoreError::NotFound => ApiError::Internal(anyhow::anyhow!("row vanished")),
        StoreError::Exists => ApiError::Conflict("already exists".into()),
        StoreError::InUse(why) => ApiError::Conflict(why),
    }
}
