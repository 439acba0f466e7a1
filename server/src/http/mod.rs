//! The REST API (axum): maps, robots, poses, API keys, places and vocabularies, health.
//!
//! Every route but `/healthz` and `/readyz` needs an API key
//! (`Authorization: Bearer …`): `viewer` keys may read (GET), `admin` keys may
//! also change things.

mod auth;
mod json;
mod keys;
pub mod locks;
mod map_health;
mod maps;
mod metrics;
pub mod openapi;
mod page;
mod place_model;
mod places;
mod plain_errors;
mod pose_view;
mod robots;
mod serve;
mod stream_tokens;
mod streams;
mod survey_apply;
mod survey_result;
mod surveys;
mod trajectory;
mod vocabularies;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use axum::Router;
use axum::extract::{DefaultBodyLimit, State};
use axum::http::StatusCode;
use tower_http::trace::TraceLayer;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;
use utoipa_swagger_ui::SwaggerUi;

pub use json::ApiJson;
pub use place_model::Recognition;
pub use pose_view::{AgvPosition, PoseView};
pub use serve::serve;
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
    pub keys: Arc<crate::keys::KeyCache>,
    /// Per-map and per-robot write locks ([`locks::KeyedLocks`]).
    pub locks: Arc<locks::KeyedLocks>,
    /// Place models built from the stored samples.
    pub places: Arc<crate::places::PlaceModels>,
    /// Input limits.
    pub limits: Limits,
    /// Whether `/metrics` needs a key.
    pub metrics: crate::config::MetricsConfig,
    /// False once shutdown began.
    pub ready: Arc<AtomicBool>,
    /// Short-lived tokens for live streams opened without a header (browsers).
    pub stream_tokens: Arc<StreamTokens>,
    /// This server's membership of the servers sharing the database.
    pub cluster: Arc<crate::cluster::Cluster>,
}

/// The routes under `/v1` that take an API key in the header.
fn keyed_routes() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .merge(maps::routes())
        .merge(surveys::routes())
        .merge(map_health::routes())
        .merge(robots::routes())
        .routes(routes!(trajectory::trajectory))
        .merge(keys::routes())
        .merge(places::routes())
        .merge(place_model::routes())
        .merge(vocabularies::routes())
}

/// The routes that authenticate themselves or not at all: health, and the streams, which take a
/// key or a stream token in their URL (any key, viewers too, mints a stream token).
fn self_checked_routes() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(page::index))
        .routes(routes!(page::asset))
        .routes(routes!(metrics::metrics))
        .routes(routes!(healthz))
        .routes(routes!(readyz))
        .routes(routes!(stream_tokens::mint))
        .routes(routes!(streams::stream))
        .routes(routes!(streams::websocket))
}

/// The OpenAPI document of every route [`router`] serves, as served at `/openapi.json`.
pub fn openapi() -> utoipa::openapi::OpenApi {
    let routes = OpenApiRouter::<AppState>::with_openapi(openapi::base())
        .merge(self_checked_routes())
        .nest("/v1", keyed_routes());
    openapi::finish(routes.into_openapi())
}

/// Builds the router over `state`.
///
/// The layers every answer passes (tracing, the body limit, the JSON error shape) wrap the
/// routed router once, as one service, rather than each route: `Router::layer` puts a copy
/// around every route, and each `from_fn` layer there clones the whole stack beneath it
/// (state included) on every request.
pub fn router(state: AppState) -> Router {
    let max_body_bytes = state.limits.max_body_bytes;
    let keyed = keyed_routes().route_layer(axum::middleware::from_fn_with_state(
        state.clone(),
        auth::require_key,
    ));
    let (routes, doc) = OpenApiRouter::with_openapi(openapi::base())
        .merge(self_checked_routes())
        .nest("/v1", keyed)
        .split_for_parts();
    let routed = routes
        .merge(SwaggerUi::new("/docs").url("/openapi.json", openapi::finish(doc)))
        .fallback(not_found)
        .with_state(state);
    let layered = tower::ServiceBuilder::new()
        .layer(TraceLayer::new_for_http())
        .layer(DefaultBodyLimit::max(max_body_bytes))
        .layer(axum::middleware::map_response(plain_errors::json_errors))
        .layer(axum::middleware::from_fn(plain_errors::uri_limit))
        .layer(axum::middleware::from_fn(plain_errors::storage_reads))
        .service(routed);
    Router::new().fallback_service(layered)
}

/// A query value, `None` when absent or empty (an empty value counts as absent).
fn present(v: &Option<String>) -> Option<&str> {
    v.as_deref().filter(|s| !s.is_empty())
}

/// Any path no route serves.
async fn not_found(uri: axum::http::Uri) -> crate::error::ApiError {
    crate::error::ApiError::not_found("route", uri.path())
}

/// Liveness: the process answers.
#[utoipa::path(get, path = "/healthz", tag = "health", operation_id = "healthz", security(()),
    responses((status = 200, description = "Alive", body = String, content_type = "text/plain")))]
async fn healthz() -> &'static str {
    "ok"
}

/// Readiness: the database takes a write within `storage.timeout_ms` and shutdown has not begun.
#[utoipa::path(get, path = "/readyz", tag = "health", operation_id = "readyz", security(()),
    responses(
        (status = 200, description = "Ready", body = String, content_type = "text/plain"),
        (status = 503, description = "Shutting down (`unavailable`), or the database cannot \
            write or does not answer in time (`storage_unavailable`)",
            body = crate::error::ErrorBody),
    ))]
async fn readyz(State(state): State<AppState>) -> axum::response::Response {
    use axum::response::IntoResponse;
    if !state.ready.load(Ordering::Relaxed) {
        return crate::error::ApiError::Unavailable("the server is shutting down".into())
            .into_response();
    }
    match state.store.probe_write().await {
        Ok(()) => (StatusCode::OK, "ready").into_response(),
        Err(e) => {
            let why = crate::store::storage_fault(&e).unwrap_or("the database failed");
            let within = state.store.timeout().as_millis();
            tracing::error!(error = %e, reason = why, timeout_ms = within, "readiness check: the database cannot write");
            let message = format!(
                "not ready: the database cannot write: {why} (the probe waits {within} ms at most)"
            );
            let body = crate::error::ErrorBody::new("storage_unavailable", message);
            (StatusCode::SERVICE_UNAVAILABLE, axum::Json(body)).into_response()
        }
    }
}
