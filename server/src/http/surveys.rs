//! Survey routes: a survey of a map records what its robots see while they drive, is solved into
//! a proposed map, and is applied by an operator (the replaced map stays retrievable as a
//! version).

use std::time::Instant;

use asterism_localize::survey::checks;
use asterism_model::map::MapDocument;
use axum::Json;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::survey_result::{self, SurveyResultView};
use super::{ApiJson, AppState};
use crate::clock::rfc3339;
use crate::error::{ApiError, ErrorBody};
use crate::store::{MapRecord, StoreError, SurveyRecord, now_ns};

/// Most reference landmarks a survey may name.
const MAX_REFERENCES: usize = 1000;
/// Most frames a survey solves (about 55 minutes of one robot at 30 Hz).
pub const MAX_SOLVE_FRAMES: i64 = 100_000;

pub(super) fn routes() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(list, start))
        .routes(routes!(show, remove))
        .routes(routes!(solve))
        .merge(super::survey_apply::routes())
}

/// `POST /maps/{id}/surveys`.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
struct SurveyStart {
    /// Landmarks of the map whose positions are known and anchor the survey's frame (at most
    /// 1000); the solve fails when it finds none of them. None: the frame is the first robot's
    /// start, and the proposal is applied only to a map without landmarks.
    #[serde(default)]
    references: Vec<String>,
    /// Roughly how high the LEDs are, metres above the floor (new LEDs start there; the solve
    /// finds their true height). Default: the references' height, else 3 m.
    #[serde(default)]
    ceiling_height_m: Option<f64>,
}

/// A survey and what it recorded.
#[derive(Debug, Serialize, ToSchema)]
struct SurveyView {
    id: String,
    map_id: String,
    /// `recording`, `solving` (while its solve runs; a solve cut off by a crash leaves it so: solve
    /// it again), `solved`, `failed` (with the reason in `error`: no frames, a reference no longer
    /// in the map, references of which none was found — the estimate would be in the first
    /// robot's start frame — or a solve that ended with an error after the recording stopped) or
    /// `applied`.
    status: String,
    references: Vec<String>,
    ceiling_height_m: Option<f64>,
    created: Option<String>,
    updated: Option<String>,
    /// Frames recorded.
    frames: i64,
    /// Robots that recorded them.
    robots: i64,
    /// The estimate, once solved.
    result: Option<SurveyResultView>,
    /// Why solving failed.
    error: Option<String>,
}

#[derive(Debug, Serialize, ToSchema)]
struct SurveyList {
    surveys: Vec<SurveyView>,
}

async fn view(state: &AppState, r: SurveyRecord) -> Result<SurveyView, ApiError> {
    let counts = state.store.survey_counts(&r.id).await?;
    let result = match &r.result {
        Some(json) => Some(serde_json::from_str(json).map_err(|e| ApiError::Internal(e.into()))?),
        None => None,
    };
    Ok(SurveyView {
        id: r.id,
        map_id: r.map_id,
        status: r.status,
        references: r.reference_ids,
        ceiling_height_m: r.ceiling_height_m,
        created: rfc3339(r.created_ns),
        updated: rfc3339(r.updated_ns),
        frames: counts.frames,
        robots: counts.robots,
        result,
        error: r.error,
    })
}

pub(super) async fn record(
    state: &AppState,
    map: &str,
    id: &str,
) -> Result<SurveyRecord, ApiError> {
    state
        .store
        .get_survey(map, id)
        .await?
        .ok_or_else(|| ApiError::not_found("survey", id))
}

fn check_start(doc: &MapDocument, body: &SurveyStart) -> Result<(), ApiError> {
    if body.references.len() > MAX_REFERENCES {
        return Err(ApiError::field(
            "references",
            format!("at most {MAX_REFERENCES} landmarks"),
        ));
    }
    for (i, r) in body.references.iter().enumerate() {
        if !doc.landmarks.iter().any(|l| &l.id == r) {
            return Err(ApiError::field(
                format!("references[{i}]"),
                format!("no landmark `{r}` in map `{}`", doc.id),
            ));
        }
    }
    if let Some(h) = body.ceiling_height_m
        && !(h.is_finite() && (0.5..=50.0).contains(&h))
    {
        return Err(ApiError::field(
            "ceiling_height_m",
            "must be in [0.5, 50] metres",
        ));
    }
    Ok(())
}

/// Starts a survey: from now on, every observation a robot on the map has applied is recorded.
#[utoipa::path(post, path = "/maps/{id}/surveys", tag = "surveys", operation_id = "start_survey",
    params(("id" = String, Path, description = "Map id")),
    request_body = SurveyStart,
    responses(
        (status = 201, description = "Recording", body = SurveyView),
        (status = 409, description = "Another survey of the map is recording", body = ErrorBody),
    ))]
async fn start(
    State(state): State<AppState>,
    Path(map): Path<String>,
    ApiJson(body): ApiJson<SurveyStart>,
) -> Result<(StatusCode, Json<SurveyView>), ApiError> {
    let _guard = state.locks.map(&map).await;
    let doc = super::maps::load(&state, &map).await?;
    check_start(&doc, &body)?;
    if let Some(open) = state.fleet.surveys().survey_of(&map) {
        return Err(ApiError::Conflict(format!(
            "survey `{open}` of map `{map}` is recording; solve or delete it first"
        )));
    }
    let now = now_ns();
    let r = SurveyRecord {
        id: format!("s-{:012x}", rand::random::<u64>() >> 16),
        map_id: map.clone(),
        status: "recording".into(),
        reference_ids: body.references,
        ceiling_height_m: body.ceiling_height_m,
        created_ns: now,
        updated_ns: now,
        result: None,
        error: None,
    };
    state
        .store
        .insert_survey(&r)
        .await
        .map_err(super::maps::store_error)?;
    state.fleet.surveys().open(&map, &r.id);
    tracing::info!(map = %map, survey = %r.id, references = r.reference_ids.len(), "survey started");
    Ok((StatusCode::CREATED, Json(view(&state, r).await?)))
}

/// The surveys of a map, oldest first.
#[utoipa::path(get, path = "/maps/{id}/surveys", tag = "surveys", operation_id = "list_surveys",
    params(("id" = String, Path, description = "Map id")),
    responses((status = 200, description = "The surveys", body = SurveyList)))]
async fn list(
    State(state): State<AppState>,
    Path(map): Path<String>,
) -> Result<Json<SurveyList>, ApiError> {
    super::maps::load(&state, &map).await?;
    let mut surveys = Vec::new();
    for r in state.store.list_surveys(&map).await? {
        surveys.push(view(&state, r).await?);
    }
    Ok(Json(SurveyList { surveys }))
}

/// One survey: its progress while recording, its estimate once solved.
#[utoipa::path(get, path = "/maps/{id}/surveys/{survey_id}", tag = "surveys", operation_id = "get_survey",
    params(("id" = String, Path, description = "Map id"), ("survey_id" = String, Path, description = "Survey id")),
    responses((status = 200, description = "The survey", body = SurveyView)))]
async fn show(
    State(state): State<AppState>,
    Path((map, id)): Path<(String, String)>,
) -> Result<Json<SurveyView>, ApiError> {
    let r = record(&state, &map, &id).await?;
    Ok(Json(view(&state, r).await?))
}

/// Deletes a survey and what it recorded (recording stops).
#[utoipa::path(delete, path = "/maps/{id}/surveys/{survey_id}", tag = "surveys", operation_id = "delete_survey",
    params(("id" = String, Path, description = "Map id"), ("survey_id" = String, Path, description = "Survey id")),
    responses((status = 204, description = "Deleted")))]
async fn remove(
    State(state): State<AppState>,
    Path((map, id)): Path<(String, String)>,
) -> Result<StatusCode, ApiError> {
    // Only this map's survey stops recording (the id might be another map's).
    record(&state, &map, &id).await?;
    state.fleet.surveys().close(&id);
    match state.store.delete_survey(&map, &id).await {
        Err(StoreError::NotFound) => Err(ApiError::not_found("survey", &id)),
        other => other
            .map_err(super::maps::store_error)
            .map(|()| StatusCode::NO_CONTENT),
    }
}

/// Stops recording and estimates the map from what was recorded: the answer holds the proposal.
#[utoipa::path(post, path = "/maps/{id}/surveys/{survey_id}/solve", tag = "surveys", operation_id = "solve_survey",
    params(("id" = String, Path, description = "Map id"), ("survey_id" = String, Path, description = "Survey id")),
    responses(
        (status = 200, description = "Solved (the proposal in `result`, with the map version it \
            was solved against), or `failed` with the reason in `error` — among them a survey with \
            references that found none, named in the reason", body = SurveyView),
        (status = 409, description = "Already applied", body = ErrorBody),
    ))]
async fn solve(
    State(state): State<AppState>,
    Path((map, id)): Path<(String, String)>,
) -> Result<Json<SurveyView>, ApiError> {
    let r = record(&state, &map, &id).await?;
    if r.status == "applied" {
        return Err(ApiError::Conflict(format!("survey `{id}` is applied")));
    }
    if let Err(e) = solve_recorded(&state, &map, r).await {
        // The recording has stopped: the survey says why this solve ended (it may be solved again).
        let why = e.to_string();
        if let Err(f) = state
            .store
            .finish_survey(&id, "failed", None, Some(&why))
            .await
        {
            tracing::warn!(survey = %id, error = ?f, "could not mark the survey failed");
        }
        return Err(e);
    }
    let r = record(&state, &map, &id).await?;
    Ok(Json(view(&state, r).await?))
}

/// Stops survey `r`'s recording, waits for its frames, estimates the map and stores the outcome.
async fn solve_recorded(state: &AppState, map: &str, r: SurveyRecord) -> Result<(), ApiError> {
    stop_recording(state, &r).await?;
    let id = r.id.clone();
    let frames = state.store.survey_counts(&id).await?.frames;
    if frames > MAX_SOLVE_FRAMES {
        return Err(ApiError::field(
            "frames",
            format!("{frames} recorded; at most {MAX_SOLVE_FRAMES} are solved"),
        ));
    }
    // The document and its version come from one read: the proposal records what it saw.
    let current = state
        .store
        .get_map(map)
        .await?
        .ok_or_else(|| ApiError::not_found("map", map))?;
    let rows = state.store.survey_frames(&id).await?;
    let outcome = tokio::task::spawn_blocking(move || estimate(&current, &r, &rows))
        .await
        .map_err(|e| ApiError::Internal(e.into()))?;
    let (status, result, error) = match outcome {
        Ok(view) => (
            "solved",
            Some(serde_json::to_string(&view).map_err(|e| ApiError::Internal(e.into()))?),
            None,
        ),
        Err(why) => ("failed", None, Some(why)),
    };
    tracing::info!(map = %map, survey = %id, status, error = error.as_deref().unwrap_or(""), "survey solved");
    state
        .store
        .finish_survey(&id, status, result.as_deref(), error.as_deref())
        .await
        .map_err(super::maps::store_error)
}

/// Ends the recording of survey `r` everywhere and waits for its frames: this server's (already
/// handed to the writer) and those other servers still hold (see `cluster::surveys`).
async fn stop_recording(state: &AppState, r: &SurveyRecord) -> Result<(), ApiError> {
    state.fleet.surveys().end(&r.id);
    // Another solve may have stopped it first (or an earlier one failed): wait all the same.
    if matches!(r.status.as_str(), "recording" | "solving") {
        state.store.stop_recording(&r.id).await?;
        let missing = state.cluster.wait_for_survey_frames(&r.id).await?;
        if !missing.is_empty() {
            tracing::warn!(survey = %r.id, servers = ?missing, "solving without the frames these servers may still hold: they did not answer in time");
        }
    }
    if !state.fleet.surveys().flush().await {
        return Err(ApiError::StorageUnavailable(
            "this server's survey frames could not be stored yet; solve again".into(),
        ));
    }
    Ok(())
}

/// Runs the estimator over a survey's rows against the map as `current` holds it: the proposal
/// (recording the map version it saw), or why there is none — no frames, a reference deleted
/// from the map, or references given of which none was found.
fn estimate(
    current: &MapRecord,
    r: &SurveyRecord,
    rows: &[crate::store::SurveyFrameRow],
) -> Result<SurveyResultView, String> {
    let t = Instant::now();
    let doc = &current.doc;
    let missing = checks::missing_references(&r.reference_ids, doc);
    if !missing.is_empty() {
        let verb = if missing.len() == 1 { "is" } else { "are" };
        return Err(format!(
            "reference {} {verb} no longer a landmark of map `{}`; start a new survey with \
             references the map holds",
            checks::quoted(&missing),
            doc.id
        ));
    }
    let all = survey_result::map_landmarks(doc);
    let references: Vec<_> = all
        .into_iter()
        .filter(|l| r.reference_ids.contains(&l.id))
        .collect();
    let (frames, robots) = survey_result::frames(rows, doc);
    if frames.is_empty() {
        return Err(
            "no frames were recorded: drive a robot on the map while the survey records".into(),
        );
    }
    let params = survey_result::params(doc, &references, r.ceiling_height_m);
    let survey = asterism_localize::survey::survey(&frames, &[None], &references, &params)
        .map_err(|e| e.to_string())?;
    let mut view = survey_result::proposal(
        doc,
        &survey,
        &references,
        &robots,
        t.elapsed().as_secs_f64(),
    );
    if let Some(why) = checks::unanchored(&r.reference_ids, &view.anchored_to) {
        return Err(why);
    }
    view.map_version = Some(current.version);
    for d in checks::duplicates(&view.map, doc, params.shape_tolerance_m) {
        tracing::warn!(survey = %r.id, duplicate = %d, "the proposal adds a look-alike landmark; apply will refuse it");
    }
    if !view.unplaced_robots.is_empty() {
        tracing::warn!(
            survey = %r.id,
            unplaced = %view.unplaced_robots.join(", "),
            "robots never saw a whole landmark of the map the others built; their frames are left out"
        );
    }
    Ok(view)
}
