//! `asterism-server`: the fleet side of Asterism. It keeps landmark maps, robots and place models
//! in SQLite, runs one extended Kalman filter per robot that fuses dead reckoning with landmark
//! fixes, recognizes rooms from visual words, and serves poses over REST to fleet managers.
//!
//! Layout by domain (the map document and its validation live in `asterism-model`):
//! `locate` (landmark identification and the pose solver, pure maths), `filter` (the EKF and the
//! checks of incoming covariances, pure maths), `survey` (maps built from the robots' detections:
//! tracking and bundle adjustment, pure maths), `places` (place recognition: TF-IDF models and
//! decisions, the model cache, each robot's place memory), `fleet` (robot actors — a `Session` and
//! a `Localizer` each — and the history writer), `store` (SQLite), `http` (REST), `grpc` (the edge
//! link: conversions only), `config` (layered settings), `app` (wiring and shutdown).

pub mod app;
pub mod clock;
pub mod cluster;
pub mod config;
pub mod error;
pub mod filter;
pub mod fleet;
pub mod grpc;
pub mod http;
pub mod keys;
pub mod locate;
pub mod metrics;
pub mod places;
pub mod secret;
pub mod store;
pub mod survey;
pub mod telemetry;
pub mod tls;
pub mod vda5050;

pub use app::Application;
pub use config::Config;
