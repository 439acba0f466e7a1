//! A robot's connection state, as REST shows it: `offline` before any stream, `online` while its
//! stream delivers, `connection_broken` after a silence longer than the heartbeat timeout (and
//! `online` again with the next message), `offline` once the edge closes the stream cleanly.

use std::time::{Duration, Instant};

use serde_json::Value;

use crate::harness::{TestApp, spawn_app_with_config, synth_robot};

/// The robot's `connection` object.
async fn connection(app: &TestApp, robot: &str) -> Value {
    let (status, body) = app.get(&format!("/v1/robots/{robot}")).await;
    assert!(status.is_success(), "{status}: {body}");
    body["connection"].clone()
}

/// Waits up to 10 s for the robot's connection state to become `state`.
async fn wait_for(app: &TestApp, robot: &str, state: &str) -> Value {
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let c = connection(app, robot).await;
        if c["state"] == state {
            return c;
        }
        assert!(Instant::now() < deadline, "never `{state}`: {c}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test]
async fn online_then_broken_by_silence_then_offline_when_closed() {
    let app = spawn_app_with_config(|c| c.edge_link.heartbeat_timeout_s = 0.3).await;
    let map = app.create_demo_map("hall").await;
    let token = app.register("rb-1", "hall").await;
    let before = connection(&app, "rb-1").await;
    assert_eq!(before["state"], "offline");
    assert!(before["last_seen"].is_null());

    let mut robot = synth_robot(&map, 3);
    let mut link = app.link("rb-1", &token, &robot).await;
    link.observe(robot.next_observation()).await.unwrap();
    link.answers().await.unwrap();
    let online = wait_for(&app, "rb-1", "online").await;
    assert!(online["last_seen"].is_string(), "{online}");
    assert!(online["edge_version"].is_string(), "{online}");
    let session = online["session"].as_str().expect("the session in decimal");
    assert!(session.parse::<u64>().is_ok(), "{online}");

    // The stream stays open but sends nothing for longer than the heartbeat timeout.
    let broken = wait_for(&app, "rb-1", "connection_broken").await;
    assert_eq!(broken["last_seen"], online["last_seen"]);
    let (_, list) = app.get("/v1/robots").await;
    assert_eq!(
        list["robots"][0]["connection"]["state"],
        "connection_broken"
    );

    // The next message brings it back.
    link.observe(robot.next_observation()).await.unwrap();
    link.answers().await.unwrap();
    wait_for(&app, "rb-1", "online").await;

    // Closing the stream cleanly (the edge ends its half of the call).
    drop(link);
    wait_for(&app, "rb-1", "offline").await;
    app.stop().await;
}

#[tokio::test]
async fn a_new_stream_takes_over_and_the_old_one_ending_changes_nothing() {
    let app = spawn_app_with_config(|_| {}).await;
    let map = app.create_demo_map("hall").await;
    let token = app.register("rb-2", "hall").await;
    let robot = synth_robot(&map, 4);
    let first = app.link("rb-2", &token, &robot).await;
    wait_for(&app, "rb-2", "online").await;
    let second = app.link("rb-2", &token, &robot).await;
    drop(first);
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(connection(&app, "rb-2").await["state"], "online");
    drop(second);
    wait_for(&app, "rb-2", "offline").await;
    app.stop().await;
}
