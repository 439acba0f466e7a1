//! Storage faults against a real server whose database lives on a 3 MB tmpfs: a full disk
//! answers a typed `storage_unavailable` 503 naming the reason, and the server recovers without
//! a restart once space returns (`/readyz`, which probes with a write, is 200 again). A database
//! that hangs instead (another process holding SQLite's write lock) makes `/readyz` and writes answer
//! the same typed 503 within `storage.timeout_ms`.

use std::path::{Path, PathBuf};
use std::process::Command;

use reqwest::StatusCode;
use serde_json::json;

use crate::harness::spawn_app_with_config;

/// A tmpfs of `size` mounted at a fresh directory, unmounted on drop.
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(size: &str) -> Self {
        let dir = tempfile::tempdir().unwrap().keep();
        let out = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(&dir)
            .output()
            .expect("mount runs");
        assert!(
            out.status.success(),
            "mounting a tmpfs needs root (CI runs as root): {}",
            String::from_utf8_lossy(&out.stderr)
        );
        Self(dir)
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
        let _ = std::fs::remove_dir(&self.0);
    }
}

/// Fills the file system of `dir` with a file until it refuses more.
fn fill(dir: &Path) -> PathBuf {
    use std::io::Write;
    let path = dir.join("filler");
    let mut f = std::fs::File::create(&path).unwrap();
    let block = vec![0u8; 64 * 1024];
    while f.write_all(&block).is_ok() {}
    while f.write_all(&block[..512]).is_ok() {}
    let _ = f.sync_all();
    path
}

fn map(id: &str, landmarks: usize) -> serde_json::Value {
    let lm: Vec<_> = (0..landmarks)
        .map(|i| {
            let x = i as f64 * 0.5;
            json!({"id": format!("lm-{i:04}"), "leds": [
                {"colour": "red", "x": x, "y": 0.0, "z": 2.8},
                {"colour": "green", "x": x + 0.1, "y": 0.0, "z": 2.8}]})
        })
        .collect();
    json!({"id": id, "name": "A map with a long name to take room", "palette": ["red", "green"], "landmarks": lm})
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_disk_answers_storage_unavailable_and_recovers_without_a_restart() {
    let fs = Tmpfs::mount("3m");
    let db = fs.0.join("asterism.db");
    let app = spawn_app_with_config(|c| c.db = db.clone()).await;
    let (status, body) = app.post("/v1/maps", &map("before", 10)).await;
    assert_eq!(status, StatusCode::CREATED, "{body}");
    let filler = fill(&fs.0);

    // Writes big enough to need new pages fail with the typed answer; nothing is half-stored.
    let (status, body) = app.post("/v1/maps", &map("during", 2000)).await;
    assert_eq!(status, StatusCode::SERVICE_UNAVAILABLE, "{body}");
    assert_eq!(body["error"]["code"], "storage_unavailable", "{body}");
    assert!(
        body["error"]["message"]
            .as_str()
            .unwrap()
            .contains("disk is full"),
        "{body}"
    );
    let (status, _) = app.get("/v1/maps/during").await;
    assert_eq!(status, StatusCode::NOT_FOUND, "nothing was stored");
    let (status, _) = app.get("/v1/maps/before").await;
    assert_eq!(status, StatusCode::OK, "reads still work");

    // Space returns: writes and readiness recover.
    std::fs::remove_file(&filler).unwrap();
    let (status, body) = app.post("/v1/maps", &map("after", 2000)).await;
    assert_eq!(status, StatusCode::CREATED, "{body}");
    let ready = app
        .client
        .get(format!("{}/readyz", app.base))
        .send()
        .await
        .unwrap();
    assert_eq!(ready.status(), StatusCode::OK);
    app.stop().await;
}

/// Another process holding the SQLite database's write lock (`BEGIN IMMEDIATE` in Python's
/// `sqlite3`, as a backup tool or a shell left in a transaction would), killed on drop.
struct WriteLock(std::process::Child);

impl WriteLock {
    fn take(db: &Path) -> Self {
        use std::io::BufRead;
        let script = "import sqlite3, sys, time\n\
            c = sqlite3.connect(sys.argv[1], isolation_level=None)\n\
            c.execute('BEGIN IMMEDIATE')\n\
            print('locked', flush=True)\n\
            time.sleep(60)\n";
        let mut child = Command::new(asterism::bench::vision::peer::python())
            .args(["-c", script])
            .arg(db)
            .stdout(std::process::Stdio::piped())
            .spawn()
            .expect("python runs");
        let mut line = String::new();
        std::io::BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        assert_eq!(line.trim(), "locked");
        Self(child)
    }
}

impl Drop for WriteLock {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// A database that hangs rather than refuses: while another process holds the write lock,
/// `/readyz` and writes answer the typed 503 within `storage.timeout_ms` (not after SQLite's
/// former 5 s busy timeout, and not as `internal`), reads go on, and readiness returns with the
/// lock.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_held_write_lock_makes_readyz_answer_storage_unavailable_within_a_second() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("asterism.db");
    let app = spawn_app_with_config(|c| c.db = db.clone()).await;
    let (status, body) = app.post("/v1/maps", &map("before", 10)).await;
    assert_eq!(status, StatusCode::CREATED, "{body}");
    let lock = WriteLock::take(&db);
    let started = std::time::Instant::now();
    let (status, body) = app.call(reqwest::Method::GET, "/readyz", None, None).await;
    let took = started.elapsed();
    eprintln!(
        "held write lock: /readyz answered {status} after {} ms",
        took.as_millis()
    );
    assert_eq!(status, StatusCode::SERVICE_UNAVAILABLE, "{body}");
    assert_eq!(body["error"]["code"], "storage_unavailable", "{body}");
    assert!(took < std::time::Duration::from_secs(1), "{body}");
    let (status, _) = app.get("/v1/maps/before").await;
    assert_eq!(status, StatusCode::OK, "reads go on beside the lock");
    let started = std::time::Instant::now();
    let (status, body) = app.post("/v1/maps", &map("during", 10)).await;
    let took = started.elapsed();
    eprintln!(
        "held write lock: a write answered {status} after {} ms",
        took.as_millis()
    );
    assert_eq!(status, StatusCode::SERVICE_UNAVAILABLE, "{body}");
    assert_eq!(body["error"]["code"], "storage_unavailable", "{body}");
    assert!(took < std::time::Duration::from_secs(1), "{body}");
    drop(lock);
    let (status, body) = app.call(reqwest::Method::GET, "/readyz", None, None).await;
    assert_eq!((status, body), (StatusCode::OK, json!("ready")));
    app.stop().await;
}
