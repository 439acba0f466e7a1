//! The server's Prometheus metrics (`prometheus-client`), served at `GET /metrics` in the
//! OpenMetrics text format, which Prometheus scrapes natively. One registry per server, so two
//! servers in one process (the tests) count apart.
//!
//! Labels are bounded: refusal reasons, fix outcomes and place statuses are fixed lists, and the
//! only robot-id label (`asterism_robot_observations_total`) has one series per registered robot,
//! removed with the robot; the map-id labels of the map-health gauges have a series per loaded
//! map, rebuilt at each scrape.

use std::sync::atomic::{AtomicI64, AtomicU64};
use std::time::Duration;

use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{Histogram, exponential_buckets};
use prometheus_client::registry::{Registry, Unit};

/// A label with a fixed set of values.
#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct Reason {
    /// The value (`out_of_order`, `accepted`, …).
    pub reason: &'static str,
}

/// The robot-id label.
#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct Robot {
    /// Robot id.
    pub robot: String,
}

/// A connection-state label.
#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct State {
    /// `online`, `offline` or `connection_broken`.
    pub state: &'static str,
}

/// A map's landmarks in one health state.
#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct MapStatus {
    /// Map id.
    pub map: String,
    /// `ok`, `died`, `moved` or `unobserved`.
    pub status: &'static str,
}

/// The map-id label.
#[derive(Debug, Clone, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct MapLabel {
    /// Map id.
    pub map: String,
}

/// What a localizer counted while applying observations; the actor hands it to [`Metrics`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Tally {
    /// Landmark fixes the EKF accepted.
    pub fixes_accepted: u64,
    /// Landmark fixes gated as outliers.
    pub fixes_gated: u64,
    /// Landmark fixes rejected as unusable (singular covariance, …).
    pub fixes_rejected: u64,
    /// Single-LED points the EKF accepted.
    pub points_accepted: u64,
    /// Clusters refused because their colour signature fits several landmarks.
    pub ambiguous: u64,
    /// Frames whose landmarks disagreed, so no fix was made.
    pub inconsistent: u64,
    /// Relocalizations (consistent fixes that disagreed with the filter).
    pub relocalizations: u64,
    /// Place decisions: known, unknown, probable new place.
    pub places_known: u64,
    /// See [`Tally::places_known`].
    pub places_unknown: u64,
    /// See [`Tally::places_known`].
    pub places_new: u64,
}

/// Every metric, with the registry that serves them.
#[derive(Debug)]
pub struct Metrics {
    registry: Registry,
    /// Observations that arrived on edge links.
    pub observations_received: Counter,
    /// Observations the filter applied.
    pub observations_applied: Counter,
    /// Observations refused, by reason (`invalid_argument`, `out_of_order`, …).
    pub observations_refused: Family<Reason, Counter>,
    /// Observations applied per robot.
    pub robot_observations: Family<Robot, Counter>,
    /// Seconds from an observation's arrival to its pose's publication.
    pub publish_latency: Histogram,
    /// Landmark fixes by outcome (`accepted`, `gated`, `rejected`).
    pub fixes: Family<Reason, Counter>,
    /// Landmark clusters or frames refused rather than guessed (`ambiguous_signature`,
    /// `inconsistent_landmarks`).
    pub misidentification_refusals: Family<Reason, Counter>,
    /// Relocalizations.
    pub relocalizations: Counter,
    /// Place decisions by status.
    pub place_decisions: Family<Reason, Counter>,
    /// Robots by connection state (set at each scrape).
    pub robots: Family<State, Gauge>,
    /// Edges whose stream is online (set at each scrape).
    pub edges_connected: Gauge,
    /// Each map's landmarks by health state (set at each scrape).
    pub map_landmarks: Family<MapStatus, Gauge>,
    /// Each map's places where LEDs appeared that no landmark explains (set at each scrape).
    pub map_appeared: Family<MapLabel, Gauge>,
    /// Open live-stream subscribers (SSE and WebSocket).
    pub stream_subscribers: Gauge<i64, AtomicI64>,
    /// History batches written.
    pub history_batches: Counter,
    /// History rows written.
    pub history_rows: Counter,
    /// Seconds one history batch took to write.
    pub history_write: Histogram,
    /// History writes that failed and are retried.
    pub history_retries: Counter,
    /// Database calls that found SQLite busy or locked past its busy timeout.
    pub sqlite_busy: Counter<u64, AtomicU64>,
    /// Held by a scrape from setting the state gauges to rendering them, so two scrapes at once
    /// never render the other's half-rebuilt map gauges.
    pub scrape: std::sync::Mutex<()>,
}

/// Buckets for latencies from 50 µs to about 3.3 s.
fn latency_buckets() -> impl Iterator<Item = f64> {
    exponential_buckets(50e-6, 2.0, 17)
}

impl Default for Metrics {
    fn default() -> Self {
        Self::new()
    }
}

impl Metrics {
    /// Every metric at zero, registered.
    pub fn new() -> Self {
        let mut m = Self {
            registry: Registry::with_prefix("asterism"),
            observations_received: Counter::default(),
            observations_applied: Counter::default(),
            observations_refused: Family::default(),
            robot_observations: Family::default(),
            publish_latency: Histogram::new(latency_buckets()),
            fixes: Family::default(),
            misidentification_refusals: Family::default(),
            relocalizations: Counter::default(),
            place_decisions: Family::default(),
            robots: Family::default(),
            edges_connected: Gauge::default(),
            map_landmarks: Family::default(),
            map_appeared: Family::default(),
            stream_subscribers: Gauge::default(),
            history_batches: Counter::default(),
            history_rows: Counter::default(),
            history_write: Histogram::new(latency_buckets()),
            history_retries: Counter::default(),
            scrape: std::sync::Mutex::new(()),
            sqlite_busy: Counter::default(),
        };
        m.register();
        m
    }

    fn register(&mut self) {
        let r = &mut self.registry;
        r.register(
            "observations_received",
            "Observations that arrived on edge links",
            self.observations_received.clone(),
        );
        r.register(
            "observations_applied",
            "Observations the filter applied",
            self.observations_applied.clone(),
        );
        r.register(
            "observations_refused",
            "Observations refused, by reason",
            self.observations_refused.clone(),
        );
        r.register(
            "robot_observations",
            "Observations applied, per registered robot",
            self.robot_observations.clone(),
        );
        r.register_with_unit(
            "observation_publish_latency",
            "From an observation's arrival to its pose's publication",
            Unit::Seconds,
            self.publish_latency.clone(),
        );
        r.register(
            "landmark_fixes",
            "Landmark fixes, by outcome (accepted, gated, rejected)",
            self.fixes.clone(),
        );
        r.register(
            "misidentification_refusals",
            "Landmarks refused rather than guessed (ambiguous_signature, inconsistent_landmarks)",
            self.misidentification_refusals.clone(),
        );
        r.register(
            "relocalizations",
            "Relocalizations: consistent fixes that disagreed with the filter",
            self.relocalizations.clone(),
        );
        r.register(
            "place_decisions",
            "Place decisions, by status (known, unknown, probable_new_place)",
            self.place_decisions.clone(),
        );
        r.register(
            "robots",
            "Registered robots, by connection state",
            self.robots.clone(),
        );
        r.register(
            "edges_connected",
            "Edges whose stream is online",
            self.edges_connected.clone(),
        );
        r.register(
            "map_landmarks",
            "Landmarks of each map by health state (ok, died, moved, unobserved)",
            self.map_landmarks.clone(),
        );
        r.register(
            "map_appeared_landmarks",
            "Places of each map where LEDs appeared that no landmark explains",
            self.map_appeared.clone(),
        );
        r.register(
            "stream_subscribers",
            "Open live-stream subscribers (SSE and WebSocket)",
            self.stream_subscribers.clone(),
        );
        r.register(
            "history_batches",
            "Pose-history batches written",
            self.history_batches.clone(),
        );
        r.register(
            "history_rows",
            "Pose-history rows written",
            self.history_rows.clone(),
        );
        r.register_with_unit(
            "history_write",
            "Time to write one pose-history batch",
            Unit::Seconds,
            self.history_write.clone(),
        );
        r.register(
            "history_retries",
            "Pose-history writes that failed and are retried",
            self.history_retries.clone(),
        );
        r.register(
            "sqlite_busy",
            "Database calls that found SQLite busy or locked past its busy timeout",
            self.sqlite_busy.clone(),
        );
    }

    /// Counts a refused observation.
    pub fn refused(&self, reason: &'static str) {
        self.observations_refused
            .get_or_create(&Reason { reason })
            .inc();
    }

    /// `robot`'s series of `asterism_robot_observations_total`, for [`Metrics::applied`] (a stream
    /// looks it up once instead of per observation).
    pub fn robot_counter(&self, robot: &str) -> Counter {
        let label = Robot {
            robot: robot.to_owned(),
        };
        self.robot_observations.get_or_create_owned(&label)
    }

    /// Counts an applied observation of the robot whose series is `robot` (from
    /// [`Metrics::robot_counter`]) that took `latency` to publish.
    pub fn applied(&self, robot: &Counter, latency: Duration) {
        self.observations_applied.inc();
        robot.inc();
        self.publish_latency.observe(latency.as_secs_f64());
    }

    /// Forgets a deleted robot's series.
    pub fn robot_removed(&self, robot: &str) {
        self.robot_observations.remove(&Robot {
            robot: robot.to_owned(),
        });
    }

    /// Adds what a localizer counted.
    pub fn add(&self, t: &Tally) {
        let by = |f: &Family<Reason, Counter>, reason: &'static str, n: u64| {
            if n > 0 {
                f.get_or_create(&Reason { reason }).inc_by(n);
            }
        };
        by(&self.fixes, "accepted", t.fixes_accepted);
        by(&self.fixes, "gated", t.fixes_gated);
        by(&self.fixes, "rejected", t.fixes_rejected);
        by(&self.fixes, "single_led", t.points_accepted);
        by(
            &self.misidentification_refusals,
            "ambiguous_signature",
            t.ambiguous,
        );
        by(
            &self.misidentification_refusals,
            "inconsistent_landmarks",
            t.inconsistent,
        );
        by(&self.place_decisions, "known", t.places_known);
        by(&self.place_decisions, "unknown", t.places_unknown);
        by(&self.place_decisions, "probable_new_place", t.places_new);
        self.relocalizations.inc_by(t.relocalizations);
    }

    /// Counts a database error that is SQLite's busy or locked.
    pub fn note_db_error(&self, e: &sqlx::Error) {
        if is_busy(e) {
            self.sqlite_busy.inc();
        }
    }

    /// The exposition, in the OpenMetrics text format.
    pub fn render(&self) -> String {
        let mut out = String::new();
        if let Err(e) = prometheus_client::encoding::text::encode(&mut out, &self.registry) {
            tracing::error!(error = %e, "could not encode the metrics");
        }
        out
    }
}

/// Whether `e` is SQLite's `SQLITE_BUSY` or `SQLITE_LOCKED` (and their extended codes).
pub fn is_busy(e: &sqlx::Error) -> bool {
    let Some(db) = e.as_database_error() else {
        return false;
    };
    is_busy_code(db.code().and_then(|c| c.parse::<i32>().ok()).unwrap_or(0))
}

/// Whether an SQLite result code (primary or extended) is `SQLITE_BUSY` (5) or `SQLITE_LOCKED`
/// (6): the primary code is the low byte.
fn is_busy_code(code: i32) -> bool {
    matches!(code & 0xff, 5 | 6)
}

#[cfg(test)]
mod tests;
