//! A robot's pose history: `GET /v1/robots/{id}/trajectory` answers pages of JSON with a cursor
//! for the next one, or streams a whole time range as NDJSON or CSV without the page-size cap.

use axum::Json;
use axum::body::{Body, Bytes};
use axum::extract::rejection::QueryRejection;
use axum::extract::{Path, Query, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use time::OffsetDateTime;
use time::format_description::well_known::Rfc3339;
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;

use super::robots::find;
use super::{AppState, present};
use crate::clock::rfc3339;
use crate::error::ApiError;
use crate::store::{HistoryCursor, Store, StoredPose};

/// Rows read from the database per chunk of an export.
const EXPORT_CHUNK: u32 = 1000;
/// Chunks an export buffers ahead of a slow client.
const EXPORT_BUFFER: usize = 4;

/// Query of a trajectory request; every value arrives as text so errors can name the parameter,
/// and an empty value counts as absent.
#[derive(Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub(super) struct TrajectoryQuery {
    /// Earliest capture time, RFC 3339 (default: the beginning).
    since: Option<String>,
    /// Latest capture time, RFC 3339 (default: now and beyond).
    until: Option<String>,
    /// Poses per JSON page, 1 to `limits.max_trajectory_rows` (default 1000; JSON only).
    #[param(value_type = Option<u32>, minimum = 1)]
    limit: Option<String>,
    /// The `next_cursor` of the previous page.
    cursor: Option<String>,
    /// `json` (pages, the default), `ndjson` or `csv` (the whole range, streamed).
    format: Option<String>,
}

/// One page of a robot's pose history.
#[derive(serde::Serialize, utoipa::ToSchema)]
pub(super) struct TrajectoryPage {
    /// Robot id.
    robot_id: String,
    /// The poses, oldest first.
    poses: Vec<HistoryRow>,
    /// Pass as `cursor=` for the next page; null on the last page.
    next_cursor: Option<String>,
}

/// One stored pose of the history (also one NDJSON line of an export).
#[derive(serde::Serialize, utoipa::ToSchema)]
pub(super) struct HistoryRow {
    /// Capture time the pose is valid at, RFC 3339.
    stamp: Option<String>,
    /// Map the pose is in.
    map_id: String,
    /// Map-frame x, metres.
    x: f64,
    /// Map-frame y, metres.
    y: f64,
    /// Heading, radians.
    theta: f64,
    /// Covariance over (x, y, θ), 3×3 row-major (m², m·rad, rad²).
    covariance: [f64; 9],
    /// Status when it was stored (`tracking`, …).
    status: String,
}

/// How the history is answered.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Format {
    /// One JSON page with `next_cursor`.
    Json,
    /// One JSON object per line, the whole range.
    Ndjson,
    /// A header line and one row per pose, the whole range.
    Csv,
}

/// The checked request.
struct Request {
    since: i64,
    until: i64,
    after: Option<HistoryCursor>,
    format: Format,
    limit: u32,
}

/// A robot's pose history: JSON pages with a cursor, or the whole range as NDJSON or CSV.
#[utoipa::path(get, path = "/robots/{id}/trajectory", tag = "robots", operation_id = "robot_trajectory",
    params(("id" = String, Path, description = "Robot id"), TrajectoryQuery),
    responses((status = 200, description = "A page (JSON), or the whole range (NDJSON, CSV)",
        content((TrajectoryPage = "application/json"), (HistoryRow = "application/x-ndjson"),
            (String = "text/csv")))))]
pub(super) async fn trajectory(
    State(state): State<AppState>,
    Path(id): Path<String>,
    query: Result<Query<TrajectoryQuery>, QueryRejection>,
) -> Result<Response, ApiError> {
    find(&state, &id)?;
    let Query(q) = query.map_err(|e| ApiError::field("query", e.body_text()))?; // unknown parameters
    let r = check(&q, state.limits.max_trajectory_rows)?;
    if r.format == Format::Json {
        return Ok(page(&state.store, &id, &r).await?.into_response());
    }
    Ok(export(state.store.clone(), id, r))
}

fn check(q: &TrajectoryQuery, max: u32) -> Result<Request, ApiError> {
    let since = parse_time("since", &q.since, 0)?;
    let until = parse_time("until", &q.until, i64::MAX)?;
    if until < since {
        return Err(ApiError::field("until", "must not be before `since`"));
    }
    let format = match present(&q.format) {
        None | Some("json") => Format::Json,
        Some("ndjson") => Format::Ndjson,
        Some("csv") => Format::Csv,
        Some(_) => {
            return Err(ApiError::field(
                "format",
                "must be `json`, `ndjson` or `csv`",
            ));
        }
    };
    let after = match present(&q.cursor) {
        None => None,
        Some(c) => Some(HistoryCursor::decode(c).ok_or_else(|| {
            ApiError::field("cursor", "must be a `next_cursor` from an earlier page")
        })?),
    };
    let limit = match (present(&q.limit), format) {
        (None, _) => 1000.min(max),
        (Some(_), Format::Ndjson | Format::Csv) => {
            return Err(ApiError::field(
                "limit",
                "applies to JSON pages; ndjson and csv stream the whole range",
            ));
        }
        (Some(v), Format::Json) => v.parse::<u32>().unwrap_or(0),
    };
    if limit == 0 || limit > max {
        return Err(ApiError::field("limit", format!("must be in 1..={max}")));
    }
    Ok(Request {
        since,
        until,
        after,
        format,
        limit,
    })
}

/// One JSON page; `next_cursor` is null on the last page.
async fn page(store: &Store, id: &str, r: &Request) -> Result<Json<TrajectoryPage>, ApiError> {
    // One row more than the page says whether another page follows.
    let mut rows = store
        .trajectory_page(id, r.since, r.until, r.after, r.limit + 1)
        .await?;
    let more = rows.len() > r.limit as usize;
    rows.truncate(r.limit as usize);
    let next = more.then(|| rows.last().map(|(c, _)| c.encode())).flatten();
    Ok(Json(TrajectoryPage {
        robot_id: id.to_owned(),
        poses: rows.iter().map(|(_, p)| row(p)).collect(),
        next_cursor: next,
    }))
}

/// Streams the whole range, reading it from the database chunk by chunk while the client
/// receives; a database error ends the stream early (logged).
fn export(store: Store, id: String, r: Request) -> Response {
    let (tx, rx) = mpsc::channel::<Result<Bytes, std::io::Error>>(EXPORT_BUFFER);
    let format = r.format;
    tokio::spawn(async move {
        if format == Format::Csv {
            let header = "stamp,map_id,x,y,theta,status,covariance\n";
            if tx
                .send(Ok(Bytes::from_static(header.as_bytes())))
                .await
                .is_err()
            {
                return;
            }
        }
        let mut after = r.after;
        loop {
            let rows = match store
                .trajectory_page(&id, r.since, r.until, after, EXPORT_CHUNK)
                .await
            {
                Ok(rows) => rows,
                Err(e) => {
                    tracing::error!(robot = %id, error = %e, "trajectory export stopped");
                    let _ = tx.send(Err(std::io::Error::other(e))).await;
                    return;
                }
            };
            let mut chunk = String::new();
            for (_, p) in &rows {
                chunk.push_str(&line(p, format));
            }
            if !chunk.is_empty() && tx.send(Ok(Bytes::from(chunk))).await.is_err() {
                return; // the client went away
            }
            match rows.last() {
                Some((c, _)) if rows.len() == EXPORT_CHUNK as usize => after = Some(*c),
                _ => return,
            }
        }
    });
    let content_type = match format {
        Format::Csv => "text/csv; charset=utf-8",
        _ => "application/x-ndjson",
    };
    (
        [(header::CONTENT_TYPE, content_type)],
        Body::from_stream(ReceiverStream::new(rx)),
    )
        .into_response()
}

/// A history row as served.
fn row(p: &StoredPose) -> HistoryRow {
    HistoryRow {
        stamp: rfc3339(p.stamp_ns),
        map_id: p.map_id.clone(),
        x: p.x,
        y: p.y,
        theta: p.theta,
        covariance: p.covariance,
        status: p.status.clone(),
    }
}

/// A history row as one line of `format` (NDJSON or CSV; the covariance is 9 values separated by
/// spaces in CSV).
fn line(p: &StoredPose, format: Format) -> String {
    match format {
        Format::Csv => {
            let cov: Vec<String> = p.covariance.iter().map(|v| v.to_string()).collect();
            format!(
                "{},{},{},{},{},{},{}\n",
                rfc3339(p.stamp_ns).unwrap_or_default(),
                p.map_id,
                p.x,
                p.y,
                p.theta,
                p.status,
                cov.join(" ")
            )
        }
        _ => match serde_json::to_string(&row(p)) {
            Ok(json) => json + "\n",
            Err(e) => {
                tracing::error!(error = %e, "could not write a history row");
                String::new()
            }
        },
    }
}

fn parse_time(field: &str, v: &Option<String>, default: i64) -> Result<i64, ApiError> {
    let Some(s) = present(v) else {
        return Ok(default);
    };
    let t = OffsetDateTime::parse(s, &Rfc3339).map_err(|_| {
        ApiError::field(field, "must be an RFC 3339 time, e.g. 2026-12-13T10:00:00Z")
    })?;
    i64::try_from(t.unix_timestamp_nanos()).map_err(|_| ApiError::field(field, "is out of range"))
}
