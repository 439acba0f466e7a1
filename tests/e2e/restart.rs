//! Restarting the server on the same file keeps maps, robots and last poses.

use reqwest::StatusCode;

use crate::harness::{pose_of, spawn_app_at, spawn_app_at_with_config, synth_robot};

#[tokio::test]
async fn restart_keeps_maps_robots_last_poses_and_history() {
    let (db, _dir) = crate::harness::fresh_db().await;
    let app = spawn_app_at(&db).await;
    let map = app.create_demo_map("hall").await;
    let token = app.register("rb-1", "hall").await;
    let mut robot = synth_robot(&map, 5);
    let mut link = app.link("rb-1", &token, &robot).await;
    let mut last = None;
    for _ in 0..90 {
        link.observe(robot.next_observation()).await.unwrap();
        last = pose_of(&link.answers().await.unwrap());
    }
    let last = last.unwrap();
    let (_, exported) = app.get("/v1/maps/hall").await;
    drop(link);
    app.stop().await;

    let app = spawn_app_at(&db).await;
    let (status, again) = app.get("/v1/maps/hall").await;
    assert_eq!(status, StatusCode::OK);
    assert_eq!(again, exported, "the map survives a restart unchanged");
    let (_, robots) = app.get("/v1/robots").await;
    assert_eq!(robots["robots"].as_array().unwrap().len(), 1);
    let pose = &robots["robots"][0]["pose"];
    assert_eq!(
        pose["x"].as_f64().unwrap(),
        last.x,
        "last pose restored exactly"
    );
    assert_eq!(pose["y"].as_f64().unwrap(), last.y);
    assert_eq!(pose["theta"].as_f64().unwrap(), last.theta);
    assert_eq!(pose["agv_position"]["positionInitialized"], true);
    assert_ne!(pose["status"], "tracking", "no fix since the restart");
    let (status, traj) = app.get("/v1/robots/rb-1/trajectory?limit=1000").await;
    assert_eq!(status, StatusCode::OK, "{traj}");
    let rows = traj["poses"].as_array().unwrap();
    assert!(
        rows.len() >= 20,
        "history rows were flushed at shutdown: {}",
        rows.len()
    );
    let final_row = rows.last().unwrap();
    assert_eq!(
        final_row["x"].as_f64().unwrap(),
        last.x,
        "the last pose is in the history"
    );

    // The old token still works after the restart.
    let mut link = app.link("rb-1", &token, &robot).await;
    link.observe(robot.next_observation()).await.unwrap();
    assert!(pose_of(&link.answers().await.unwrap()).is_some());
    drop(link);
    app.stop().await;
}

#[tokio::test]
async fn a_session_resumed_after_a_restart_loses_no_odometry() {
    // Reference: one server sees all 120 observations without a gap.
    let map = asterism::synth::demo_map("hall", 4, 3, 2.0);
    let start = asterism_server::store::now_ns();
    let params = || asterism::synth::SynthParams {
        seed: 77,
        ..Default::default()
    };
    let reference = {
        let app = crate::harness::spawn_app().await;
        app.create_demo_map("hall").await;
        let token = app.register("rb-1", "hall").await;
        let mut robot = asterism::synth::SynthRobot::new(&map, params(), start);
        let mut link = app.link("rb-1", &token, &robot).await;
        let mut last = None;
        for _ in 0..120 {
            link.observe(robot.next_observation()).await.unwrap();
            last = pose_of(&link.answers().await.unwrap());
        }
        drop(link);
        app.stop().await;
        last.unwrap()
    };

    // The same robot, with the server stopped after 60 observations; the
    // edge buffers 60 more and replays them when the server is back.
    let (db, _dir) = crate::harness::fresh_db().await;
    let app = spawn_app_at(&db).await;
    app.create_demo_map("hall").await;
    let token = app.register("rb-1", "hall").await;
    let mut robot = asterism::synth::SynthRobot::new(&map, params(), start);
    let mut link = app.link("rb-1", &token, &robot).await;
    assert_eq!(link.applied, 0, "a new session");
    for _ in 0..60 {
        link.observe(robot.next_observation()).await.unwrap();
        link.answers().await.unwrap();
    }
    drop(link);
    app.stop().await;
    let buffered: Vec<_> = (0..60).map(|_| robot.next_observation()).collect();

    let app = spawn_app_at(&db).await;
    let mut link = app.link("rb-1", &token, &robot).await;
    assert_eq!(
        link.applied, 60,
        "the server remembers what the session applied"
    );
    let mut last = None;
    for obs in buffered {
        link.observe(obs).await.unwrap();
        last = pose_of(&link.answers().await.unwrap());
    }
    let last = last.unwrap();
    assert!(
        (last.x - reference.x).abs() < 1e-9,
        "{} vs {}",
        last.x,
        reference.x
    );
    assert!((last.y - reference.y).abs() < 1e-9);
    assert!((last.theta - reference.theta).abs() < 1e-9);
    assert_eq!(last.covariance.len(), 9);
    for (a, b) in last.covariance.iter().zip(&reference.covariance) {
        assert!((a - b).abs() < 1e-12, "{a} vs {b}");
    }
    drop(link);
    app.stop().await;
}

/// An edge that restarts numbers its observations afresh in a new session. What the server
/// acknowledges of the new session is what it stored of it, not what an earlier session reached:
/// here a server that writes its history only at shutdown acknowledges none of the new
/// session's observations while it runs, though the robot's stored pose is 60 observations into
/// the old session, and has them all stored once it stops.
#[tokio::test]
async fn a_new_session_is_acknowledged_only_as_far_as_it_is_stored() {
    let map = asterism::synth::demo_map("hall", 4, 3, 2.0);
    let (db, _dir) = crate::harness::fresh_db().await;
    let app = spawn_app_at(&db).await;
    app.create_demo_map("hall").await;
    let token = app.register("rb-1", "hall").await;
    let robot = |seed| {
        let params = asterism::synth::SynthParams {
            seed,
            ..Default::default()
        };
        asterism::synth::SynthRobot::new(&map, params, asterism_server::store::now_ns())
    };
    let mut first = robot(77);
    let mut link = app.link("rb-1", &token, &first).await;
    for _ in 0..60 {
        link.observe(first.next_observation()).await.unwrap();
        link.answers().await.unwrap();
    }
    drop(link);
    app.stop().await;

    // Nothing is written until the server stops: no flush tick within the test (the first is
    // at once, before the stream), no full batch.
    let app = spawn_app_at_with_config(&db, |c| {
        c.history.flush_interval_ms = 60_000;
        c.history.batch_rows = 100_000;
    })
    .await;
    let mut second = robot(78);
    let hello = second.hello("rb-1");
    assert_ne!(hello.session, first.hello("rb-1").session);
    let mut link = app.link("rb-1", &token, &second).await;
    assert_eq!(link.applied, 0, "a new session starts afresh");
    for _ in 0..30 {
        link.observe(second.next_observation()).await.unwrap();
        let answers = link.answers().await.unwrap();
        assert!(pose_of(&answers).is_some(), "{answers:?}");
    }
    assert_eq!(
        link.acked, 0,
        "nothing of the new session is stored yet, so nothing of it is acknowledged"
    );
    drop(link);
    app.stop().await;

    let app = spawn_app_at(&db).await;
    let link = app.link("rb-1", &token, &second).await;
    assert_eq!(
        link.applied, 30,
        "the new session's rows were stored at shutdown"
    );
    drop(link);
    app.stop().await;
}
