//! `GET /metrics` against a real server: the exposition parses with the Prometheus client
//! library's OpenMetrics parser, and the counters move as a simulated robot streams.

use std::collections::HashMap;
use std::process::Command;

use reqwest::StatusCode;

use crate::harness::{ADMIN_KEY, TestApp, spawn_app, synth_robot};

/// Parses an exposition with `prometheus_client.openmetrics.parser` (strict: it refuses what
/// Prometheus would) and returns every sample as `name{labels}` → value.
fn parse(text: &str) -> HashMap<String, f64> {
    let script = r#"
import sys
from prometheus_client.openmetrics.parser import text_string_to_metric_families
for family in text_string_to_metric_families(sys.stdin.read()):
    for s in family.samples:
        labels = ",".join(f'{k}="{v}"' for k, v in sorted(s.labels.items()))
        print(f"{s.name}{{{labels}}} {s.value}")
"#;
    let mut child = Command::new(asterism::bench::vision::peer::python())
        .args(["-c", script])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("python runs; run tools/python-env.sh first");
    use std::io::Write;
    child
        .stdin
        .take()
        .unwrap()
        .write_all(text.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "the parser refused the exposition: {}\n{text}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .filter_map(|l| {
            let (k, v) = l.rsplit_once(' ')?;
            Some((k.to_owned(), v.parse().ok()?))
        })
        .collect()
}

async fn scrape(app: &TestApp) -> HashMap<String, f64> {
    let res = app
        .client
        .get(format!("{}/metrics", app.base))
        .bearer_auth(ADMIN_KEY)
        .send()
        .await
        .unwrap();
    assert_eq!(res.status(), StatusCode::OK);
    let ct = res.headers()["content-type"].to_str().unwrap().to_owned();
    assert!(ct.starts_with("application/openmetrics-text"), "{ct}");
    let text = res.text().await.unwrap();
    tokio::task::spawn_blocking(move || parse(&text))
        .await
        .unwrap()
}

fn value(samples: &HashMap<String, f64>, key: &str) -> f64 {
    *samples
        .get(key)
        .unwrap_or_else(|| panic!("no sample {key} in {samples:#?}"))
}

#[tokio::test]
async fn the_counters_move_as_a_robot_streams_and_the_scrape_parses() {
    let app = spawn_app().await;
    let (status, _) = app.get("/metrics").await;
    assert_eq!(status, StatusCode::OK, "the harness sends the admin key");
    let anonymous = reqwest::get(format!("{}/metrics", app.base)).await.unwrap();
    assert_eq!(anonymous.status(), StatusCode::UNAUTHORIZED);

    let map = app.create_demo_map("hall").await;
    let token = app.register("amr-1", "hall").await;
    let before = scrape(&app).await;
    assert_eq!(
        value(&before, "asterism_observations_received_total{}"),
        0.0
    );
    assert_eq!(value(&before, r#"asterism_robots{state="offline"}"#), 1.0);

    let mut robot = synth_robot(&map, 5);
    let mut link = app.link("amr-1", &token, &robot).await;
    for _ in 0..60 {
        link.observe(robot.next_observation()).await.unwrap();
        link.answers().await.unwrap();
    }
    let mut stale = robot.next_observation();
    stale.seq = 1; // already applied: refused as out of order
    link.observe(stale).await.unwrap();
    link.answers().await.unwrap();

    let after = scrape(&app).await;
    assert_eq!(
        value(&after, "asterism_observations_received_total{}"),
        61.0
    );
    assert_eq!(value(&after, "asterism_observations_applied_total{}"), 60.0);
    assert_eq!(
        value(
            &after,
            r#"asterism_observations_refused_total{reason="out_of_order"}"#
        ),
        1.0
    );
    assert_eq!(
        value(
            &after,
            r#"asterism_robot_observations_total{robot="amr-1"}"#
        ),
        60.0
    );
    assert_eq!(
        value(
            &after,
            "asterism_observation_publish_latency_seconds_count{}"
        ),
        60.0
    );
    assert!(
        value(
            &after,
            r#"asterism_landmark_fixes_total{reason="accepted"}"#
        ) > 30.0
    );
    assert_eq!(value(&after, "asterism_edges_connected{}"), 1.0);
    assert_eq!(value(&after, r#"asterism_robots{state="online"}"#), 1.0);
    drop(link);
    app.stop().await;
}
