//! The fleet's events for live streams: every published pose, status change, place change and
//! connection change, each with the robot's id and an id that grows by one per event. Producers
//! never wait: events go to a bounded broadcast channel (a subscriber that falls behind is told
//! it lagged) and to a ring of the latest events, which a reconnecting subscriber replays from.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex, OnceLock};

use tokio::sync::{broadcast, watch};

use super::connection::Connection;
use super::health_book::HealthSummary;
use super::snapshot::PoseSnapshot;

/// What happened.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EventKind {
    /// A new pose was published.
    Pose,
    /// The tracking status changed.
    Status,
    /// The recognized place (or its status) changed.
    Place,
    /// The edge link's connection state changed.
    Connection,
    /// A map's died, moved or appeared landmarks changed (no robot's own event).
    MapHealth,
}

impl EventKind {
    /// The SSE event name.
    pub fn as_str(self) -> &'static str {
        match self {
            EventKind::Pose => "pose",
            EventKind::Status => "status",
            EventKind::Place => "place",
            EventKind::Connection => "connection",
            EventKind::MapHealth => "map_health",
        }
    }
}

/// The state an event reports.
#[derive(Debug, Clone)]
pub enum EventBody {
    /// The robot's pose snapshot (pose, status and place events), the one REST reads too.
    Pose(Arc<PoseSnapshot>),
    /// The robot's connection.
    Connection(Connection),
    /// A map's health summary.
    MapHealth(Arc<HealthSummary>),
}

/// One event.
#[derive(Debug, Clone)]
pub struct Event {
    /// Grows by one per event, from 1.
    pub id: u64,
    /// The robot; empty for a map's event ([`EventKind::MapHealth`]).
    pub robot_id: Arc<str>,
    /// The robot's map.
    pub map_id: Arc<str>,
    /// What happened.
    pub kind: EventKind,
    /// The state it reports.
    pub body: EventBody,
    /// The event's JSON as the streams send it, made once by the first subscriber that sends
    /// it and shared by the others.
    pub rendered: OnceLock<Arc<str>>,
}

/// A new subscriber's start: what it can replay, what it cannot, and the live events.
pub struct Subscription {
    /// The kept events after the subscriber's last one, oldest first.
    pub replay: Vec<Arc<Event>>,
    /// Events after the subscriber's last one that are no longer kept.
    pub missed: u64,
    /// Every event from now on.
    pub live: broadcast::Receiver<Arc<Event>>,
}

struct Ring {
    next_id: u64,
    recent: VecDeque<Arc<Event>>,
}

/// The fan-out point of the fleet's events.
pub struct EventHub {
    ring: Mutex<Ring>,
    capacity: usize,
    tx: broadcast::Sender<Arc<Event>>,
    closed: watch::Sender<bool>,
}

impl EventHub {
    /// A hub that keeps the latest `capacity` events (≥ 1) for replay and lets a subscriber fall
    /// that far behind before it lags.
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Self {
            ring: Mutex::new(Ring {
                next_id: 1,
                recent: VecDeque::with_capacity(capacity),
            }),
            capacity,
            tx: broadcast::channel(capacity).0,
            closed: watch::channel(false).0,
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Ring> {
        self.ring.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Publishes an event; returns its id. Never waits.
    pub fn publish(
        &self,
        robot_id: &Arc<str>,
        map_id: &Arc<str>,
        kind: EventKind,
        body: EventBody,
    ) -> u64 {
        let mut ring = self.lock();
        let id = ring.next_id;
        ring.next_id += 1;
        let event = Arc::new(Event {
            id,
            robot_id: robot_id.clone(),
            map_id: map_id.clone(),
            kind,
            body,
            rendered: OnceLock::new(),
        });
        if ring.recent.len() == self.capacity {
            ring.recent.pop_front();
        }
        ring.recent.push_back(event.clone());
        // No subscriber is fine.
        let _ = self.tx.send(event);
        id
    }

    /// A subscription: the kept events after `after` (none without it), then every new one. Taken
    /// under the ring's lock, so nothing is missed or repeated between the two.
    pub fn subscribe(&self, after: Option<u64>) -> Subscription {
        let ring = self.lock();
        let (replay, missed) = match after {
            Some(a) => {
                let replay: Vec<Arc<Event>> =
                    ring.recent.iter().filter(|e| e.id > a).cloned().collect();
                // Events after `a` that are no longer kept.
                let first_kept = replay.first().map_or(ring.next_id, |e| e.id);
                (replay, first_kept.saturating_sub(a.saturating_add(1)))
            }
            None => (Vec::new(), 0),
        };
        Subscription {
            replay,
            missed,
            live: self.tx.subscribe(),
        }
    }

    /// Ends every subscription (the server is stopping).
    pub fn close(&self) {
        self.closed.send_replace(true);
    }

    /// Becomes true when the hub closes.
    pub fn closed(&self) -> watch::Receiver<bool> {
        self.closed.subscribe()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn body() -> EventBody {
        EventBody::Connection(Connection::default())
    }

    #[test]
    fn ids_grow_and_replay_starts_after_the_given_id() {
        let hub = EventHub::new(3);
        let (r, m): (Arc<str>, Arc<str>) = ("rb".into(), "map".into());
        for _ in 0..5 {
            hub.publish(&r, &m, EventKind::Connection, body());
        }
        let s = hub.subscribe(Some(2));
        assert_eq!(s.replay.iter().map(|e| e.id).collect::<Vec<_>>(), [3, 4, 5]);
        assert_eq!(s.missed, 0);
        let s = hub.subscribe(Some(0));
        assert_eq!(s.replay.len(), 3, "only the latest `capacity` are kept");
        assert_eq!(s.missed, 2, "events 1 and 2 are gone");
        assert_eq!(hub.subscribe(Some(5)).missed, 0, "up to date");
        assert!(hub.subscribe(None).replay.is_empty());
    }

    #[tokio::test]
    async fn a_subscriber_gets_new_events_and_a_slow_one_lags() {
        let hub = EventHub::new(2);
        let (r, m): (Arc<str>, Arc<str>) = ("rb".into(), "map".into());
        let mut live = hub.subscribe(None).live;
        hub.publish(&r, &m, EventKind::Pose, body());
        assert_eq!(live.recv().await.unwrap().id, 1);
        for _ in 0..5 {
            hub.publish(&r, &m, EventKind::Pose, body());
        }
        assert!(matches!(
            live.recv().await,
            Err(broadcast::error::RecvError::Lagged(3))
        ));
    }
}
