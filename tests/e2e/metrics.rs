//! `GET /metrics` against a real server: the exposition parses with the Prometheus client
//! library's parsers (OpenMetrics when the scraper accepts it, else the classic text format), and
//! the counters move as a simulated robot streams.

use std::collections::HashMap;

use reqwest::StatusCode;

use crate::harness::{ADMIN_KEY, TestApp, spawn_app, synth_robot};
use crate::services::python;

/// Parses an exposition with `prometheus_client`'s OpenMetrics parser (strict: it refuses what
/// Prometheus would) or its classic text-format parser, and returns every sample as
/// `name{labels}` → value, plus `TYPE name` → 1 for each typed family.
fn parse(text: &str, openmetrics: bool) -> HashMap<String, f64> {
    let script = r#"
import sys
if sys.argv[1] == "openmetrics":
    from prometheus_client.openmetrics.parser import text_string_to_metric_families
else:
    from prometheus_client.parser import text_string_to_metric_families
for family in text_string_to_metric_families(sys.stdin.read()):
    print(f"TYPE {family.name} {family.type} 1")
    for s in family.samples:
        labels = ",".join(f'{k}="{v}"' for k, v in sorted(s.labels.items()))
        print(f"{s.name}{{{labels}}} {s.value}")
"#;
    let format = if openmetrics { "openmetrics" } else { "text" };
    let out = python(&["-c", script, format], text, None);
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

/// Scrapes as Prometheus does (accepting OpenMetrics) or as a classic text-format scraper.
async fn scrape_as(app: &TestApp, openmetrics: bool) -> HashMap<String, f64> {
    let mut req = app
        .client
        .get(format!("{}/metrics", app.base))
        .bearer_auth(ADMIN_KEY);
    if openmetrics {
        req = req.header(
            "accept",
            "application/openmetrics-text;version=1.0.0,text/plain;version=0.0.4;q=0.5",
        );
    }
    let res = req.send().await.unwrap();
    assert_eq!(res.status(), StatusCode::OK);
    let ct = res.headers()["content-type"].to_str().unwrap().to_owned();
    let want = if openmetrics {
        "application/openmetrics-text"
    } else {
        "text/plain; version=0.0.4"
    };
    assert!(ct.starts_with(want), "{ct}");
    let text = res.text().await.unwrap();
    tokio::task::spawn_blocking(move || parse(&text, openmetrics))
        .await
        .unwrap()
}

pub(crate) async fn scrape(app: &TestApp) -> HashMap<String, f64> {
    scrape_as(app, true).await
}

pub(crate) fn value(samples: &HashMap<String, f64>, key: &str) -> f64 {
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

    // A classic text-format scraper reads the same counters, typed.
    let classic = scrape_as(&app, false).await;
    assert_eq!(
        value(&classic, "asterism_observations_received_total{}"),
        61.0
    );
    assert!(
        classic.contains_key("TYPE asterism_observations_received counter"),
        "{classic:#?}"
    );
    assert!(classic.contains_key("TYPE asterism_observation_publish_latency_seconds histogram"));
    drop(link);
    app.stop().await;
}
