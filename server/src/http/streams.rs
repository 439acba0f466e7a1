//! Live pose streams: `GET /v1/poses/stream` (Server-Sent Events) and `GET /v1/poses/ws`
//! (WebSocket) for all robots, one robot or one map, with an optional per-subscriber pose rate.
//! Events: `pose`, `status`, `place`, `connection`, each with the robot id and the event id (SSE
//! `id`), and `map_health` when a map's died, moved or appeared landmarks change (a map's event:
//! streams of one robot do not carry it); `Last-Event-ID` replays the events still in memory. A subscriber that falls behind is dropped after a final `dropped`
//! event that says why; no subscriber ever slows the filters.

use std::collections::HashMap;
use std::convert::Infallible;
use std::sync::Arc;
use std::time::Duration;

use axum::extract::rejection::QueryRejection;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Query, State};
use axum::http::HeaderMap;
use axum::response::sse::{Event as SseEvent, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use tokio::sync::{broadcast, mpsc};
use tokio::time::Instant;
use tokio_stream::StreamExt;
use tokio_stream::wrappers::ReceiverStream;

use super::robots::ConnectionView;
use super::{AppState, present};
use crate::error::{ApiError, ErrorBody};
use crate::filter::StatusPolicy;
use crate::fleet::{Event, EventBody, EventKind, Subscription};
use asterism_model::map;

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
    authorize(state, headers, q.token.as_deref())?;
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

/// Any API key in the `Authorization` header, or a live stream token in `token`.
fn authorize(state: &AppState, headers: &HeaderMap, token: Option<&str>) -> Result<(), ApiError> {
    let now = state.fleet.clock().now_ns();
    if token.is_some_and(|t| state.stream_tokens.valid(t, now)) {
        return Ok(());
    }
    super::auth::require_any_key(state, headers)
}

/// One event on its way to a subscriber: SSE event name, id (none for `dropped`) and JSON data.
#[derive(Debug, Clone, PartialEq)]
struct Out {
    name: &'static str,
    id: Option<u64>,
    data: Arc<str>,
}

impl Out {
    fn into_sse(self) -> SseEvent {
        let event = SseEvent::default().event(self.name).data(&*self.data);
        match self.id {
            Some(id) => event.id(id.to_string()),
            None => event,
        }
    }
}

/// One subscriber's task: filters, throttles and formats events into its SSE channel.
struct Forwarder {
    filter: Filter,
    policy: StatusPolicy,
    clock: Arc<dyn crate::clock::Clock>,
    /// When the last pose event of each robot went out.
    last_pose: HashMap<Arc<str>, Instant>,
    tx: mpsc::Sender<Out>,
}

impl Forwarder {
    async fn run(
        mut self,
        subscription: Subscription,
        mut closed: tokio::sync::watch::Receiver<bool>,
    ) {
        let Subscription {
            replay,
            missed,
            mut live,
        } = subscription;
        if missed > 0 && !self.gap(missed).await {
            return;
        }
        for e in replay {
            if !self.forward(&e).await {
                return;
            }
        }
        loop {
            let e = tokio::select! {
                e = live.recv() => Some(e),
                _ = closed.wait_for(|c| *c) => None,
            };
            let Some(e) = e else {
                self.last_word("server_stopping", "the server is stopping")
                    .await;
                return;
            };
            match e {
                Ok(e) => {
                    if !self.forward(&e).await {
                        return; // the subscriber went away
                    }
                }
                Err(broadcast::error::RecvError::Lagged(missed)) => {
                    let why = format!(
                        "fell {missed} events behind; reconnect with Last-Event-ID to resume"
                    );
                    tracing::info!(missed, "live stream subscriber dropped: too slow");
                    self.last_word("lagged", &why).await;
                    return;
                }
                Err(broadcast::error::RecvError::Closed) => return,
            }
        }
    }

    /// Sends `e` when the filter and the rate let it through; false when the subscriber is gone.
    async fn forward(&mut self, e: &Event) -> bool {
        if !self.filter.wants(e) || !self.due(e) {
            return true;
        }
        // Rendered once per event, whichever subscriber comes first.
        let data = e.rendered.get_or_init(|| self.data(e).to_string().into());
        let out = Out {
            name: e.kind.as_str(),
            id: Some(e.id),
            data: data.clone(),
        };
        self.tx.send(out).await.is_ok()
    }

    /// Whether a pose event of this robot is due under `max_hz` (other kinds always are).
    fn due(&mut self, e: &Event) -> bool {
        let (EventKind::Pose, Some(min)) = (e.kind, self.filter.min_interval) else {
            return true;
        };
        let now = Instant::now();
        match self.last_pose.get(&e.robot_id) {
            Some(t) if now.duration_since(*t) < min => false,
            _ => {
                self.last_pose.insert(e.robot_id.clone(), now);
                true
            }
        }
    }

    fn data(&self, e: &Event) -> serde_json::Value {
        let robot = &*e.robot_id;
        match &e.body {
            EventBody::Pose(s) => {
                let view = super::PoseView::new(robot, s, &self.policy, self.clock.now_ns());
                match e.kind {
                    EventKind::Status => serde_json::json!({
                        "robot_id": robot, "status": view.status, "stamp": view.stamp,
                    }),
                    EventKind::Place => {
                        serde_json::json!({ "robot_id": robot, "place": view.place })
                    }
                    // The REST pose, whose `seq` orders it.
                    _ => serde_json::to_value(&view).unwrap_or_default(),
                }
            }
            EventBody::Connection(c) => serde_json::json!({
                "robot_id": robot, "connection": ConnectionView::new(c.clone()),
            }),
            EventBody::MapHealth(h) => serde_json::json!({
                "map_id": &*e.map_id, "version": h.version, "ok": h.ok,
                "unobserved": h.unobserved, "died": h.died, "moved": h.moved,
                "appeared": h.appeared,
            }),
        }
    }

    /// Tells a resuming subscriber that `missed` events after its last one are no longer kept;
    /// false when the subscriber is gone.
    async fn gap(&self, missed: u64) -> bool {
        let data = serde_json::json!({
            "missed": missed,
            "message": format!("{missed} events after Last-Event-ID are no longer kept; read the current state over REST"),
        });
        let out = Out {
            name: "gap",
            id: None,
            data: data.to_string().into(),
        };
        self.tx.send(out).await.is_ok()
    }

    /// The final event of a dropped subscription; not waited on for long.
    async fn last_word(&self, reason: &str, message: &str) {
        let out = Out {
            name: "dropped",
            id: None,
            data: serde_json::json!({ "reason": reason, "message": message })
                .to_string()
                .into(),
        };
        let _ = tokio::time::timeout(Duration::from_secs(1), self.tx.send(out)).await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::ManualClock;
    use crate::fleet::{Connection, EventHub};

    fn forwarder(filter: Filter, tx: mpsc::Sender<Out>) -> Forwarder {
        Forwarder {
            filter,
            policy: StatusPolicy::default(),
            clock: Arc::new(ManualClock::new(0)),
            last_pose: HashMap::new(),
            tx,
        }
    }

    fn json(o: &Out) -> serde_json::Value {
        serde_json::from_str(&o.data).unwrap()
    }

    fn all() -> Filter {
        Filter {
            robot: None,
            map: None,
            min_interval: None,
        }
    }

    fn publish(hub: &EventHub, robot: &str, n: usize) {
        let (r, m): (Arc<str>, Arc<str>) = (robot.into(), "hall".into());
        for _ in 0..n {
            let body = EventBody::Connection(Connection::default());
            hub.publish(&r, &m, EventKind::Connection, body);
        }
    }

    #[tokio::test]
    async fn a_stalled_subscriber_is_dropped_with_a_reason_and_the_hub_never_waits() {
        let hub = EventHub::new(4);
        let subscription = hub.subscribe(None);
        let (tx, mut rx) = mpsc::channel(1);
        let task = tokio::spawn(forwarder(all(), tx).run(subscription, hub.closed()));
        // The subscriber reads nothing while 50 events go out: publishing never blocks.
        publish(&hub, "rb", 50);
        let mut got = Vec::new();
        while let Some(o) = rx.recv().await {
            got.push(o);
        }
        task.await.unwrap();
        let last = got.last().unwrap();
        assert_eq!(last.name, "dropped");
        assert_eq!(json(last)["reason"], "lagged");
        assert!(got.len() < 50, "{} events", got.len());
    }

    #[tokio::test]
    async fn the_filter_keeps_one_robot_and_closing_ends_the_stream() {
        let hub = EventHub::new(16);
        let subscription = hub.subscribe(None);
        let (tx, mut rx) = mpsc::channel(16);
        let only = Filter {
            robot: Some("rb-2".into()),
            ..all()
        };
        let task = tokio::spawn(forwarder(only, tx).run(subscription, hub.closed()));
        publish(&hub, "rb-1", 2);
        publish(&hub, "rb-2", 1);
        let o = rx.recv().await.unwrap();
        assert_eq!(
            (o.name, o.id, json(&o)["robot_id"].clone()),
            ("connection", Some(3), serde_json::json!("rb-2"))
        );
        hub.close();
        let o = rx.recv().await.unwrap();
        assert_eq!(
            (o.name, json(&o)["reason"].clone()),
            ("dropped", serde_json::json!("server_stopping"))
        );
        task.await.unwrap();
    }

    #[tokio::test]
    async fn a_resume_past_the_kept_events_is_told_what_it_missed() {
        let hub = EventHub::new(2);
        publish(&hub, "rb", 5);
        let (tx, mut rx) = mpsc::channel(16);
        let task = tokio::spawn(forwarder(all(), tx).run(hub.subscribe(Some(1)), hub.closed()));
        let gap = rx.recv().await.unwrap();
        assert_eq!((gap.name, json(&gap)["missed"].as_u64()), ("gap", Some(2)));
        let ids: Vec<Option<u64>> = vec![rx.recv().await.unwrap().id, rx.recv().await.unwrap().id];
        assert_eq!(ids, [Some(4), Some(5)]);
        hub.close();
        task.await.unwrap();
    }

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
