//! `asterism-server`: the fleet side of Asterism. It keeps landmark maps, robots and place models
//! in SQLite, runs one extended Kalman filter per robot that fuses dead reckoning with landmark
//! fixes, recognizes rooms from visual words, and serves poses over REST to fleet managers.
//!
//! Layout by domain (the map document and its validation live in `asterism-model`; the pure
//! maths — landmark identification and the pose solver, the EKF, the survey's estimator, place
//! recognition's models and decisions — in `asterism-localize`): `places` (the place-model cache
//! and each robot's place memory), `fleet` (robot actors — a `Session` and a `Localizer` each —
//! and the history writer), `store` (SQLite), `http` (REST), `grpc` (the edge link: conversions
//! only), `config` (layered settings), `app` (wiring and shutdown).

pub mod app;
pub mod clock;
pub mod cluster;
pub mod config;
pub mod error;
pub mod fleet;
pub mod grpc;
pub mod http;
pub mod keys;
pub mod metrics;
pub mod places;
pub mod secret;
pub mod store;
pub mod telemetry;
pub mod tls;
pub mod vda5050;

pub use app::Application;
pub use config::Config;
