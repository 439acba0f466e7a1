//! Live pose streams: `GET /v1/poses/stream` (Server-Sent Events) and `GET /v1/poses/ws`
//! (WebSocket) for all robots, one robot or one map, with an optional per-subscriber pose rate.
//! Events: `pose`, `status`, `place`, `connection`, each with the robot id and the event id (SSE
//! `id`), and `map_health` when a map's died, moved or appeared landmarks change (a map's event:
//! streams of one robot do not carry it); `Last-Event-ID` replays the events still in memory. A subscriber that falls behind is dropped after a final `dropped`
//! event that says why; no subscriber ever slows the filters. A stream lasts no longer than the
//! API key that opened it (directly or through a stream token): deleting the key ends it with a
//! `dropped` event of reason `key_deleted`.

use std::collections::HashMap;
use std::convert::Infallible;
use std::sync::Arc;
use std::time::Duration;

use axum::extract::rejection::QueryRejection;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Query, State};
use axum::http::HeaderMap;
use axum::response::sse::{KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use tokio::sync::mpsc;
use tokio_stream::StreamExt;
use tokio_stream::wrappers::ReceiverStream;

use super::{AppState, present};
use crate::error::{ApiError, ErrorBody};
use crate::fleet::Event;
use asterism_model::map;

mod forward;

use forward::{Forwarder, Grant, Out};

/// SSE events buffered per subscriber before the network; beyond them it lags in the hub.
const SUBSCRIBER_BUFFER: usize = 64;

/// `?robot=&map=&max_hz=`; values arrive as text so errors name the parameter.
#[derive(Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub(super) struct StreamQuery {
    /// Only this robot's events.
    robot: Option<String>,
    /// Only the events of robots on this map.
    map: Option<String>,
    /// Most pose events per second per robot, in (0, 1000] Hz (other events always pass).
    #[param(value_type = Option<f64>)]
    max_hz: Option<String>,
    /// A stream token (for clients that cannot send an `Authorization` header).
    token: Option<String>,
    /// The event to resume after, for clients that cannot send `Last-Event-ID`.
    #[param(value_type = Option<u64>)]
    last_event_id: Option<String>,
}

/// What one subscriber wants.
struct Filter {
    robot: Option<String>,
    map: Option<String>,
    /// Least time between two pose events of one robot.
    min_interval: Option<Duration>,
}

impl Filter {
    fn check(q: &StreamQuery) -> Result<Self, ApiError> {
        let robot = present(&q.robot).map(str::to_owned);
        let map = present(&q.map).map(str::to_owned);
        for (field, v) in [("robot", &robot), ("map", &map)] {
            if let Some(id) = v {
                map::check_id(field, id).map_err(|e| ApiError::Validation(vec![e]))?;
            }
        }
        let min_interval = match present(&q.max_hz) {
            None => None,
            Some(v) => match v.parse::<f64>() {
                Ok(hz) if hz > 0.0 && hz <= 1000.0 => Some(Duration::from_secs_f64(1.0 / hz)),
                _ => return Err(ApiError::field("max_hz", "must be a rate in (0, 1000] Hz")),
            },
        };
        Ok(Self {
            robot,
            map,
            min_interval,
        })
    }

    /// Whether the subscriber wants `e`; a map's event (no robot id) never passes a robot filter.
    fn wants(&self, e: &Event) -> bool {
        self.robot.as_deref().is_none_or(|r| r == &*e.robot_id)
            && self.map.as_deref().is_none_or(|m| m == &*e.map_id)
    }
}

/// Server-Sent Events: `pose`, `status`, `place` and `connection` events, each with the robot id
/// and a growing event id; `map_health` (`map_id`, `version`, counts of `ok` and `unobserved`
/// landmarks, the ids that `died` and `moved`, the number `appeared`) when those change; `gap` (events missed on resume) and `dropped` (the last word to a
/// subscriber that fell behind, with the reason). `Last-Event-ID` replays what is still held.
#[utoipa::path(get, path = "/v1/poses/stream", tag = "streams", operation_id = "pose_stream",
    params(StreamQuery,
        ("Last-Event-ID" = Option<u64>, Header, description = "Resume after this event id")),
    security((), ("api_key" = [])),
    responses((status = 200, description = "An endless event stream", body = String,
        content_type = "text/event-stream")))]
pub(super) async fn stream(
    State(state): State<AppState>,
    headers: HeaderMap,
    query: Result<Query<StreamQuery>, QueryRejection>,
) -> Result<Response, ApiError> {
    let rx = open(&state, &headers, query)?;
    let events = ReceiverStream::new(rx).map(|o| Ok::<_, Infallible>(o.into_sse()));
    Ok(Sse::new(events)
        .keep_alive(KeepAlive::default())
        .into_response())
}

/// `GET /v1/poses/ws`: the same events over a WebSocket, one JSON text message each:
/// `{"event": "pose", "id": 17, "data": {…}}`. Resume with `last_event_id=` (or the
/// `Last-Event-ID` header).
#[utoipa::path(get, path = "/v1/poses/ws", tag = "streams", operation_id = "pose_websocket",
    params(StreamQuery,
        ("Last-Event-ID" = Option<u64>, Header, description = "Resume after this event id")),
    security((), ("api_key" = [])),
    responses(
        (status = 101, description = "Switched to the WebSocket protocol"),
        (status = 400, description = "Not a WebSocket upgrade request", body = ErrorBody),
        (status = 426, description = "The connection cannot be upgraded", body = ErrorBody),
    ))]
pub(super) async fn websocket(
    State(state): State<AppState>,
    headers: HeaderMap,
    query: Result<Query<StreamQuery>, QueryRejection>,
    upgrade: WebSocketUpgrade,
) -> Result<Response, ApiError> {
    let rx = open(&state, &headers, query)?;
    Ok(upgrade.on_upgrade(move |socket| pump(socket, rx)))
}

/// Sends the subscriber's events until either side ends, then closes the socket; a ping every
/// 15 s keeps a quiet stream alive (as the SSE stream's keep-alive comments do).
async fn pump(mut socket: WebSocket, mut rx: mpsc::Receiver<Out>) {
    let mut ping = tokio::time::interval(std::time::Duration::from_secs(15));
    ping.tick().await;
    loop {
        let message = tokio::select! {
            o = rx.recv() => match o {
                Some(o) => {
                    // The data is already JSON: splice it in rather than quoting it.
                    let id = o.id.map_or_else(|| "null".to_owned(), |i| i.to_string());
                    let text = format!(r#"{{"event":"{}","id":{id},"data":{}}}"#, o.name, o.data);
                    Message::Text(text.into())
                }
                None => break,
            },
            _ = ping.tick() => Message::Ping(Default::default()),
        };
        if socket.send(message).await.is_err() {
            return; // the client went away
        }
    }
    let _ = socket.send(Message::Close(None)).await;
}

/// Checks the caller and the query, and starts the subscriber's forwarder.
fn open(
    state: &AppState,
    headers: &HeaderMap,
    query: Result<Query<StreamQuery>, QueryRejection>,
) -> Result<mpsc::Receiver<Out>, ApiError> {
    // A malformed query is only explained to a caller with a key.
    let Query(q) = match query {
        Ok(q) => q,
        Err(e) => {
            authorize(state, headers, None)?;
            return Err(ApiError::field("query", e.body_text()));
        }
    };
    let key_hash = authorize(state, headers, q.token.as_deref())?;
    let filter = Filter::check(&q)?;
    let after = last_event_id(headers, &q)?;
    let subscription = state.fleet.events().subscribe(after);
    let (tx, rx) = mpsc::channel::<Out>(SUBSCRIBER_BUFFER);
    let forward = Forwarder {
        filter,
        policy: state.fleet.config().status_policy(),
        clock: state.fleet.clock().clone(),
        last_pose: HashMap::new(),
        tx,
        grant: Grant::new(state.keys.clone(), key_hash),
    };
    let (subscribers, closed) = (
        state.fleet.metrics().stream_subscribers.clone(),
        state.fleet.events().closed(),
    );
    subscribers.inc();
    tokio::spawn(async move {
        forward.run(subscription, closed).await;
        subscribers.dec();
    });
    Ok(rx)
}

/// The event to resume after: the `Last-Event-ID` header, else `last_event_id=`.
fn last_event_id(headers: &HeaderMap, q: &StreamQuery) -> Result<Option<u64>, ApiError> {
    let (field, value) = match headers.get("last-event-id") {
        Some(v) => (
            "Last-Event-ID",
            v.to_str()
                .map_err(|_| ApiError::field("Last-Event-ID", "must be ASCII"))?
                .to_owned(),
        ),
        None => match q.last_event_id.as_deref().filter(|v| !v.is_empty()) {
            Some(v) => ("last_event_id", v.to_owned()),
            None => return Ok(None),
        },
    };
    value
        .trim()
        .parse::<u64>()
        .map(Some)
        .map_err(|_| ApiError::field(field, "must be the id of an earlier event"))
}

/// Any API key in the `Authorization` header, or a live stream token in `token`: the hash of
/// the key the stream then belongs to (a token's is the key that minted it).
fn authorize(
    state: &AppState,
    headers: &HeaderMap,
    token: Option<&str>,
) -> Result<Arc<str>, ApiError> {
    let now = state.fleet.clock().now_ns();
    if let Some(holder) = token.and_then(|t| state.stream_tokens.holder(t, now)) {
        return Ok(holder);
    }
    super::auth::bearer_key(headers)
        .and_then(|k| state.keys.identify(k))
        .map(|(hash, _)| hash.into())
        .ok_or(ApiError::Unauthorized)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_parameters_name_the_field() {
        let q = |robot: &str, hz: &str| StreamQuery {
            robot: Some(robot.into()),
            map: None,
            max_hz: Some(hz.into()),
            token: None,
            last_event_id: None,
        };
        assert!(Filter::check(&q("rb-1", "10")).is_ok());
        for (query, field) in [
            (q("rb 1", ""), "robot"),
            (q("rb-1", "0"), "max_hz"),
            (q("rb-1", "fast"), "max_hz"),
        ] {
            match Filter::check(&query) {
                Err(ApiError::Validation(e)) => assert_eq!(e[0].field, field),
                Err(other) => panic!("{other}"),
                Ok(_) => panic!("{field} accepted"),
            }
        }
    }
}
