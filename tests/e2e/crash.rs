//! kill -9: a server process killed without warning loses nothing it acknowledged. The server
//! runs in a child process (this test binary re-running this test with the database in the
//! environment, which makes it serve instead),
//! the parent streams a robot, notes the highest acknowledgement, sends SIGKILL, starts a new
//! server on the same database and checks that the stored session is at least that far.

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::time::Duration;

use asterism::link;
use serde_json::json;

use crate::harness::{ADMIN_KEY, spawn_app_on, synth_robot};

const CHILD_DB: &str = "ASTERISM_TEST_CHILD_DB";

/// The child's half: serves on the database in the environment, prints its addresses and runs
/// until it is killed.
async fn serve_as_child(db: &str) {
    let any: SocketAddr = "127.0.0.1:0".parse().unwrap();
    let clock = Arc::new(asterism_server::clock::SystemClock);
    let app = spawn_app_on(Path::new(db), clock, any, any).await;
    println!("ADDRS {} {}", app.http, app.grpc);
    std::future::pending::<()>().await;
}

/// Starts a server child on `db` and reads its addresses.
fn start(db: &Path) -> (Child, SocketAddr, SocketAddr) {
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "crash::a_server_killed_with_sigkill_loses_nothing_it_acknowledged",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD_DB, db)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("the test binary starts");
    let out = BufReader::new(child.stdout.take().unwrap());
    let addrs = out.lines().map_while(Result::ok).find_map(|line| {
        // The test harness prints `test crash::… ... ` before the line.
        let (_, rest) = line.split_once("ADDRS ")?;
        let (http, grpc) = rest.split_once(' ')?;
        Some((http.parse().ok()?, grpc.trim().parse().ok()?))
    });
    match addrs {
        Some((http, grpc)) => (child, http, grpc),
        None => {
            let _ = child.kill();
            let _ = child.wait();
            panic!("the server child printed no addresses");
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_server_killed_with_sigkill_loses_nothing_it_acknowledged() {
    if let Ok(db) = std::env::var(CHILD_DB) {
        return serve_as_child(&db).await;
    }
    let (db, _dir) = crate::harness::fresh_db().await;
    let (mut child, http, grpc) = start(&db);
    let client = reqwest::Client::new();
    let post = |path: &str, body: serde_json::Value| {
        client
            .post(format!("http://{http}/v1{path}"))
            .bearer_auth(ADMIN_KEY)
            .json(&body)
            .send()
    };
    let doc = asterism::synth::demo_map("hall", 4, 4, 1.5);
    let r = post("/maps", serde_json::to_value(&doc).unwrap())
        .await
        .unwrap();
    assert!(r.status().is_success(), "{}", r.text().await.unwrap());
    let r = post(
        "/robots",
        json!({"id": "rb", "name": "R", "map_id": "hall"}),
    )
    .await
    .unwrap();
    let token = r.json::<serde_json::Value>().await.unwrap()["token"]
        .as_str()
        .unwrap()
        .to_owned();
    let mut robot = synth_robot(&doc, 8);
    let mut session = link::open(grpc, &token, robot.hello("rb")).await.unwrap();
    for _ in 0..90 {
        session.observe(robot.next_observation()).await.unwrap();
        session.answers().await.unwrap();
    }
    // Some of it is acknowledged (stored), the newest part may not be yet.
    let acked = session
        .acked_up_to(30, Duration::from_secs(5))
        .await
        .unwrap();
    child.kill().expect("SIGKILL");
    child.wait().unwrap();
    drop(session);

    let (mut child, _, grpc) = start(&db);
    let session = link::open(grpc, &token, robot.hello("rb")).await.unwrap();
    assert!(
        session.applied >= acked,
        "the server restarted at {} but had acknowledged {acked}",
        session.applied
    );
    child.kill().unwrap();
    child.wait().unwrap();
}
