//! A PostgreSQL outage against a real server: the cluster of the test's own (started through
//! `tools/postgres.sh`, not the shared one `ASTERISM_TEST_POSTGRES` names) is stopped under a
//! running server. `/readyz` and writes answer 503 `storage_unavailable` within a second
//! (`storage.timeout_ms`, 750 ms by default), a read that needs the database says that it cannot
//! read, and what the server holds in memory (robots, their poses, the API keys) is still served;
//! once the cluster is back the server is ready again without a restart.
//! Skipped unless `ASTERISM_TEST_POSTGRES` is set (the PostgreSQL pass of `.ci/run`).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use reqwest::{Method, StatusCode};
use serde_json::{Value, json};

use crate::harness::{ADMIN_KEY, TestApp, spawn_app_at};

/// The longest an answer may take once the database is gone.
const WITHIN: Duration = Duration::from_secs(1);

/// A PostgreSQL cluster of this test's own, stopped (and removed) on drop.
struct OwnCluster {
    dir: PathBuf,
    port: u16,
    url: String,
}

impl OwnCluster {
    fn start() -> Self {
        let dir = std::env::temp_dir().join(format!(
            "asterism-pg-outage-{}-{}",
            std::process::id(),
            asterism_server::store::now_ns()
        ));
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .unwrap()
            .port();
        let out = Command::new(script())
            .arg("start")
            .arg(&dir)
            .arg(port.to_string())
            .arg(std::process::id().to_string())
            .output()
            .expect("tools/postgres.sh runs");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let url = String::from_utf8(out.stdout).unwrap().trim().to_owned();
        Self { dir, port, url }
    }

    /// Stops the cluster at once (SIGQUIT to its postmaster), as a crash of the database would.
    fn stop(&self) {
        let status = Command::new(script())
            .arg("stop")
            .arg(&self.dir)
            .status()
            .unwrap();
        assert!(status.success());
    }
}

impl OwnCluster {
    /// Starts the stopped cluster again on its port, with its data (`pg_ctl start`, as the
    /// `postgres` user when the test runs as root, as `tools/postgres.sh` does).
    fn restart(&self) {
        let bin = std::fs::read_dir("/usr/lib/postgresql")
            .unwrap()
            .filter_map(|e| e.ok().map(|e| e.path().join("bin")))
            .max()
            .expect("a PostgreSQL installation");
        let pg_ctl = bin.join("pg_ctl");
        let root = Command::new("id")
            .arg("-u")
            .output()
            .is_ok_and(|o| o.stdout.starts_with(b"0\n"));
        let mut command = if root {
            let mut c = Command::new("runuser");
            c.args(["-u", "postgres", "--"]).arg(&pg_ctl);
            c
        } else {
            Command::new(&pg_ctl)
        };
        let options = format!(
            "-p {} -k {} -c listen_addresses=127.0.0.1",
            self.port,
            self.dir.display()
        );
        let status = command
            .arg("-D")
            .arg(self.dir.join("data"))
            .arg("-l")
            .arg(self.dir.join("server.log"))
            .args(["-w", "-t", "30", "-o", &options, "start"])
            .stdout(std::process::Stdio::null())
            .status()
            .unwrap();
        assert!(status.success(), "the cluster starts again");
    }
}

impl Drop for OwnCluster {
    fn drop(&mut self) {
        self.stop();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn script() -> &'static str {
    concat!(env!("CARGO_MANIFEST_DIR"), "/tools/postgres.sh")
}

/// `method path` as admin: the status, the JSON answer and how long it took.
async fn timed(
    app: &TestApp,
    method: Method,
    path: &str,
    body: Option<&Value>,
) -> (u16, Value, Duration) {
    let start = Instant::now();
    let (status, value) = app.call(method, path, Some(ADMIN_KEY), body).await;
    (status.as_u16(), value, start.elapsed())
}

/// Asserts a `storage_unavailable` 503 within [`WITHIN`]; returns its message.
fn unavailable(what: &str, (status, body, took): (u16, Value, Duration)) -> String {
    eprintln!(
        "outage: {what} answered {status} after {} ms",
        took.as_millis()
    );
    assert_eq!(status, 503, "{what}: {body}");
    assert_eq!(
        body["error"]["code"], "storage_unavailable",
        "{what}: {body}"
    );
    assert!(took < WITHIN, "{what} took {} ms", took.as_millis());
    body["error"]["message"].as_str().unwrap().to_owned()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_postgres_outage_answers_storage_unavailable_within_a_second() {
    if !std::env::var(asterism_server::store::scratch::ENV).is_ok_and(|v| !v.is_empty()) {
        eprintln!("skipped: ASTERISM_TEST_POSTGRES is not set");
        return;
    }
    let cluster = OwnCluster::start();
    let app = spawn_app_at(Path::new(&cluster.url)).await;
    app.create_demo_map("hall").await;
    app.register("rb", "hall").await;
    let (status, body) = app.call(Method::GET, "/readyz", None, None).await;
    assert_eq!((status, body), (StatusCode::OK, json!("ready")));

    cluster.stop();
    for _ in 0..2 {
        let answer = timed(&app, Method::GET, "/readyz", None).await;
        let message = unavailable("/readyz", answer);
        assert!(message.contains("cannot write"), "{message}");
    }
    let map = json!({ "id": "new", "name": "New", "palette": ["red"], "landmarks": [] });
    let answer = timed(&app, Method::POST, "/v1/maps", Some(&map)).await;
    let message = unavailable("a write", answer);
    assert!(message.contains("nothing was changed"), "{message}");
    let message = unavailable("a read", timed(&app, Method::GET, "/v1/maps", None).await);
    assert!(
        message.contains("cannot be read") && !message.contains("write"),
        "a read's answer speaks of reading: {message}"
    );

    // What the server holds in memory is still served, to any live key.
    for path in ["/v1/robots", "/v1/robots/rb", "/v1/robots/rb/pose"] {
        let (status, body, took) = timed(&app, Method::GET, path, None).await;
        assert_eq!(status, 200, "{path}: {body}");
        assert!(took < WITHIN, "{path} took {} ms", took.as_millis());
    }

    // The database returns: the server reconnects by itself.
    cluster.restart();
    let back = Instant::now();
    while app.call(Method::GET, "/readyz", None, None).await.0 != StatusCode::OK {
        assert!(back.elapsed() < Duration::from_secs(10), "ready again");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let (status, body) = app.post("/v1/maps", &map).await;
    assert_eq!(status, StatusCode::CREATED, "{body}");
    app.stop().await;
}
