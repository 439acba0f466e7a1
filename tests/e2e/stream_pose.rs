//! A robot streams synthetic observations from a known trajectory; the pose
//! the server serves must match the truth.

use std::sync::Arc;

use asterism_server::clock::ManualClock;
use asterism_server::store::now_ns;
use reqwest::StatusCode;

use crate::harness::{ack_of, pose_error, pose_of, spawn_app, spawn_app_with_clock, synth_robot};

#[tokio::test]
async fn streamed_observations_give_a_pose_within_2_cm_and_half_a_degree() {
    let app = spawn_app().await;
    let map = app.create_demo_map("hall").await;
    let token = app.register("rb-1", "hall").await;
    let mut robot = synth_robot(&map, 11);
    let mut link = app.link("rb-1", &token, &robot).await;
    let frames = 300u64; // 10 s at 30 Hz, 5 m of the circle
    let (mut sum_d, mut sum_a, mut n) = (0.0, 0.0, 0.0);
    let mut last = None;
    for k in 1..=frames {
        link.observe(robot.next_observation()).await.unwrap();
        let answers = link.answers().await.unwrap();
        // Acknowledgements trail what is stored, never what was sent.
        assert!(ack_of(&answers).is_none_or(|a| a <= k), "{answers:?}");
        let pose = pose_of(&answers).expect("a pose answers each observation");
        assert_eq!(pose.seq, k);
        if k > 30 {
            let (d, a) = pose_error(&pose, &robot.truth());
            sum_d += d;
            sum_a += a;
            n += 1.0;
        }
        last = Some(pose);
    }
    let acked = link
        .acked_up_to(frames, std::time::Duration::from_secs(5))
        .await
        .expect("every observation is acknowledged once stored");
    assert_eq!(acked, frames);
    let (mean_d, mean_a) = (sum_d / n, sum_a / n);
    assert!(mean_d < 0.02, "mean position error {mean_d} m");
    assert!(mean_a < 0.5, "mean heading error {mean_a}°");
    let last = last.unwrap();
    let (d, a) = pose_error(&last, &robot.truth());
    assert!(d < 0.02 && a < 0.5, "final error {d} m, {a}°");

    // REST serves the same pose, with the VDA 5050 fields.
    let (status, body) = app.get("/v1/robots/rb-1/pose").await;
    assert_eq!(status, StatusCode::OK, "{body}");
    assert_eq!(body["robot_id"], "rb-1");
    assert_eq!(body["map_id"], "hall");
    assert_eq!(body["status"], "tracking");
    assert!((body["x"].as_f64().unwrap() - last.x).abs() < 1e-12);
    assert!((body["theta"].as_f64().unwrap() - last.theta).abs() < 1e-12);
    assert_eq!(body["covariance"].as_array().unwrap().len(), 9);
    assert!(body["stamp"].as_str().unwrap().ends_with('Z'));
    assert!(body["last_fix_age_s"].as_f64().unwrap() < 1.0);
    let agv = &body["agv_position"];
    assert_eq!(agv["mapId"], "hall");
    assert_eq!(agv["positionInitialized"], true);
    let score = agv["localizationScore"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&score) && score > 0.5, "score {score}");
    let dev = agv["deviationRange"].as_f64().unwrap();
    assert!(dev > 0.0 && dev < 0.05, "deviation {dev} m");

    // The fleet listing carries the same latest pose.
    let (_, list) = app.get("/v1/robots").await;
    assert_eq!(list["robots"][0]["pose"]["x"], body["x"]);
    app.stop().await;
}

#[tokio::test]
async fn two_robots_stream_at_once_and_each_gets_its_own_pose() {
    let app = spawn_app().await;
    let map = app.create_demo_map("hall").await;
    let mut tasks = Vec::new();
    for (i, id) in ["a-1", "b-2"].into_iter().enumerate() {
        let token = app.register(id, "hall").await;
        let mut robot = synth_robot(&map, 30 + i as u64);
        let mut link = app.link(id, &token, &robot).await;
        tasks.push(tokio::spawn(async move {
            let mut last = None;
            for _ in 0..120 {
                link.observe(robot.next_observation()).await.unwrap();
                last = pose_of(&link.answers().await.unwrap());
            }
            pose_error(&last.unwrap(), &robot.truth())
        }));
    }
    for t in tasks {
        let (d, a) = t.await.unwrap();
        assert!(d < 0.03 && a < 1.0, "error {d} m, {a}°");
    }
    app.stop().await;
}

#[tokio::test]
async fn a_kidnapped_robot_relocalizes_after_consistent_fixes() {
    let app = spawn_app().await;
    let map = app.create_demo_map("hall").await;
    let token = app.register("rb-1", "hall").await;
    let mut robot = synth_robot(&map, 21);
    let mut link = app.link("rb-1", &token, &robot).await;
    for _ in 0..60 {
        link.observe(robot.next_observation()).await.unwrap();
        link.answers().await.unwrap();
    }
    robot.kidnap(std::f64::consts::PI); // to the far side of the circle, 3 m away
    let mut errors = Vec::new();
    for _ in 0..30 {
        link.observe(robot.next_observation()).await.unwrap();
        let pose = pose_of(&link.answers().await.unwrap()).expect("pose");
        errors.push(pose_error(&pose, &robot.truth()).0);
    }
    assert!(
        errors[0] > 1.0,
        "one fix does not move a confident filter: {} m",
        errors[0]
    );
    let recovered = errors.iter().position(|&e| e < 0.02).expect("relocalized");
    assert!(
        recovered <= 5,
        "relocalized after {recovered} frames: {errors:?}"
    );
    assert!(
        errors[recovered..].iter().all(|&e| e < 0.03),
        "and stays: {errors:?}"
    );
    app.stop().await;
}

#[tokio::test]
async fn status_is_evaluated_when_read_and_ages_without_fixes() {
    let dir = tempfile::tempdir().unwrap();
    let clock = Arc::new(ManualClock::new(now_ns()));
    let app = spawn_app_with_clock(&dir.path().join("a.db"), clock.clone()).await;
    let map = app.create_demo_map("hall").await;
    let token = app.register("rb-1", "hall").await;
    let mut robot = synth_robot(&map, 8);
    let mut link = app.link("rb-1", &token, &robot).await;
    for _ in 0..30 {
        link.observe(robot.next_observation()).await.unwrap();
        link.answers().await.unwrap();
    }
    let status = |body: &serde_json::Value| body["status"].as_str().unwrap().to_owned();
    let (_, pose) = app.get("/v1/robots/rb-1/pose").await;
    assert_eq!(status(&pose), "tracking");
    clock.advance(3_000_000_000);
    let (_, pose) = app.get("/v1/robots/rb-1/pose").await;
    assert_eq!(status(&pose), "dead_reckoning", "no fix for 3 s");
    let age = pose["last_fix_age_s"].as_f64().unwrap();
    assert!((3.0..3.1).contains(&age), "age {age} s");
    clock.advance(200_000_000_000);
    let (_, pose) = app.get("/v1/robots/rb-1/pose").await;
    assert_eq!(status(&pose), "lost", "no fix for 203 s");
    assert_eq!(pose["agv_position"]["positionInitialized"], true);
    // A fresh fix brings it back.
    link.observe(robot.next_observation()).await.unwrap();
    link.answers().await.unwrap();
    let (_, pose) = app.get("/v1/robots/rb-1/pose").await;
    assert_eq!(status(&pose), "tracking");
    drop(link);
    app.stop().await;
}
