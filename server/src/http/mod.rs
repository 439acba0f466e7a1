//! The REST API (axum): maps, robots, poses, API keys, places and vocabularies, health.
//!
//! Every route but `/healthz` and `/readyz` needs an API key
//! (`Authorization: Bearer …`): `viewer` keys may read (GET), `admin` keys may
//! also change things.

mod auth;
mod json;
mod keys;
mod maps;
mod place_model;
mod places;
mod plain_errors;
mod pose_view;
mod robots;
mod stream_tokens;
mod streams;
mod trajectory;
mod vocabularies;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use axum::Router;
use axum::extract::{DefaultBodyLimit, State};
use axum::http::StatusCode;
use axum::routing::get;
use tower_http::trace::TraceLayer;

pub use auth::KeyCache;
pub use json::ApiJson;
pub use place_model::Recognition;
pub use pose_view::{AgvPosition, PoseView};
pub use stream_tokens::StreamTokens;

use crate::config::Limits;
use crate::fleet::Fleet;
use crate::store::Store;

/// What every handler can reach.
#[derive(Clone)]
pub struct AppState {
    /// The database.
    pub store: Store,
    /// The running robots and maps.
    pub fleet: Arc<Fleet>,
    /// API keys by hash.
    pub keys: Arc<KeyCache>,
    /// Serializes map edits (load, change, validate, store) so concurrent
    /// edits of one map cannot lose each other's changes.
    pub map_writes: Arc<tokio::sync::Mutex<()>>,
    /// Place models built from the stored samples.
    pub places: Arc<crate::places::PlaceModels>,
    /// Input limits.
    pub limits: Limits,
    /// False once shutdown began.
    pub ready: Arc<AtomicBool>,
    /// Short-lived tokens for live streams opened without a header (browsers).
    pub stream_tokens: Arc<StreamTokens>,
}

/// Builds the router over `state`.
pub fn router(state: AppState) -> Router {
    let api = Router::new()
        .merge(maps::routes())
        .merge(robots::routes())
        .merge(keys::routes())
        .merge(places::routes())
        .merge(place_model::routes())
        .merge(vocabularies::routes())
        .route_layer(axum::middleware::from_fn_with_state(
            state.clone(),
            auth::require_key,
        ));
    Router::new()
        .route("/healthz", get(healthz))
        .route("/readyz", get(readyz))
        // These authenticate themselves: any key (viewers too) mints a stream token, and the
        // streams take a key or a stream token in their URL.
        .route(
            "/v1/stream-tokens",
            axum::routing::post(stream_tokens::mint),
        )
        .route("/v1/poses/stream", get(streams::stream))
        .route("/v1/poses/ws", get(streams::websocket))
        .nest("/v1", api)
        .fallback(not_found)
        .layer(axum::middleware::map_response(plain_errors::json_errors))
        .layer(DefaultBodyLimit::max(state.limits.max_body_bytes))
        .layer(TraceLayer::new_for_http())
        .with_state(state)
}

/// A query value, `None` when absent or empty (an empty value counts as absent).
fn present(v: &Option<String>) -> Option<&str> {
    v.as_deref().filter(|s| !s.is_empty())
}

/// Any path no route serves.
async fn not_found(uri: axum::http::Uri) -> crate::error::ApiError {
    crate::error::ApiError::not_found("route", uri.path())
}

async fn healthz() -> &'static str {
    "ok"
}

async fn readyz(State(state): State<AppState>) -> (StatusCode, &'static str) {
    if !state.ready.load(Ordering::Relaxed) {
        return (StatusCode::SERVICE_UNAVAILABLE, "shutting down");
    }
    match state.store.ping().await {
        Ok(()) => (StatusCode::OK, "ready"),
        Err(e) => {
            tracing::error!(error = %e, "readiness check: database unavailable");
            (StatusCode::SERVICE_UNAVAILABLE, "database unavailable")
        }
    }
}
