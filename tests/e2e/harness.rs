//! `spawn_app()`: a server of its own for each test, on port 0, with its own
//! temporary database, and request helpers. The database is a SQLite file, or, with
//! `ASTERISM_TEST_POSTGRES` set (`.ci/run`'s second pass), a fresh PostgreSQL database on that
//! server ([`fresh_db`]).

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use asterism::link::{self, LinkSession};
use asterism::synth::{SynthParams, SynthRobot, demo_map};
use asterism_model::map::MapDocument;
use asterism_proto::v1 as pb;
use asterism_server::clock::{Clock, SystemClock};
use asterism_server::config::Config;
use asterism_server::secret::Secret;
use asterism_server::{Application, store};
use reqwest::{Method, StatusCode};
use serde_json::Value;
use tokio::sync::oneshot;
use tokio::task::JoinHandle;

/// The admin key every test server is configured with.
pub const ADMIN_KEY: &str = "ak_test_admin_key_for_end_to_end_tests";

/// A running server.
pub struct TestApp {
    pub base: String,
    pub http: SocketAddr,
    pub grpc: SocketAddr,
    pub client: reqwest::Client,
    stop: Option<oneshot::Sender<()>>,
    task: Option<JoinHandle<anyhow::Result<()>>>,
    _dir: Option<tempfile::TempDir>,
}

/// A fresh, empty database for a test: a SQLite file in a temporary directory (returned with
/// it), or a new PostgreSQL database when `ASTERISM_TEST_POSTGRES` names a server.
pub async fn fresh_db() -> (PathBuf, Option<tempfile::TempDir>) {
    if std::env::var(store::scratch::ENV).is_ok_and(|v| !v.is_empty()) {
        return (PathBuf::from(store::scratch::fresh_database().await), None);
    }
    let dir = tempfile::tempdir().expect("temporary directory");
    (dir.path().join("asterism.db"), Some(dir))
}

/// A server on a fresh temporary database.
pub async fn spawn_app() -> TestApp {
    let (db, dir) = fresh_db().await;
    let mut app = spawn_app_at(&db).await;
    app._dir = dir;
    app
}

/// A server on the database file `db` (which may exist already).
pub async fn spawn_app_at(db: &Path) -> TestApp {
    spawn_app_with_clock(db, Arc::new(SystemClock)).await
}

/// A server on `db` whose clock the test drives.
pub async fn spawn_app_with_clock(db: &Path, clock: Arc<dyn Clock>) -> TestApp {
    let any: SocketAddr = "127.0.0.1:0".parse().unwrap();
    spawn_app_on(db, clock, any, any).await
}

/// A server on a temporary database with `edit` applied to its configuration.
pub async fn spawn_app_with_config(edit: impl FnOnce(&mut Config)) -> TestApp {
    let (db, dir) = fresh_db().await;
    let mut app = spawn_app_at_with_config(&db, edit).await;
    app._dir = dir;
    app
}

/// A server on the database `db` (which may exist already) with `edit` applied to its
/// configuration.
pub async fn spawn_app_at_with_config(db: &Path, edit: impl FnOnce(&mut Config)) -> TestApp {
    let any: SocketAddr = "127.0.0.1:0".parse().unwrap();
    let mut config = test_config(db, any, any);
    edit(&mut config);
    start(config, Arc::new(SystemClock)).await
}

/// A server on `db` listening on the given addresses (to restart a server
/// where its clients expect it).
pub async fn spawn_app_on(
    db: &Path,
    clock: Arc<dyn Clock>,
    http: SocketAddr,
    grpc: SocketAddr,
) -> TestApp {
    start(test_config(db, http, grpc), clock).await
}

fn test_config(db: &Path, http: SocketAddr, grpc: SocketAddr) -> Config {
    Config {
        http_addr: http,
        grpc_addr: grpc,
        db: db.to_owned(),
        admin_key: Some(Secret::new(ADMIN_KEY)),
        ..Config::default()
    }
}

async fn start(config: Config, clock: Arc<dyn Clock>) -> TestApp {
    asterism_server::telemetry::init("warn", false);
    let app = Application::build_with_clock(config, clock)
        .await
        .expect("server builds");
    let http = app.http_addr();
    let base = format!("http://{http}");
    let grpc = app.grpc_addr();
    let (stop, stopped) = oneshot::channel::<()>();
    let task = tokio::spawn(app.run_until(async {
        let _ = stopped.await;
    }));
    TestApp {
        base,
        http,
        grpc,
        client: reqwest::Client::new(),
        stop: Some(stop),
        task: Some(task),
        _dir: None,
    }
}

impl TestApp {
    /// Sends a request with `key` (None: no Authorization header); returns
    /// the status and the JSON body (Null when empty).
    pub async fn call(
        &self,
        method: Method,
        path: &str,
        key: Option<&str>,
        body: Option<&Value>,
    ) -> (StatusCode, Value) {
        let mut req = self.client.request(method, format!("{}{path}", self.base));
        if let Some(k) = key {
            req = req.bearer_auth(k);
        }
        if let Some(b) = body {
            req = req.json(b);
        }
        let res = req.send().await.expect("request sent");
        let status = res.status();
        let text = res.text().await.expect("body read");
        let value = if text.is_empty() {
            Value::Null
        } else {
            serde_json::from_str(&text).unwrap_or(Value::String(text))
        };
        (status, value)
    }

    /// GET as admin.
    pub async fn get(&self, path: &str) -> (StatusCode, Value) {
        self.call(Method::GET, path, Some(ADMIN_KEY), None).await
    }

    /// POST as admin.
    pub async fn post(&self, path: &str, body: &Value) -> (StatusCode, Value) {
        self.call(Method::POST, path, Some(ADMIN_KEY), Some(body))
            .await
    }

    /// PUT as admin.
    pub async fn put(&self, path: &str, body: &Value) -> (StatusCode, Value) {
        self.call(Method::PUT, path, Some(ADMIN_KEY), Some(body))
            .await
    }

    /// DELETE as admin.
    pub async fn delete(&self, path: &str) -> (StatusCode, Value) {
        self.call(Method::DELETE, path, Some(ADMIN_KEY), None).await
    }

    /// Sends raw bytes as a JSON body.
    pub async fn post_raw(&self, path: &str, body: &'static str) -> (StatusCode, Value) {
        let res = self
            .client
            .post(format!("{}{path}", self.base))
            .bearer_auth(ADMIN_KEY)
            .header("content-type", "application/json")
            .body(body)
            .send()
            .await
            .expect("request sent");
        let status = res.status();
        (status, res.json().await.unwrap_or(Value::Null))
    }

    /// Creates the demo map `id`; returns the document.
    pub async fn create_demo_map(&self, id: &str) -> MapDocument {
        let map = demo_map(id, 4, 3, 2.0);
        let (status, body) = self
            .post("/v1/maps", &serde_json::to_value(&map).unwrap())
            .await;
        assert_eq!(status, StatusCode::CREATED, "{body}");
        map
    }

    /// Registers a robot on `map_id`; returns its token.
    pub async fn register(&self, id: &str, map_id: &str) -> String {
        let body = serde_json::json!({ "id": id, "name": format!("Robot {id}"), "map_id": map_id });
        let (status, body) = self.post("/v1/robots", &body).await;
        assert_eq!(status, StatusCode::CREATED, "{body}");
        body["token"].as_str().expect("token").to_owned()
    }

    /// Opens the edge link of a synthetic robot.
    pub async fn link(&self, robot_id: &str, token: &str, robot: &SynthRobot) -> LinkSession {
        link::open(self.grpc, token, robot.hello(robot_id))
            .await
            .expect("link opens")
    }

    /// Stops the server gracefully and waits for it.
    pub async fn stop(mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(task) = self.task.take() {
            task.await
                .expect("server task")
                .expect("server stops cleanly");
        }
    }
}

/// A synthetic robot on the demo map with the default noise.
pub fn synth_robot(map: &MapDocument, seed: u64) -> SynthRobot {
    SynthRobot::new(
        map,
        SynthParams {
            seed,
            ..SynthParams::default()
        },
        store::now_ns(),
    )
}

/// The pose in a batch of answers, if any.
pub fn pose_of(answers: &[pb::ServerMessage]) -> Option<pb::PoseEstimate> {
    answers.iter().find_map(|m| match &m.body {
        Some(pb::server_message::Body::Pose(p)) => Some(p.clone()),
        _ => None,
    })
}

/// The error in a batch of answers, if any.
pub fn error_of(answers: &[pb::ServerMessage]) -> Option<pb::Error> {
    answers.iter().find_map(|m| match &m.body {
        Some(pb::server_message::Body::Error(e)) => Some(e.clone()),
        _ => None,
    })
}

/// The highest ack in a batch of answers, if any.
pub fn ack_of(answers: &[pb::ServerMessage]) -> Option<u64> {
    answers
        .iter()
        .filter_map(|m| match &m.body {
            Some(pb::server_message::Body::Ack(a)) => Some(a.seq),
            _ => None,
        })
        .max()
}

/// Position and heading error of a served pose against the truth: metres,
/// degrees.
pub fn pose_error(p: &pb::PoseEstimate, truth: &asterism_model::Pose2) -> (f64, f64) {
    let d = ((p.x - truth.x).powi(2) + (p.y - truth.y).powi(2)).sqrt();
    let a = asterism_model::wrap_angle(p.theta - truth.theta)
        .abs()
        .to_degrees();
    (d, a)
}
