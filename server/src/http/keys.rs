//! API key routes (admin only for changes): create (the key is shown once),
//! list, delete. The last admin key cannot be deleted.

use axum::Json;
use axum::Router;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use axum::routing::{delete, get};
use serde::Deserialize;

use super::pose_view::rfc3339;
use super::{ApiJson, AppState};
use crate::error::ApiError;
use crate::secret;
use crate::store::{ApiKeyRecord, Role, StoreError, now_ns};
use asterism_model::map;

pub(super) fn routes() -> Router<AppState> {
    Router::new()
        .route("/keys", get(list).post(create))
        .route("/keys/{id}", delete(remove))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct NewKey {
    id: String,
    role: Role,
}

async fn list(State(state): State<AppState>) -> Result<Json<serde_json::Value>, ApiError> {
    let keys: Vec<serde_json::Value> = state
        .store
        .list_keys()
        .await?
        .iter()
        .map(
            |k| serde_json::json!({ "id": k.id, "role": k.role, "created": rfc3339(k.created_ns) }),
        )
        .collect();
    Ok(Json(serde_json::json!({ "keys": keys })))
}

async fn create(
    State(state): State<AppState>,
    ApiJson(new): ApiJson<NewKey>,
) -> Result<(StatusCode, Json<serde_json::Value>), ApiError> {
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
    let body = serde_json::json!({ "id": record.id, "role": record.role, "key": key.expose() });
    Ok((StatusCode::CREATED, Json(body)))
}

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
