//! One live-stream subscriber's forwarder: filters, throttles and renders the hub's events into
//! the subscriber's channel, and says why when it drops a subscriber.

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Duration;

use asterism_localize::filter::StatusPolicy;
use axum::response::sse::Event as SseEvent;
use tokio::sync::{broadcast, mpsc};
use tokio::time::Instant;

use super::Filter;
use crate::fleet::{Event, EventBody, EventKind, Subscription};
use crate::http::robots::ConnectionView;

/// One event on its way to a subscriber: SSE event name, id (none for `dropped`) and JSON data.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Out {
    pub(super) name: &'static str,
    pub(super) id: Option<u64>,
    pub(super) data: Arc<str>,
}

impl Out {
    pub(super) fn into_sse(self) -> SseEvent {
        let event = SseEvent::default().event(self.name).data(&*self.data);
        match self.id {
            Some(id) => event.id(id.to_string()),
            None => event,
        }
    }
}

/// One subscriber's task: filters, throttles and formats events into its SSE channel.
pub(super) struct Forwarder {
    pub(super) filter: Filter,
    pub(super) policy: StatusPolicy,
    pub(super) clock: Arc<dyn crate::clock::Clock>,
    /// When the last pose event of each robot went out.
    pub(super) last_pose: HashMap<Arc<str>, Instant>,
    pub(super) tx: mpsc::Sender<Out>,
    /// The API key the stream belongs to; the stream ends when it is deleted.
    pub(super) grant: Grant,
}

/// The API key a stream was opened with, and the cache that says whether it still exists.
pub(super) struct Grant {
    keys: Arc<crate::keys::KeyCache>,
    /// Changes whenever a key is removed.
    removals: tokio::sync::watch::Receiver<u64>,
    /// The hash of the key.
    key_hash: Arc<str>,
}

impl Grant {
    /// The grant of the key whose hash is `key_hash` in `keys`.
    pub(super) fn new(keys: Arc<crate::keys::KeyCache>, key_hash: Arc<str>) -> Self {
        let mut removals = keys.removals();
        // The first wait looks at once: the key may have gone since it was checked.
        removals.mark_changed();
        Self {
            keys,
            removals,
            key_hash,
        }
    }

    /// Resolves once the key is gone. The cache is looked at only when a key was removed, not
    /// for every event.
    async fn revoked(&mut self) {
        loop {
            if self.removals.changed().await.is_err() {
                // The cache is gone with the server; the stream ends through `closed`.
                return std::future::pending().await;
            }
            if !self.keys.holds(&self.key_hash) {
                return;
            }
        }
    }
}

/// Why a live stream ends before its subscriber goes: the `dropped` event's reason and message.
type Ending = (&'static str, &'static str);

/// The server is stopping.
const STOPPING: Ending = ("server_stopping", "the server is stopping");
/// The key that opened the stream was deleted.
const KEY_DELETED: Ending = (
    "key_deleted",
    "the API key that opened this stream was deleted",
);

impl Forwarder {
    /// Forwards the subscription's replay, then its live events, until the subscriber goes,
    /// falls behind or the server stops (`closed`).
    pub(super) async fn run(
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
                e = live.recv() => Ok(e),
                _ = closed.wait_for(|c| *c) => Err(STOPPING),
                () = self.grant.revoked() => Err(KEY_DELETED),
            };
            let e = match e {
                Ok(e) => e,
                Err((reason, message)) => {
                    if reason == KEY_DELETED.0 {
                        tracing::info!("live stream ended: its API key was deleted");
                    }
                    self.last_word(reason, message).await;
                    return;
                }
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
                let view = super::super::PoseView::new(robot, s, &self.policy, self.clock.now_ns());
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
        forwarder_of(filter, tx, &test_keys())
    }

    /// A cache holding the one key `ak_test` (id `test`).
    fn test_keys() -> Arc<crate::keys::KeyCache> {
        let record = crate::store::ApiKeyRecord {
            id: "test".into(),
            role: crate::store::Role::Viewer,
            key_hash: crate::secret::hash("ak_test"),
            created_ns: 0,
        };
        Arc::new(crate::keys::KeyCache::new(&[record]))
    }

    fn forwarder_of(
        filter: Filter,
        tx: mpsc::Sender<Out>,
        keys: &Arc<crate::keys::KeyCache>,
    ) -> Forwarder {
        Forwarder {
            filter,
            policy: StatusPolicy::default(),
            clock: Arc::new(ManualClock::new(0)),
            last_pose: HashMap::new(),
            tx,
            grant: Grant::new(keys.clone(), crate::secret::hash("ak_test").into()),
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

    #[tokio::test]
    async fn deleting_the_key_ends_its_stream_with_a_reason() {
        let hub = EventHub::new(16);
        let keys = test_keys();
        let (tx, mut rx) = mpsc::channel(16);
        let forward = forwarder_of(all(), tx, &keys);
        let task = tokio::spawn(forward.run(hub.subscribe(None), hub.closed()));
        publish(&hub, "rb", 1);
        assert_eq!(rx.recv().await.unwrap().name, "connection");
        keys.remove_id("test");
        let o = rx.recv().await.unwrap();
        assert_eq!(
            (o.name, json(&o)["reason"].clone()),
            ("dropped", serde_json::json!("key_deleted"))
        );
        assert!(rx.recv().await.is_none(), "the stream ends");
        task.await.unwrap();

        // A stream whose key went between its check and its start ends at once.
        let (tx, mut rx) = mpsc::channel(16);
        let late = forwarder_of(all(), tx, &keys);
        tokio::spawn(late.run(hub.subscribe(None), hub.closed()));
        let o = rx.recv().await.unwrap();
        assert_eq!(json(&o)["reason"], "key_deleted");
    }
}
