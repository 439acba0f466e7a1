//! `GET /metrics`: the Prometheus scrape. A client that accepts OpenMetrics (Prometheus does) gets
//! the OpenMetrics text format; any other gets the classic text format 0.0.4, in which a counter's
//! `# TYPE` names its `_total` sample. The gauges of the fleet's state (robots by connection, edges
//! online, each map's landmarks by health state) are read at each scrape.

use axum::extract::State;
use axum::http::{HeaderMap, header};
use axum::response::{IntoResponse, Response};

use super::AppState;
use crate::error::ApiError;
use crate::fleet::ConnectionState;
use crate::fleet::health_book::HealthSummary;
use crate::metrics::{MapLabel, MapStatus, Metrics, State as StateLabel};

/// The media type of the OpenMetrics exposition.
const OPENMETRICS: &str = "application/openmetrics-text; version=1.0.0; charset=utf-8";
/// The media type of the classic text exposition.
const TEXT_0_0_4: &str = "text/plain; version=0.0.4; charset=utf-8";

/// The server's metrics (any API key, unless `metrics.require_key` is off).
#[utoipa::path(get, path = "/metrics", tag = "health", operation_id = "metrics",
    security((), ("api_key" = [])),
    responses((status = 200, description = "Every metric: OpenMetrics text when the client accepts \
        it, else the classic text format 0.0.4",
        body = String, content(("application/openmetrics-text"), ("text/plain")))))]
pub(super) async fn metrics(
    State(state): State<AppState>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    if state.metrics.require_key {
        super::auth::require_any_key(&state, &headers)?;
    }
    let m = state.fleet.metrics();
    // A poisoned lock only means a scrape panicked; the gauges are rebuilt below anyway.
    let _scrape = m.scrape.lock().unwrap_or_else(|e| e.into_inner());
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
    map_health(&state, m);
    let openmetrics = headers
        .get(header::ACCEPT)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.contains("application/openmetrics-text"));
    Ok(if openmetrics {
        ([(header::CONTENT_TYPE, OPENMETRICS)], m.render()).into_response()
    } else {
        ([(header::CONTENT_TYPE, TEXT_0_0_4)], classic(&m.render())).into_response()
    })
}

/// Sets the map-health gauges from every loaded map's report (maps since deleted drop out).
fn map_health(state: &AppState, m: &Metrics) {
    m.map_landmarks.clear();
    m.map_appeared.clear();
    for map in state.fleet.map_snapshots() {
        let h = HealthSummary::of(map.version, &state.fleet.health().report(&map));
        let count = |n: usize| i64::try_from(n).unwrap_or(i64::MAX);
        let counts = [h.ok, h.died.len(), h.moved.len(), h.unobserved];
        for (status, n) in ["ok", "died", "moved", "unobserved"]
            .into_iter()
            .zip(counts)
        {
            let label = MapStatus {
                map: map.id.clone(),
                status,
            };
            m.map_landmarks.get_or_create(&label).set(count(n));
        }
        let label = MapLabel {
            map: map.id.clone(),
        };
        m.map_appeared.get_or_create(&label).set(count(h.appeared));
    }
}

/// The classic text format of an OpenMetrics exposition: a counter's `# TYPE` and `# HELP` name
/// its `_total` sample, and the `# UNIT` and `# EOF` lines go.
fn classic(openmetrics: &str) -> String {
    let counters: std::collections::HashSet<&str> = openmetrics
        .lines()
        .filter_map(|l| l.strip_prefix("# TYPE ")?.strip_suffix(" counter"))
        .collect();
    let mut out = String::with_capacity(openmetrics.len());
    for line in openmetrics.lines() {
        if line.starts_with("# UNIT ") || line == "# EOF" {
            continue;
        }
        let renamed = ["# TYPE ", "# HELP "].iter().find_map(|p| {
            let rest = line.strip_prefix(p)?;
            let (name, tail) = rest.split_once(' ')?;
            counters
                .contains(name)
                .then(|| format!("{p}{name}_total {tail}"))
        });
        out.push_str(renamed.as_deref().unwrap_or(line));
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_classic_format_names_counters_by_their_samples() {
        let om = "# HELP a_obs Observations.\n# TYPE a_obs counter\na_obs_total 3\n\
                  # HELP a_lat Latency.\n# TYPE a_lat histogram\n# UNIT a_lat seconds\n\
                  a_lat_count 1\n# EOF\n";
        assert_eq!(
            super::classic(om),
            "# HELP a_obs_total Observations.\n# TYPE a_obs_total counter\na_obs_total 3\n\
             # HELP a_lat Latency.\n# TYPE a_lat histogram\na_lat_count 1\n"
        );
    }
}
