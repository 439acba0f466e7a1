//! `asterism-server`: the fleet side of Asterism. It keeps landmark maps in
//! SQLite, runs one extended Kalman filter per robot that fuses dead reckoning
//! with landmark fixes, and serves poses over REST to fleet managers.
//!
//! Layout by domain: `map` (documents and validation), `locate` (landmark
//! identification and the pose solver, pure maths), `filter` (the EKF, pure
//! maths), `fleet` (robot actors and the history writer), `store` (SQLite),
//! `http` (REST), `grpc` (the edge link), `app` (wiring and shutdown).

pub mod app;
pub mod clock;
pub mod config;
pub mod error;
pub mod filter;
pub mod fleet;
pub mod grpc;
pub mod http;
pub mod locate;
pub mod places;
pub mod secret;
pub mod store;
pub mod telemetry;

pub use app::Application;
pub use config::Config;
