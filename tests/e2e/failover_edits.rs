//! Two servers on one PostgreSQL database (each in this process, on the default
//! `cluster.sync_interval_ms` of 500 ms): what an operator edits through the first reaches the
//! second's caches within a second — a robot registered on the first streams to the second; a
//! landmark deleted (and added back) on the first is dropped from (and used again by) the
//! second's filter, as the landmarks of its poses show; an API key made on the first opens the
//! second and stops opening it once deleted; a place deleted on the first leaves the second's
//! cached place model.

use std::time::{Duration, Instant};

use asterism_server::store::scratch;
use reqwest::{Method, StatusCode};
use serde_json::{Value, json};

use crate::harness::{TestApp, pose_of, spawn_app_at};
use crate::rest_places::{create_rooms, train_rooms};

/// What the product allows for an edit to reach the other servers.
const WITHIN: Duration = Duration::from_secs(1);

/// Polls `check` every 20 ms until it returns true; the time it took, or a panic naming `what`
/// after 10 s. The caller compares the time with [`WITHIN`].
async fn until<F, Fut>(what: &str, mut check: F) -> Duration
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = bool>,
{
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(10) {
        if check().await {
            return start.elapsed();
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    panic!("{what}: not seen on the second server within 10 s");
}

/// Asserts that an edit reached the second server within [`WITHIN`], and prints how soon.
fn reached(what: &str, took: Duration) {
    eprintln!(
        "edits: {what} reached the second server after {} ms",
        took.as_millis()
    );
    assert!(
        took < WITHIN,
        "{what} took {} ms to reach the second server",
        took.as_millis()
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn edits_on_one_server_reach_the_others_caches_within_a_second() {
    let db = scratch::fresh_database().await;
    let first = spawn_app_at(std::path::Path::new(&db)).await;
    let second = spawn_app_at(std::path::Path::new(&db)).await;

    let map = first.create_demo_map("hall").await;
    let token = first.register("rb", "hall").await;
    let took = until("the robot registered on the first", || async {
        second.get("/v1/robots/rb").await.0 == StatusCode::OK
    })
    .await;
    reached("a robot's registration", took);

    landmark_edits(&first, &second, &map, &token).await;
    api_keys(&first, &second).await;
    places(&first, &second).await;

    second.stop().await;
    first.stop().await;
}

/// Poses in a row that must agree before an edit counts as applied (about half a second).
const STEADY: usize = 15;

/// A robot standing under the hall streams to the second server; a landmark every one of its
/// last poses used is deleted through the first, then added back.
async fn landmark_edits(
    first: &TestApp,
    second: &TestApp,
    map: &asterism_model::map::MapDocument,
    token: &str,
) {
    let mut poses = stand_and_stream(second, map, token).await;
    let mut last = Vec::new();
    for _ in 0..2 * STEADY {
        last.push(next_pose(&mut poses).await.1);
    }
    let gone = last[0]
        .iter()
        .find(|id| last.iter().all(|ids| ids.contains(id)))
        .unwrap_or_else(|| panic!("no landmark in every pose of the standing robot: {last:?}"))
        .clone();
    let doc = serde_json::to_value(map).unwrap();
    let landmark = doc["landmarks"]
        .as_array()
        .unwrap()
        .iter()
        .find(|l| l["id"] == gone.as_str())
        .expect("the landmark in the map")
        .clone();

    let (s, b) = first
        .delete(&format!("/v1/maps/hall/landmarks/{gone}"))
        .await;
    assert!(s.is_success(), "{s}: {b}");
    let took = steady_after(&mut poses, Instant::now(), |ids| !ids.contains(&gone)).await;
    reached("a deleted landmark", took);

    let (s, b) = first.post("/v1/maps/hall/landmarks", &landmark).await;
    assert_eq!(s, StatusCode::CREATED, "{b}");
    let took = steady_after(&mut poses, Instant::now(), |ids| ids.contains(&gone)).await;
    reached("a landmark added back", took);
}

/// A standing synthetic robot streaming to `server` at 30 Hz; each pose's landmarks arrive on
/// the channel with the time it came. The stream ends when the receiver is dropped.
async fn stand_and_stream(
    server: &TestApp,
    map: &asterism_model::map::MapDocument,
    token: &str,
) -> tokio::sync::mpsc::UnboundedReceiver<(Instant, Vec<String>)> {
    let params = asterism::synth::SynthParams {
        speed_m_s: 0.0,
        seed: 5,
        ..Default::default()
    };
    let mut robot = asterism::synth::SynthRobot::new(map, params, asterism_server::store::now_ns());
    let mut link = server.link("rb", token, &robot).await;
    let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
    tokio::spawn(async move {
        let mut tick = tokio::time::interval(Duration::from_millis(33));
        loop {
            tick.tick().await;
            if link.observe(robot.next_observation()).await.is_err() {
                return;
            }
            let Ok(answers) = link.answers().await else {
                return;
            };
            if let Some(p) = pose_of(&answers)
                && tx.send((Instant::now(), p.landmark_ids)).is_err()
            {
                return;
            }
        }
    });
    rx
}

/// The next pose's arrival and landmarks, at most 10 s away.
async fn next_pose(
    poses: &mut tokio::sync::mpsc::UnboundedReceiver<(Instant, Vec<String>)>,
) -> (Instant, Vec<String>) {
    tokio::time::timeout(Duration::from_secs(10), poses.recv())
        .await
        .expect("a pose within 10 s")
        .expect("the robot streams")
}

/// From `edited` to the first of [`STEADY`] poses in a row that satisfy `want` (poses from
/// before the edit skipped), within 10 s.
async fn steady_after(
    poses: &mut tokio::sync::mpsc::UnboundedReceiver<(Instant, Vec<String>)>,
    edited: Instant,
    want: impl Fn(&Vec<String>) -> bool,
) -> Duration {
    let mut run: Option<Instant> = None;
    let mut count = 0;
    while edited.elapsed() < Duration::from_secs(10) {
        let (at, ids) = next_pose(poses).await;
        if at < edited || !want(&ids) {
            (run, count) = (None, 0);
            continue;
        }
        let start = *run.get_or_insert(at);
        count += 1;
        if count == STEADY {
            return start - edited;
        }
    }
    panic!("no {STEADY} poses in a row with the edit within 10 s");
}

/// A viewer key made through the first opens the second; deleted, it stops opening it.
async fn api_keys(first: &TestApp, second: &TestApp) {
    let (s, created) = first
        .post("/v1/keys", &json!({ "id": "wall", "role": "viewer" }))
        .await;
    assert_eq!(s, StatusCode::CREATED, "{created}");
    let key = created["key"].as_str().unwrap().to_owned();
    let status = |key: String| async move {
        second
            .call(Method::GET, "/v1/maps", Some(&key), None)
            .await
            .0
    };
    let took = until("a new API key", || {
        let key = key.clone();
        async move { status(key).await == StatusCode::OK }
    })
    .await;
    reached("a new API key", took);
    let (s, _) = first.delete("/v1/keys/wall").await;
    assert_eq!(s, StatusCode::NO_CONTENT);
    let took = until("a deleted API key", || {
        let key = key.clone();
        async move { status(key).await == StatusCode::UNAUTHORIZED }
    })
    .await;
    reached("a deleted API key", took);
}

/// Three rooms trained through the first; the second builds their place model; a room deleted
/// through the first leaves the second's model.
async fn places(first: &TestApp, second: &TestApp) {
    create_rooms(first, "hall").await;
    train_rooms(first, "hall", &["robot-lab", "north-lab", "lobby"]).await;
    let model_places = || async {
        let (s, v): (StatusCode, Value) =
            second.get("/v1/maps/hall/places/model?vocabulary=v1").await;
        (s == StatusCode::OK).then(|| v["stats"]["places"].as_u64().unwrap_or(0))
    };
    assert_eq!(model_places().await, Some(3), "the second builds the model");
    let (s, _) = first.delete("/v1/maps/hall/places/lobby").await;
    assert_eq!(s, StatusCode::NO_CONTENT);
    let took = until("a deleted place", || async {
        model_places().await == Some(2)
    })
    .await;
    reached("a deleted place", took);
}
