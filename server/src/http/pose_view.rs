//! The pose JSON served to fleet managers, with a VDA 5050 `agvPosition`.

use asterism_localize::filter::{StatusPolicy, deviation_range_m, localization_score};
use serde::Serialize;

use crate::clock::rfc3339;
use crate::fleet::PoseSnapshot;

/// A robot's pose as served over REST.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct PoseView {
    /// Robot id.
    pub robot_id: String,
    /// Map the pose is in.
    pub map_id: String,
    /// Map-frame x, metres (null while uninitialized).
    pub x: Option<f64>,
    /// Map-frame y, metres.
    pub y: Option<f64>,
    /// Heading, radians, counter-clockwise from the map's x axis.
    pub theta: Option<f64>,
    /// Covariance over (x, y, θ), 3×3 row-major (m², m·rad, rad²).
    pub covariance: Option<[f64; 9]>,
    /// Capture time the pose is valid at (edge clock), RFC 3339.
    pub stamp: Option<String>,
    /// `uninitialized`, `tracking`, `dead_reckoning` or `lost`.
    #[schema(value_type = String)]
    pub status: &'static str,
    /// Seconds since the last accepted landmark fix (null if none).
    pub last_fix_age_s: Option<f64>,
    /// Sequence number of the last observation applied (0 before any); orders poses of one
    /// robot between REST and the stream.
    pub seq: u64,
    /// Ids of the landmarks identified in the last observation (the LEDs in view), each once.
    pub landmarks_in_view: Vec<String>,
    /// The room the robot is recognized in (null until visual words arrive for a map with trained
    /// places).
    pub place: Option<PlaceJson>,
    /// The pose with the field names of VDA 5050's `agvPosition`.
    pub agv_position: AgvPosition,
}

/// A place-recognition decision.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct PlaceJson {
    /// The place the robot is believed to be in; null when unknown.
    pub id: Option<String>,
    /// Its name.
    pub name: Option<String>,
    /// The latest words' best place and its TF-IDF score.
    pub best: Option<String>,
    /// That score.
    pub score: Option<f64>,
    /// The runner-up.
    pub runner_up: Option<String>,
    /// Its score.
    pub runner_up_score: Option<f64>,
    /// True when the latest best score is below the rejection threshold.
    pub unknown: bool,
    /// `known`, `unknown` or `probable_new_place`.
    pub status: asterism_localize::places::DecisionStatus,
}

/// VDA 5050 `agvPosition`.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "camelCase")]
pub struct AgvPosition {
    /// Map-frame x, metres.
    pub x: f64,
    /// Map-frame y, metres.
    pub y: f64,
    /// Heading, radians, in (−π, π].
    pub theta: f64,
    /// Map id.
    pub map_id: String,
    /// Whether the pose is initialized.
    pub position_initialized: bool,
    /// 0 (no confidence) to 1 (certain), from the position covariance.
    pub localization_score: f64,
    /// Deviation of the position, metres (2σ of the largest axis).
    pub deviation_range: f64,
}

impl PoseView {
    /// The view of a snapshot as of server time `now_ns`.
    pub fn new(robot_id: &str, s: &PoseSnapshot, policy: &StatusPolicy, now_ns: i64) -> Self {
        let status = s.status_at(policy, now_ns);
        let init = s.initialized;
        let (score, deviation) = if init {
            (localization_score(&s.cov), deviation_range_m(&s.cov))
        } else {
            (0.0, 0.0)
        };
        Self {
            robot_id: robot_id.to_owned(),
            map_id: s.map_id.to_string(),
            x: init.then_some(s.pose.x),
            y: init.then_some(s.pose.y),
            theta: init.then_some(s.pose.theta),
            covariance: init.then(|| s.covariance_row_major()),
            stamp: s.stamp_ns.and_then(rfc3339),
            status: status.as_str(),
            last_fix_age_s: s.last_fix_age_s(now_ns),
            seq: s.seq,
            landmarks_in_view: s.landmark_ids.clone(),
            place: s.place.as_ref().map(|p| PlaceJson {
                id: p.id.clone(),
                name: p.name.clone(),
                best: p.best.as_ref().map(|b| b.0.clone()),
                score: p.best.as_ref().map(|b| b.1),
                runner_up: p.runner_up.as_ref().map(|b| b.0.clone()),
                runner_up_score: p.runner_up.as_ref().map(|b| b.1),
                unknown: p.unknown,
                status: p.status,
            }),
            agv_position: AgvPosition {
                x: if init { s.pose.x } else { 0.0 },
                y: if init { s.pose.y } else { 0.0 },
                theta: if init { s.pose.theta } else { 0.0 },
                map_id: s.map_id.to_string(),
                position_initialized: init,
                localization_score: score,
                deviation_range: deviation,
            },
        }
    }
}
