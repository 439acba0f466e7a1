//! `GET /metrics`: the Prometheus scrape, in the OpenMetrics text format. The gauges of the
//! fleet's state (robots by connection, edges online) are read at each scrape.

use axum::extract::State;
use axum::http::{HeaderMap, header};
use axum::response::{IntoResponse, Response};

use super::AppState;
use crate::error::ApiError;
use crate::fleet::ConnectionState;
use crate::metrics::State as StateLabel;

/// The media type of the exposition.
const OPENMETRICS: &str = "application/openmetrics-text; version=1.0.0; charset=utf-8";

/// The server's metrics (any API key, unless `metrics.require_key` is off).
#[utoipa::path(get, path = "/metrics", tag = "health", operation_id = "metrics",
    security((), ("api_key" = [])),
    responses((status = 200, description = "Every metric, in the OpenMetrics text format",
        body = String, content_type = "application/openmetrics-text")))]
pub(super) async fn metrics(
    State(state): State<AppState>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    if state.metrics.require_key {
        super::auth::require_any_key(&state, &headers)?;
    }
    let m = state.fleet.metrics();
    let mut counts = [0i64; 3];
    for link in state.fleet.robots() {
        let i = match link.connection.borrow().state {
            ConnectionState::Online => 0,
            ConnectionState::Offline => 1,
            ConnectionState::ConnectionBroken => 2,
        };
        counts[i] += 1;
    }
    for (state, n) in ["online", "offline", "connection_broken"]
        .into_iter()
        .zip(counts)
    {
        m.robots.get_or_create(&StateLabel { state }).set(n);
    }
    m.edges_connected.set(counts[0]);
    Ok(([(header::CONTENT_TYPE, OPENMETRICS)], m.render()).into_response())
}
