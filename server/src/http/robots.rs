//! Robot routes: registration (the token is shown once), listing with the
//! latest poses and connections, deletion, the pose (its history is in `trajectory`, whose
//! routes the router adds beside these).

use axum::Json;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use tokio::sync::oneshot;
use utoipa::ToSchema;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::{ApiJson, AppState, PoseView};
use crate::clock::rfc3339;
use crate::error::{ApiError, ErrorBody};
use crate::fleet::{Command, RobotLink};
use crate::secret;
use crate::store::{RobotRecord, StoreError, now_ns};
use asterism_model::Pose2;
use asterism_model::map;

pub(super) fn routes() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(list, register))
        .routes(routes!(show, remove))
        .routes(routes!(pose, set_pose))
}

/// A robot to register.
#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
struct NewRobot {
    /// Id chosen by the user (`amr-01`).
    id: String,
    /// Human-readable name.
    name: String,
    /// The map it localizes on; must exist.
    map_id: String,
}

/// A robot with its latest pose and its connection.
#[derive(Serialize, ToSchema)]
struct RobotView {
    /// Robot id.
    id: String,
    /// Human-readable name.
    name: String,
    /// The map it localizes on.
    map_id: String,
    /// When it was registered, RFC 3339.
    created: Option<String>,
    /// Its latest pose.
    pose: PoseView,
    /// Its edge link.
    connection: ConnectionView,
    /// The camera tilt the server learned from the robot's own fixes and corrects its bearings
    /// by; null with `filter.self_calibration` off.
    camera_tilt: Option<CameraTiltView>,
    /// The server running the robot's filter (holding its lease), by its id (logged at its
    /// start, "server registered"); null while no server streams it. Servers sharing a database
    /// answer for every robot; a robot served by another is as that server last stored it.
    served_by: Option<String>,
}

/// A robot's learned camera tilt.
#[derive(Serialize, ToSchema)]
struct CameraTiltView {
    /// The correction about the robot's x axis (roll), degrees.
    roll_deg: f64,
    /// ... about its y axis (pitch), degrees.
    pitch_deg: f64,
    /// 1-σ of each, degrees.
    sigma_deg: [f64; 2],
    /// Fixed frames it rests on (the robot counts a frame after it moved 5 cm or turned 0.05 rad).
    frames: u64,
}

impl CameraTiltView {
    fn new(e: &asterism_localize::locate::tilt::TiltEstimate) -> Self {
        let ([roll_deg, pitch_deg], sigma_deg) =
            asterism_localize::locate::tilt::degrees(&e.tilt_rad, &e.cov);
        Self {
            roll_deg,
            pitch_deg,
            sigma_deg,
            frames: e.frames,
        }
    }
}

/// The robots, for `GET /robots`.
#[derive(Serialize, ToSchema)]
struct RobotList {
    robots: Vec<RobotView>,
}

/// A registered robot with its edge token, shown only here.
#[derive(Serialize, ToSchema)]
struct RegisteredRobot {
    /// The robot.
    robot: RobotView,
    /// The token its edge agent authenticates with (`rt_…`); store it, it is not shown again.
    token: String,
}

/// A robot's edge-link connection (VDA 5050's `connectionState`, in snake case).
#[derive(Debug, Serialize, ToSchema)]
pub(super) struct ConnectionView {
    /// `online`, `offline` or `connection_broken`.
    state: crate::fleet::ConnectionState,
    /// When the server last heard from the robot, RFC 3339; null before any message.
    last_seen: Option<String>,
    /// The edge's software version from its latest hello.
    edge_version: Option<String>,
    /// The edge's session id from its latest hello, in decimal: a 64-bit number, which
    /// JavaScript's numbers would round.
    session: Option<String>,
}

fn view(state: &AppState, link: &RobotLink) -> RobotView {
    let now = state.fleet.clock().now_ns();
    let r = &link.record;
    let c = link.connection.borrow().clone();
    let pose = link.pose.borrow();
    RobotView {
        id: r.id.clone(),
        name: r.name.clone(),
        map_id: r.map_id.clone(),
        created: rfc3339(r.created_ns),
        pose: PoseView::new(&r.id, &pose, &state.fleet.config().status_policy(), now),
        connection: ConnectionView::new(c),
        camera_tilt: pose.tilt.as_ref().map(CameraTiltView::new),
        served_by: state.cluster.owner_of(&r.id),
    }
}

impl ConnectionView {
    /// The view of a connection.
    pub(super) fn new(c: crate::fleet::Connection) -> Self {
        Self {
            state: c.state,
            last_seen: c.last_seen_ns.and_then(rfc3339),
            edge_version: c.edge_version,
            session: c.session.map(|s| s.to_string()),
        }
    }
}

pub(super) fn find(state: &AppState, id: &str) -> Result<RobotLink, ApiError> {
    map::check_id("id", id).map_err(|e| ApiError::Validation(vec![e]))?;
    state
        .fleet
        .robot(id)
        .ok_or_else(|| ApiError::not_found("robot", id))
}

/// Lists the robots with their latest poses and connections.
#[utoipa::path(get, path = "/robots", tag = "robots", operation_id = "list_robots",
    responses((status = 200, description = "The robots", body = RobotList)))]
async fn list(State(state): State<AppState>) -> Json<RobotList> {
    let robots = state
        .fleet
        .robots()
        .iter()
        .map(|link| view(&state, link))
        .collect();
    Json(RobotList { robots })
}

/// Registers a robot on a map; the answer holds its edge token, shown only once.
#[utoipa::path(post, path = "/robots", tag = "robots", operation_id = "register_robot",
    request_body = NewRobot,
    responses(
        (status = 201, description = "Registered", body = RegisteredRobot),
        (status = 409, description = "A robot with this id exists", body = ErrorBody),
        (status = 503, description = "The server is shutting down", body = ErrorBody),
    ))]
async fn register(
    State(state): State<AppState>,
    ApiJson(new): ApiJson<NewRobot>,
) -> Result<(StatusCode, Json<RegisteredRobot>), ApiError> {
    let mut errors = Vec::new();
    errors.extend(map::check_id("id", &new.id).err());
    errors.extend(map::check_name("name", &new.name).err());
    errors.extend(map::check_id("map_id", &new.map_id).err());
    if !errors.is_empty() {
        return Err(ApiError::Validation(errors));
    }
    let token = secret::generate("rt_");
    let record = RobotRecord {
        id: new.id,
        name: new.name,
        map_id: new.map_id,
        token_hash: secret::hash(token.expose()),
        created_ns: now_ns(),
    };
    // Under the map's lock, so the map cannot vanish between the two steps, and the robot's, so a
    // deletion of the same id cannot interleave.
    let _map = state.locks.map(&record.map_id).await;
    let _robot = state.locks.robot(&record.id).await;
    match state.store.insert_robot(&record).await {
        Err(StoreError::Exists) => {
            return Err(ApiError::Conflict(format!("robot `{}` exists", record.id)));
        }
        Err(StoreError::NotFound) => {
            return Err(ApiError::field(
                "map_id",
                format!("map `{}` does not exist", record.map_id),
            ));
        }
        other => other.map_err(super::maps::store_error)?,
    }
    let id = record.id.clone();
    let link = match state.fleet.add_robot(record, None) {
        Ok(link) => link,
        Err(e) => {
            // Undo the registration: a robot without an actor could never stream.
            if let Err(undo) = state.store.delete_robot(&id).await {
                tracing::error!(robot = %id, error = %undo, "could not undo a failed registration");
            }
            return Err(ApiError::Unavailable(e.to_string()));
        }
    };
    tracing::info!(robot = %link.record.id, map = %link.record.map_id, "robot registered");
    let body = RegisteredRobot {
        robot: view(&state, &link),
        token: token.expose().to_owned(),
    };
    Ok((StatusCode::CREATED, Json(body)))
}

/// A robot with its latest pose and connection.
#[utoipa::path(get, path = "/robots/{id}", tag = "robots", operation_id = "get_robot",
    params(("id" = String, Path, description = "Robot id")),
    responses((status = 200, description = "The robot", body = RobotView)))]
async fn show(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<RobotView>, ApiError> {
    let link = find(&state, &id)?;
    Ok(Json(view(&state, &link)))
}

/// Deletes a robot, its pose history and its filter.
#[utoipa::path(delete, path = "/robots/{id}", tag = "robots", operation_id = "delete_robot",
    params(("id" = String, Path, description = "Robot id")),
    responses((status = 204, description = "Deleted")))]
async fn remove(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<StatusCode, ApiError> {
    // Under the lock registration takes: a registration of the same id cannot land between the
    // database row going and the fleet's robot going, which would leave a robot in the database
    // that the fleet does not run.
    let _guard = state.locks.robot(&id).await;
    find(&state, &id)?;
    match state.store.delete_robot(&id).await {
        Err(StoreError::NotFound) => return Err(ApiError::not_found("robot", &id)),
        other => other.map_err(super::maps::store_error)?,
    }
    state.fleet.remove_robot(&id);
    tracing::info!(robot = %id, "robot deleted");
    Ok(StatusCode::NO_CONTENT)
}

/// Sets the robot's pose in its actor and waits until the row it writes is stored, so the next
/// server to take the robot continues from it. A pose applied but not yet stored (the database
/// failing) is answered all the same: the writer keeps the row and tries again.
async fn set_pose_durably(
    state: &AppState,
    link: &crate::fleet::RobotLink,
    pose: Pose2,
    cov: nalgebra::Matrix3<f64>,
) -> Result<crate::fleet::PoseSnapshot, ApiError> {
    let (reply, answer) = oneshot::channel();
    link.inbox
        .send(Command::SetPose { pose, cov, reply })
        .await
        .map_err(|_| ApiError::Unavailable("robot is being removed".into()))?;
    let snapshot = answer
        .await
        .map_err(|_| ApiError::Unavailable("robot actor stopped".into()))?
        .map_err(|why| ApiError::field("covariance", why))?;
    if !state.fleet.flush_history().await {
        tracing::warn!(robot = %link.record.id, "operator's pose applied but not stored yet; the history writer retries");
    }
    Ok(snapshot)
}

/// A robot's latest pose.
#[utoipa::path(get, path = "/robots/{id}/pose", tag = "robots", operation_id = "get_pose",
    params(("id" = String, Path, description = "Robot id")),
    responses((status = 200, description = "The pose", body = PoseView)))]
async fn pose(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<PoseView>, ApiError> {
    map::check_id("id", &id).map_err(|e| ApiError::Validation(vec![e]))?;
    let pose = state
        .fleet
        .pose_of(&id)
        .ok_or_else(|| ApiError::not_found("robot", &id))?;
    let policy = state.fleet.config().status_policy();
    let now = state.fleet.clock().now_ns();
    Ok(Json(PoseView::new(&id, &pose, &policy, now)))
}

/// An operator's pose: x, y in metres, θ in radians, and either a full
/// covariance or standard deviations (defaults from the configuration).
#[derive(Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
struct PoseEstimate {
    /// Map-frame x, metres.
    x: f64,
    /// Map-frame y, metres.
    y: f64,
    /// Heading, radians.
    theta: f64,
    /// Covariance over (x, y, θ), 9 values row-major (m², m·rad, rad²); or give the sigmas.
    covariance: Option<Vec<f64>>,
    /// Standard deviation of x and y, metres (default from the configuration).
    sigma_xy_m: Option<f64>,
    /// Standard deviation of θ, radians (default from the configuration).
    sigma_theta_rad: Option<f64>,
}

fn estimate_cov(state: &AppState, p: &PoseEstimate) -> Result<Matrix3<f64>, ApiError> {
    if p.covariance.is_some() && (p.sigma_xy_m.is_some() || p.sigma_theta_rad.is_some()) {
        return Err(ApiError::field(
            "covariance",
            "give either `covariance` or `sigma_xy_m`/`sigma_theta_rad`, not both",
        ));
    }
    if let Some(c) = &p.covariance {
        let m = asterism_localize::filter::check_covariance(c)
            .map_err(|e| ApiError::field("covariance", e.to_string()))?;
        if m.cholesky().is_none() {
            return Err(ApiError::field("covariance", "must be positive definite"));
        }
        return Ok(m);
    }
    let cfg = state.fleet.config();
    let s = p.sigma_xy_m.unwrap_or(cfg.operator_sigma_m);
    let t = p.sigma_theta_rad.unwrap_or(cfg.operator_sigma_rad);
    if !(s.is_finite() && s > 0.0 && s <= 100.0) {
        return Err(ApiError::field("sigma_xy_m", "must be in (0, 100] m"));
    }
    if !(t.is_finite() && t > 0.0 && t <= 10.0) {
        return Err(ApiError::field("sigma_theta_rad", "must be in (0, 10] rad"));
    }
    Ok(Matrix3::from_diagonal(&Vector3::new(s * s, s * s, t * t)))
}

/// Sets a robot's pose by hand (an operator's estimate); the filter restarts from it.
#[utoipa::path(post, path = "/robots/{id}/pose", tag = "robots", operation_id = "set_pose",
    params(("id" = String, Path, description = "Robot id")),
    request_body = PoseEstimate,
    responses(
        (status = 200, description = "The pose the filter now holds", body = PoseView),
        (status = 409, description = "The robot streams to another server: set it there", body = ErrorBody),
        (status = 503, description = "The robot is being removed", body = ErrorBody),
    ))]
async fn set_pose(
    State(state): State<AppState>,
    Path(id): Path<String>,
    ApiJson(p): ApiJson<PoseEstimate>,
) -> Result<Json<PoseView>, ApiError> {
    let link = find(&state, &id)?;
    for (field, v) in [("x", p.x), ("y", p.y), ("theta", p.theta)] {
        if !v.is_finite() || v.abs() > map::MAX_COORD_M {
            return Err(ApiError::field(
                field,
                "must be a finite number within ±100000",
            ));
        }
    }
    let cov = estimate_cov(&state, &p)?;
    // The pose is this server's to store only while no other server streams the robot.
    match state.cluster.claim_for_pose(&link).await {
        Ok(()) => {}
        Err(crate::cluster::ClaimError::Held { owner, until, .. }) => {
            return Err(ApiError::Conflict(format!(
                "robot `{id}` streams to server {owner} (lease until {until}); set its pose \
                 through that server"
            )));
        }
        Err(crate::cluster::ClaimError::Db(e)) => return Err(e.into()),
    }
    let snapshot = set_pose_durably(&state, &link, Pose2::new(p.x, p.y, p.theta), cov).await;
    state.cluster.pose_stored(&id).await;
    let snapshot = snapshot?;
    let now = state.fleet.clock().now_ns();
    Ok(Json(PoseView::new(
        &id,
        &snapshot,
        &state.fleet.config().status_policy(),
        now,
    )))
}
