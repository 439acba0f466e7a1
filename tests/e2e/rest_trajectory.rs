//! A robot's history over REST: JSON pages that follow `next_cursor` to the end, and NDJSON and
//! CSV exports of a whole range beyond the page-size cap.

use std::time::Duration;

use reqwest::StatusCode;
use serde_json::Value;

use crate::harness::{ADMIN_KEY, TestApp, pose_of, spawn_app_with_config, synth_robot};

/// A server whose pages hold at most 5 rows, with every pose in the history, and a robot that
/// streamed `n` observations; returns once all `n` rows are stored.
async fn app_with_history(n: u64) -> TestApp {
    let app = spawn_app_with_config(|c| {
        c.limits.max_trajectory_rows = 5;
        c.history.min_interval_ms = 0;
        c.history.flush_interval_ms = 50;
    })
    .await;
    let map = app.create_demo_map("hall").await;
    let token = app.register("rb-1", "hall").await;
    let mut robot = synth_robot(&map, 5);
    let mut link = app.link("rb-1", &token, &robot).await;
    for _ in 0..n {
        link.observe(robot.next_observation()).await.unwrap();
        assert!(pose_of(&link.answers().await.unwrap()).is_some());
    }
    for _ in 0..100 {
        if export(&app, "format=ndjson").await.2.lines().count() as u64 >= n {
            return app;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let (status, _, body) = export(&app, "format=ndjson").await;
    panic!("the history never held {n} rows: {status} {body}");
}

/// The raw answer of a trajectory query: status, content type, body.
async fn export(app: &TestApp, query: &str) -> (StatusCode, String, String) {
    let url = format!("{}/v1/robots/rb-1/trajectory?{query}", app.base);
    let r = reqwest::Client::new()
        .get(url)
        .bearer_auth(ADMIN_KEY)
        .send()
        .await
        .unwrap();
    let status = r.status();
    let content_type = r
        .headers()
        .get("content-type")
        .map(|v| v.to_str().unwrap().to_owned())
        .unwrap_or_default();
    (status, content_type, r.text().await.unwrap())
}

#[tokio::test]
async fn pages_follow_the_cursor_and_exports_stream_the_whole_range() {
    let app = app_with_history(12).await;
    let mut stamps = Vec::new();
    let mut query = "limit=5".to_string();
    for _ in 0..10 {
        let (status, page) = app
            .get(&format!("/v1/robots/rb-1/trajectory?{query}"))
            .await;
        assert_eq!(status, StatusCode::OK, "{page}");
        let poses = page["poses"].as_array().unwrap();
        assert!(poses.len() <= 5);
        stamps.extend(
            poses
                .iter()
                .map(|p| p["stamp"].as_str().unwrap().to_owned()),
        );
        match &page["next_cursor"] {
            Value::String(c) => query = format!("limit=5&cursor={c}"),
            Value::Null => break,
            other => panic!("next_cursor {other}"),
        }
    }
    assert_eq!(stamps.len(), 12, "pages cover every row once");
    assert!(
        stamps.windows(2).all(|w| w[0] < w[1]),
        "oldest first: {stamps:?}"
    );

    let (status, content_type, ndjson) = export(&app, "format=ndjson").await;
    assert_eq!(status, StatusCode::OK);
    assert_eq!(content_type, "application/x-ndjson");
    let rows: Vec<Value> = ndjson
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rows.len(), 12, "beyond the 5-row page cap");
    let exported: Vec<&str> = rows.iter().map(|r| r["stamp"].as_str().unwrap()).collect();
    assert_eq!(exported, stamps);

    let (status, content_type, csv) = export(&app, "format=csv").await;
    assert_eq!(status, StatusCode::OK);
    assert!(content_type.starts_with("text/csv"), "{content_type}");
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("stamp,map_id,x,y,theta,status,covariance")
    );
    let first: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(first.len(), 7);
    assert_eq!((first[0], first[1]), (stamps[0].as_str(), "hall"));
    assert_eq!(first[6].split(' ').count(), 9, "the covariance's 9 values");
    assert_eq!(csv.lines().count(), 13);

    // A window of an export, from a cursor.
    let (_, page) = app.get("/v1/robots/rb-1/trajectory?limit=5").await;
    let cursor = page["next_cursor"].as_str().unwrap();
    let (_, _, rest) = export(&app, &format!("format=ndjson&cursor={cursor}")).await;
    assert_eq!(rest.lines().count(), 7);
    app.stop().await;
}

#[tokio::test]
async fn bad_formats_cursors_and_limits_name_the_parameter() {
    let app = app_with_history(2).await;
    for (query, field) in [
        ("format=xml", "format"),
        ("cursor=abc", "cursor"),
        ("format=csv&limit=3", "limit"),
        ("limit=6", "limit"),
    ] {
        let (status, body) = app
            .get(&format!("/v1/robots/rb-1/trajectory?{query}"))
            .await;
        assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{query}: {body}");
        assert_eq!(body["error"]["field"], field, "{query}");
    }
    app.stop().await;
}
