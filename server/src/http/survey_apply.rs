//! Applying a solved survey: its proposal replaces the map only while the map is at the version
//! the solve saw, when it is in the map's frame, and when it adds no landmark that repeats
//! another one; else 409 says why and what to do. The replaced map stays retrievable as a
//! version.

use asterism_localize::survey::{SurveyParams, checks};
use asterism_model::map::MapDocument;
use axum::Json;
use axum::extract::{Path, State};
use serde::Serialize;
use utoipa::ToSchema;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::AppState;
use super::survey_result::SurveyResultView;
use super::surveys::record;
use crate::error::{ApiError, ErrorBody};
use crate::store::{MapRecord, SurveyApply};

/// Most look-alike landmarks a refusal lists (it says how many more there are).
const MAX_LISTED: usize = 10;

pub(super) fn routes() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(apply))
        .routes(routes!(version))
}

/// Answer to applying a survey.
#[derive(Debug, Serialize, ToSchema)]
struct SurveyApplied {
    /// The stored document.
    map: MapDocument,
    /// Its new version.
    version: i64,
    /// The version it replaced, kept at `GET /maps/{id}/versions/{previous_version}`.
    previous_version: i64,
}

/// Replaces the map with a solved survey's proposal; the replaced document is kept as a version.
/// Refused (409, nothing changed) while the survey is not `solved`, once the map has changed
/// since the solve (the message names both versions: solve again), when the survey was run
/// without references and the map has landmarks (the proposal is in the first robot's start
/// frame, not the map's), and when the proposal adds a landmark with the colour signature and
/// shape of another one (the message names both and the signature).
#[utoipa::path(post, path = "/maps/{id}/surveys/{survey_id}/apply", tag = "surveys", operation_id = "apply_survey",
    params(("id" = String, Path, description = "Map id"), ("survey_id" = String, Path, description = "Survey id")),
    responses(
        (status = 200, description = "Applied", body = SurveyApplied),
        (status = 409, description = "Not solved or applied already; the map changed since the \
            solve; a survey without references over a map with landmarks; or a proposal that adds \
            a landmark repeating another's colour signature and shape", body = ErrorBody),
    ))]
async fn apply(
    State(state): State<AppState>,
    Path((map, id)): Path<(String, String)>,
) -> Result<Json<SurveyApplied>, ApiError> {
    let _guard = state.locks.map(&map).await;
    let r = record(&state, &map, &id).await?;
    let Some(json) = r.result.filter(|_| r.status == "solved") else {
        return Err(ApiError::Conflict(format!(
            "survey `{id}` is {}; only a solved survey is applied",
            r.status
        )));
    };
    let result: SurveyResultView =
        serde_json::from_str(&json).map_err(|e| ApiError::Internal(e.into()))?;
    let current = state
        .store
        .get_map(&map)
        .await?
        .ok_or_else(|| ApiError::not_found("map", &map))?;
    check(&id, &result, &current)?;
    let doc = result.map;
    let (_, mut snapshot) = super::maps::validate(&doc)?;
    let previous = current.version;
    let applied = state
        .store
        .apply_survey(&id, &doc, previous)
        .await
        .map_err(super::maps::store_error)?;
    let version = match applied {
        SurveyApply::Applied { version } => version,
        SurveyApply::MapChanged { version } => {
            return Err(changed(&map, &id, previous, version));
        }
        SurveyApply::NotSolved => {
            return Err(ApiError::Conflict(format!(
                "survey `{id}` changed while it was being applied (applied, deleted or failed by \
                 another request); nothing was applied"
            )));
        }
    };
    snapshot.version = version;
    state.fleet.set_map(snapshot);
    tracing::info!(map = %map, survey = %id, version, previous, "survey applied");
    Ok(Json(SurveyApplied {
        map: doc,
        version,
        previous_version: previous,
    }))
}

/// Whether survey `id`'s proposal may replace `current`: solved against its version, in its
/// frame, and adding no look-alike landmark.
fn check(id: &str, result: &SurveyResultView, current: &MapRecord) -> Result<(), ApiError> {
    let map = &current.doc.id;
    match result.map_version {
        None => {
            return Err(ApiError::Conflict(format!(
                "survey `{id}` was solved before proposals recorded the map version they were \
                 solved against; solve it again (POST /v1/maps/{map}/surveys/{id}/solve), then apply"
            )));
        }
        Some(seen) if seen != current.version => {
            return Err(changed(map, id, seen, current.version));
        }
        Some(_) => {}
    }
    if result.anchored_to.is_empty() && !current.doc.landmarks.is_empty() {
        return Err(ApiError::Conflict(format!(
            "survey `{id}` was run without references: its proposal is in its first robot's start \
             frame, not the frame of map `{map}`'s {} landmarks, and is not applied over them. \
             Survey again with `references`, or make the survey's frame the map's by replacing \
             the map with the proposal (PUT /v1/maps/{map} with the survey's `result.map`)",
            current.doc.landmarks.len()
        )));
    }
    let tolerance_m = SurveyParams::default().shape_tolerance_m;
    let found = checks::duplicates(&result.map, &current.doc, tolerance_m);
    if found.is_empty() {
        return Ok(());
    }
    let listed: Vec<String> = found
        .iter()
        .take(MAX_LISTED)
        .map(|d| d.to_string())
        .collect();
    let more = match found.len().saturating_sub(MAX_LISTED) {
        0 => String::new(),
        n => format!(" and {n} more"),
    };
    Err(ApiError::Conflict(format!(
        "survey `{id}`'s proposal adds {} landmark(s) with the colour signature and shape (every \
         LED distance within {:.0} cm) of another, which identification could not tell apart: \
         {}{more}. A landmark mapped twice or moved more than 0.5 m leaves such a copy: delete \
         the stale one from map `{map}` (DELETE /v1/maps/{map}/landmarks/{{landmark_id}}) and \
         solve again",
        found.len(),
        tolerance_m * 100.0,
        listed.join("; ")
    )))
}

/// The refusal of survey `id` when map `map` went from version `seen` to `now` since the solve.
fn changed(map: &str, id: &str, seen: i64, now: i64) -> ApiError {
    ApiError::Conflict(format!(
        "map `{map}` changed since survey `{id}` was solved: the solve saw version {seen}, the map \
         is at version {now}; nothing was applied. Solve the survey again (POST \
         /v1/maps/{map}/surveys/{id}/solve) so the proposal includes the changes, then apply"
    ))
}

/// An earlier version of a map, kept when a survey replaced it.
#[utoipa::path(get, path = "/maps/{id}/versions/{version}", tag = "surveys", operation_id = "get_map_version",
    params(("id" = String, Path, description = "Map id"), ("version" = i64, Path, description = "Map version")),
    responses((status = 200, description = "The document", body = MapDocument)))]
async fn version(
    State(state): State<AppState>,
    Path((map, version)): Path<(String, String)>,
) -> Result<Json<MapDocument>, ApiError> {
    let version: i64 = version
        .parse()
        .ok()
        .filter(|v| *v >= 1)
        .ok_or_else(|| ApiError::field("version", "must be a map version, an integer ≥ 1"))?;
    state
        .store
        .map_version(&map, version)
        .await?
        .map(Json)
        .ok_or_else(|| ApiError::not_found("map version", version.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    /// A map `lab` with the static lab's palette and landmarks `ids` (scl-01's shape, 1.2 m
    /// apart), at `version`.
    fn map(ids: &[&str], version: i64) -> MapRecord {
        let landmarks: Vec<_> = ids
            .iter()
            .enumerate()
            .map(|(i, id)| {
                let x = 0.6 + 1.2 * i as f64;
                json!({"id": id, "leds": [
                    {"colour": "red", "x": x, "y": 0.6, "z": 2.8},
                    {"colour": "red", "x": x + 0.2, "y": 0.6, "z": 2.8},
                    {"colour": "green", "x": x, "y": 0.72, "z": 2.8}]})
            })
            .collect();
        let doc = json!({"id": "lab", "name": "lab", "palette": ["red", "green", "blue"],
            "max_led_spread_m": 0.4, "landmarks": landmarks});
        MapRecord {
            doc: serde_json::from_value(doc).unwrap(),
            version,
        }
    }

    /// A solved proposal of `doc` against `map_version`, anchored to `anchored_to`.
    fn proposal(
        doc: &MapDocument,
        map_version: Option<i64>,
        anchored_to: &[&str],
    ) -> SurveyResultView {
        serde_json::from_value(json!({
            "map": doc, "leds": [], "changes": [], "map_version": map_version,
            "anchored_to": anchored_to, "keyframes": 10, "bearings": 100, "rms_bearing": 1.0,
            "outliers": 0, "iterations": 5, "solve_s": 0.1
        }))
        .unwrap()
    }

    fn refusal(r: Result<(), ApiError>) -> String {
        match r {
            Err(ApiError::Conflict(why)) => why,
            other => panic!("a 409, not {other:?}"),
        }
    }

    #[test]
    fn a_proposal_of_the_current_version_in_the_maps_frame_passes() {
        let current = map(&["scl-01"], 3);
        let p = proposal(&current.doc, Some(3), &["scl-01"]);
        assert!(check("s-1", &p, &current).is_ok());
    }

    #[test]
    fn a_proposal_of_another_version_or_of_none_is_refused_naming_them() {
        let current = map(&["scl-01"], 3);
        let why = refusal(check(
            "s-1",
            &proposal(&current.doc, Some(2), &["scl-01"]),
            &current,
        ));
        assert!(
            why.contains("version 2") && why.contains("version 3"),
            "{why}"
        );
        let why = refusal(check(
            "s-1",
            &proposal(&current.doc, None, &["scl-01"]),
            &current,
        ));
        assert!(why.contains("solve it again"), "{why}");
    }

    #[test]
    fn an_unanchored_proposal_applies_only_to_a_map_without_landmarks() {
        let current = map(&["scl-01", "scl-02"], 1);
        let why = refusal(check(
            "s-1",
            &proposal(&current.doc, Some(1), &[]),
            &current,
        ));
        assert!(
            why.contains("without references") && why.contains("2 landmarks"),
            "{why}"
        );
        let empty = map(&[], 1);
        let built = map(&["survey-1"], 1).doc;
        assert!(check("s-1", &proposal(&built, Some(1), &[]), &empty).is_ok());
    }

    #[test]
    fn a_proposal_adding_a_look_alike_is_refused_naming_both_and_the_signature() {
        let current = map(&["scl-01"], 1);
        let doc = map(&["scl-01", "survey-1"], 1).doc;
        let why = refusal(check(
            "s-1",
            &proposal(&doc, Some(1), &["scl-01"]),
            &current,
        ));
        assert!(
            why.contains("`survey-1` repeats `scl-01` (already in the map), colour signature [green, red, red]"),
            "{why}"
        );
    }
}
