//! Robots over REST: registration, listing, the operator's pose, trajectory
//! queries, deletion.

use reqwest::StatusCode;
use serde_json::json;

use crate::harness::{pose_of, spawn_app, synth_robot};

#[tokio::test]
async fn robots_are_registered_listed_and_deleted() {
    let app = spawn_app().await;
    app.create_demo_map("hall").await;
    let token = app.register("wheelchair-1", "hall").await;
    assert!(token.starts_with("rt_") && token.len() > 60);

    let (status, robot) = app.get("/v1/robots/wheelchair-1").await;
    assert_eq!(status, StatusCode::OK);
    assert!(
        !robot.to_string().contains(&token),
        "the token is shown only once"
    );
    assert_eq!(robot["pose"]["status"], "uninitialized");
    assert_eq!(robot["pose"]["x"], json!(null));
    assert_eq!(robot["pose"]["agv_position"]["positionInitialized"], false);

    let again = json!({ "id": "wheelchair-1", "name": "Again", "map_id": "hall" });
    let (status, _) = app.post("/v1/robots", &again).await;
    assert_eq!(status, StatusCode::CONFLICT);
    let (status, body) = app
        .post(
            "/v1/robots",
            &json!({ "id": "r2", "name": "R", "map_id": "nowhere" }),
        )
        .await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(body["error"]["field"], "map_id");
    let (status, body) = app
        .post(
            "/v1/robots",
            &json!({ "id": "r 2", "name": "R", "map_id": "hall" }),
        )
        .await;
    assert_eq!(body["error"]["field"], "id", "{status} {body}");
    let (status, body) = app.get("/v1/robots/bad%20id").await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{body}");

    let (_, list) = app.get("/v1/robots").await;
    assert_eq!(list["robots"].as_array().unwrap().len(), 1);
    let (status, _) = app.delete("/v1/robots/wheelchair-1").await;
    assert_eq!(status, StatusCode::NO_CONTENT);
    let (status, _) = app.get("/v1/robots/wheelchair-1").await;
    assert_eq!(status, StatusCode::NOT_FOUND);
    app.stop().await;
}

/// An operator's pose is in the database when its answer comes (the next server to take the
/// robot continues from it), not a history flush later; and it leaves no lease behind.
#[tokio::test]
async fn an_operators_pose_is_stored_before_it_is_answered() {
    let (db, _dir) = crate::harness::fresh_db().await;
    let app = crate::harness::spawn_app_at(&db).await;
    app.create_demo_map("hall").await;
    app.register("rb-1", "hall").await;
    let (status, pose) = app
        .post(
            "/v1/robots/rb-1/pose",
            &json!({ "x": 2.25, "y": 1.5, "theta": 0.5 }),
        )
        .await;
    assert_eq!(status, StatusCode::OK, "{pose}");
    let store = asterism_server::store::Store::open(&db).await.unwrap();
    let stored = store.last_pose("rb-1").await.unwrap();
    let leases = store.leases().await.unwrap();
    store.close().await;
    let stored = stored.expect("the operator's pose is stored");
    assert_eq!((stored.x, stored.y, stored.theta), (2.25, 1.5, 0.5));
    let now = asterism_server::store::now_ns();
    assert!(
        leases.iter().all(|l| l.expires_ns <= now),
        "no lease held for a robot that streams nowhere: {leases:?}"
    );
    app.stop().await;
}

#[tokio::test]
async fn an_operator_sets_the_initial_pose() {
    let app = spawn_app().await;
    app.create_demo_map("hall").await;
    app.register("rb-1", "hall").await;
    let (status, pose) = app
        .post(
            "/v1/robots/rb-1/pose",
            &json!({ "x": 1.5, "y": -2.0, "theta": 4.0, "sigma_xy_m": 0.1 }),
        )
        .await;
    assert_eq!(status, StatusCode::OK, "{pose}");
    assert_eq!(pose["x"], 1.5);
    let theta = pose["theta"].as_f64().unwrap();
    assert!(
        (theta - (4.0 - 2.0 * std::f64::consts::PI)).abs() < 1e-12,
        "θ is wrapped: {theta}"
    );
    assert_eq!(pose["status"], "dead_reckoning");
    assert!((pose["covariance"][0].as_f64().unwrap() - 0.01).abs() < 1e-12);
    let (_, read) = app.get("/v1/robots/rb-1/pose").await;
    assert_eq!(read["x"], 1.5);

    let bad = [
        (json!({ "x": 1.0, "y": 0.0 }), "theta"),
        (
            json!({ "x": 1.0, "y": 0.0, "theta": 0.0, "sigma_xy_m": -1.0 }),
            "sigma_xy_m",
        ),
        (
            json!({ "x": 1.0, "y": 0.0, "theta": 0.0, "covariance": [1, 0, 0, 0, 1, 0, 0, 0] }),
            "covariance",
        ),
        (
            json!({ "x": 1.0, "y": 0.0, "theta": 0.0, "covariance": [1, 2, 0, 0, 1, 0, 0, 0, 1] }),
            "covariance",
        ),
        (json!({ "x": 1e9, "y": 0.0, "theta": 0.0 }), "x"),
    ];
    for (body, field) in bad {
        let (status, answer) = app.post("/v1/robots/rb-1/pose", &body).await;
        assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{answer}");
        assert!(
            answer["error"]["field"]
                .as_str()
                .unwrap()
                .starts_with(field),
            "{answer}"
        );
    }
    let (_, read) = app.get("/v1/robots/rb-1/pose").await;
    assert_eq!(read["x"], 1.5, "refused poses change nothing");
    app.stop().await;
}

#[tokio::test]
async fn trajectory_queries_filter_by_time_and_limit() {
    let app = spawn_app().await;
    let map = app.create_demo_map("hall").await;
    let token = app.register("rb-1", "hall").await;
    let mut robot = synth_robot(&map, 3);
    let mut link = app.link("rb-1", &token, &robot).await;
    for _ in 0..60 {
        link.observe(robot.next_observation()).await.unwrap();
        assert!(pose_of(&link.answers().await.unwrap()).is_some());
    }
    // The history writer flushes every 500 ms by default.
    let mut rows = Vec::new();
    for _ in 0..50 {
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
        let (_, t) = app.get("/v1/robots/rb-1/trajectory").await;
        rows = t["poses"].as_array().unwrap().clone();
        if rows.len() >= 10 {
            break;
        }
    }
    // One row per 100 ms of capture time (history.min_interval_ms) over 2 s.
    assert!((15..=25).contains(&rows.len()), "{} rows", rows.len());
    let (status, empty) = app
        .get("/v1/robots/rb-1/trajectory?since=&until=&limit=")
        .await;
    assert_eq!(
        status,
        StatusCode::OK,
        "empty values count as absent: {empty}"
    );
    let (_, limited) = app.get("/v1/robots/rb-1/trajectory?limit=3").await;
    assert_eq!(limited["poses"].as_array().unwrap().len(), 3);
    let since = rows[5]["stamp"].as_str().unwrap();
    let until = rows[8]["stamp"].as_str().unwrap();
    let (status, window) = app
        .get(&format!(
            "/v1/robots/rb-1/trajectory?since={since}&until={until}"
        ))
        .await;
    assert_eq!(status, StatusCode::OK, "{window}");
    assert_eq!(
        window["poses"].as_array().unwrap().len(),
        4,
        "inclusive window"
    );
    for (query, field) in [
        ("limit=0", "limit"),
        ("since=yesterday", "since"),
        (
            "until=1970-01-01T00:00:00Z&since=2026-01-01T00:00:00Z",
            "until",
        ),
    ] {
        let (status, body) = app
            .get(&format!("/v1/robots/rb-1/trajectory?{query}"))
            .await;
        assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{query}: {body}");
        assert_eq!(body["error"]["field"], field);
    }
    drop(link);
    app.stop().await;
}
