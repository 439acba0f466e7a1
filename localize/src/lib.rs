//! `asterism-localize`: the pure maths of Asterism's localization, with no runtime, storage,
//! web framework or protobuf types (its manifest has none of them, and CI checks its dependency
//! tree). SI units throughout: metres, radians, seconds.
//!
//! - [`locate`]: landmark identification from ceiling LED bearings and the pose solver.
//! - [`filter`]: the per-robot extended Kalman filter over the planar pose, the checks of incoming
//!   covariances, the fusion of odometry sources and relocalization.
//! - [`survey`]: landmark maps built from the robots' own detections (tracking, bundle
//!   adjustment, grouping into landmarks, the checks of a proposal).
//! - [`places`]: place recognition from visual words (TF-IDF models, sequence matching,
//!   decisions with a short-term memory).
//!
//! The map document, its validation, `Pose2` and the vocabulary tree live in `asterism-model`;
//! the server (`asterism-server`) feeds these modules from the edge link and the store.

pub mod filter;
pub mod locate;
pub mod places;
pub mod survey;
