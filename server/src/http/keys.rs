//! API key routes (admin only for changes): create (the key is shown once),
//! list, delete. The last admin key cannot be deleted.

use axum::Json;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::{ApiJson, AppState};
use crate::clock::rfc3339;
use crate::error::{ApiError, ErrorBody};
use crate::secret;
use crate::store::{ApiKeyRecord, Role, StoreError, now_ns};
use asterism_model::map;

pub(super) fn routes() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(list, create))
        .routes(routes!(remove))
}

/// A key to create.
#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
struct NewKey {
    /// Id chosen by the user (`fleet-manager`).
    id: String,
    /// `admin` (read and change) or `viewer` (read only).
    role: Role,
}

/// The keys, for `GET /keys` (never the keys themselves).
#[derive(Serialize, ToSchema)]
struct KeyList {
    keys: Vec<KeyEntry>,
}

/// One API key's record.
#[derive(Serialize, ToSchema)]
struct KeyEntry {
    /// Key id.
    id: String,
    /// Its role.
    role: Role,
    /// When it was created, RFC 3339.
    created: Option<String>,
}

/// A created key, shown only in this answer.
#[derive(Serialize, ToSchema)]
struct CreatedKey {
    /// Key id.
    id: String,
    /// Its role.
    role: Role,
    /// The key (`ak_…`) for `Authorization: Bearer …`; store it, it is not shown again.
    key: String,
}

/// Lists the API keys (ids and roles only).
#[utoipa::path(get, path = "/keys", tag = "keys", operation_id = "list_keys",
    responses((status = 200, description = "The keys", body = KeyList)))]
async fn list(State(state): State<AppState>) -> Result<Json<KeyList>, ApiError> {
    let keys = state
        .store
        .list_keys()
        .await?
        .into_iter()
        .map(|k| KeyEntry {
            created: rfc3339(k.created_ns),
            id: k.id,
            role: k.role,
        })
        .collect();
    Ok(Json(KeyList { keys }))
}

/// Creates an API key; the answer holds the key, shown only once.
#[utoipa::path(post, path = "/keys", tag = "keys", operation_id = "create_key",
    request_body = NewKey,
    responses(
        (status = 201, description = "Created", body = CreatedKey),
        (status = 409, description = "A key with this id exists", body = ErrorBody),
    ))]
async fn create(
    State(state): State<AppState>,
    ApiJson(new): ApiJson<NewKey>,
) -> Result<(StatusCode, Json<CreatedKey>), ApiError> {
    map::check_id("id", &new.id).map_err(|e| ApiError::Validation(vec![e]))?;
    let key = secret::generate("ak_");
    let record = ApiKeyRecord {
        id: new.id,
        role: new.role,
        key_hash: secret::hash(key.expose()),
        created_ns: now_ns(),
    };
    match state.store.insert_key(&record).await {
        Err(StoreError::Exists) => {
            return Err(ApiError::Conflict(format!("key `{}` exists", record.id)));
        }
        other => other.map_err(super::maps::store_error)?,
    }
    state.keys.insert(&record);
    tracing::info!(key = %record.id, role = record.role.as_str(), "API key created");
    let body = CreatedKey {
        id: record.id,
        role: record.role,
        key: key.expose().to_owned(),
    };
    Ok((StatusCode::CREATED, Json(body)))
}

/// Deletes an API key; the last admin key cannot be deleted.
#[utoipa::path(delete, path = "/keys/{id}", tag = "keys", operation_id = "delete_key",
    params(("id" = String, Path, description = "Key id")),
    responses(
        (status = 204, description = "Deleted"),
        (status = 409, description = "It is the last admin key", body = ErrorBody),
    ))]
async fn remove(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<StatusCode, ApiError> {
    map::check_id("id", &id).map_err(|e| ApiError::Validation(vec![e]))?;
    match state.store.delete_key(&id).await {
        Err(StoreError::NotFound) => return Err(ApiError::not_found("key", &id)),
        Err(StoreError::InUse(why)) => return Err(ApiError::Conflict(why)),
        other => other.map_err(super::maps::store_error)?,
    }
    state.keys.remove_id(&id);
    tracing::info!(key = %id, "API key deleted");
    Ok(StatusCode::NO_CONTENT)
}
