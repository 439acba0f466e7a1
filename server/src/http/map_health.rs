//! `GET /v1/maps/{id}/health`: landmarks that died, moved or appeared, from the evidence the
//! robots gather while they localize (`survey::health`).

use asterism_localize::survey::health::Verdict;
use axum::Json;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use serde::Serialize;
use utoipa::ToSchema;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::AppState;
use crate::error::ApiError;

pub(super) fn routes() -> OpenApiRouter<AppState> {
    OpenApiRouter::new().routes(routes!(health, reset))
}

/// One landmark's state.
#[derive(Debug, Serialize, ToSchema)]
struct LandmarkHealthView {
    id: String,
    /// `ok`, `died`, `moved` or `unobserved` (not expected often enough to judge yet).
    status: &'static str,
    /// Frames (one in three of a tracking robot's) it should have been seen in.
    expected: u32,
    /// Of those, frames it was identified in.
    seen: u32,
    /// For `moved`: where LEDs of its colours are seen instead, relative to the map (x, y m).
    moved_by_m: Option<[f64; 2]>,
}

/// LEDs seen where the map has no landmark.
#[derive(Debug, Serialize, ToSchema)]
struct AppearedView {
    /// Centre of the LEDs seen (map frame), metres.
    x: f64,
    y: f64,
    /// Their colours.
    colours: Vec<String>,
    /// Unexplained sightings there.
    sightings: u32,
}

/// The health report of a map.
#[derive(Debug, Serialize, ToSchema)]
struct MapHealthView {
    map_id: String,
    /// The map version the evidence is about (evidence restarts when the map changes).
    version: i64,
    landmarks: Vec<LandmarkHealthView>,
    appeared: Vec<AppearedView>,
}

/// Which landmarks of a map are seen where the map has them, which died or moved, and where LEDs
/// appeared, from the robots' observations since the map's last change or the server's start.
#[utoipa::path(get, path = "/maps/{id}/health", tag = "surveys", operation_id = "get_map_health",
    params(("id" = String, Path, description = "Map id")),
    responses((status = 200, description = "The report", body = MapHealthView)))]
async fn health(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<MapHealthView>, ApiError> {
    let map = state
        .fleet
        .map_snapshot(&id)
        .ok_or_else(|| ApiError::not_found("map", &id))?;
    let (landmarks, appeared) = state.fleet.health().report(&map);
    let names: Vec<&String> = {
        let mut by_index: Vec<(&u16, &String)> = map.palette.iter().map(|(k, v)| (v, k)).collect();
        by_index.sort();
        by_index.into_iter().map(|(_, k)| k).collect()
    };
    let colour = |c: u16| {
        names
            .get(usize::from(c))
            .map_or_else(String::new, |s| (*s).clone())
    };
    Ok(Json(MapHealthView {
        map_id: id,
        version: map.version,
        landmarks: landmarks
            .into_iter()
            .map(|l| {
                let (status, moved_by_m) = match l.verdict {
                    Verdict::Ok => ("ok", None),
                    Verdict::Died => ("died", None),
                    Verdict::Unobserved => ("unobserved", None),
                    Verdict::Moved(d) => ("moved", Some([d.x, d.y])),
                };
                LandmarkHealthView {
                    id: l.id,
                    status,
                    expected: l.evidence.expected,
                    seen: l.evidence.seen,
                    moved_by_m,
                }
            })
            .collect(),
        appeared: appeared
            .into_iter()
            .map(|a| AppearedView {
                x: a.position.x,
                y: a.position.y,
                colours: a.colours.into_iter().map(colour).collect(),
                sightings: a.sightings,
            })
            .collect(),
    }))
}

/// Forgets a map's evidence, to start judging afresh (after the site was repaired).
#[utoipa::path(delete, path = "/maps/{id}/health", tag = "surveys", operation_id = "reset_map_health",
    params(("id" = String, Path, description = "Map id")),
    responses((status = 204, description = "Forgotten")))]
async fn reset(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<StatusCode, ApiError> {
    state
        .fleet
        .map_snapshot(&id)
        .ok_or_else(|| ApiError::not_found("map", &id))?;
    state.fleet.health().reset(&id);
    Ok(StatusCode::NO_CONTENT)
}
