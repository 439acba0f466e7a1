//! Survey sessions end to end: a simulated robot drives a lawnmower path under the static lab's
//! 25 landmarks and streams its rendered, detected LEDs over gRPC while a survey of the map
//! records; the survey is solved from one reference landmark, its proposal compared with the
//! lab's surveyed positions, applied, and the replaced map read back as a version.

use std::path::Path;

use asterism_edge::agent::{SimAgent, calibrate_colours};
use asterism_edge::sim::scenario::Scenario;
use asterism_edge::sim::scenarios;
use asterism_localize::survey::group;
use nalgebra::Vector3;
use reqwest::StatusCode;
use serde_json::{Value, json};

use crate::harness::{TestApp, spawn_app};
use crate::metrics::{scrape, value};
use crate::stream_events::Subscriber;

/// The static lab, lamps off, with its robot driving three rows under the grid at 0.5 m/s.
pub(crate) fn scenario() -> Scenario {
    let mut s = Scenario::parse(scenarios::STATIC_LAB, Path::new(".")).expect("scenario parses");
    s.robot.start = [0.3, 0.6, 0.0];
    s.robot.waypoints = vec![[5.7, 0.6], [5.7, 3.0], [0.3, 3.0], [0.3, 5.4], [5.7, 5.4]];
    // The lab's lamps sit on scl-09 and scl-19 and drown their LEDs; here they are off.
    s.lighting.lamps_on = false;
    s.duration_s = 0.0;
    s
}

/// Streams every frame of the scenario's robot as `surveyor`; returns how many were sent.
pub(crate) async fn drive(app: &TestApp, s: &Scenario, token: &str) -> usize {
    drive_as(app, s, "surveyor", token).await
}

/// Streams every frame of the scenario's robot as `robot_id`; returns how many were sent.
pub(crate) async fn drive_as(app: &TestApp, s: &Scenario, robot_id: &str, token: &str) -> usize {
    let palette = calibrate_colours(s).expect("colours calibrate");
    let mut agent = SimAgent::with_palette(s, asterism_server::store::now_ns(), None, palette)
        .expect("simulated agent");
    let hello = agent.hello(robot_id, s);
    let mut session = asterism::link::open(app.grpc, token, hello)
        .await
        .expect("link");
    let mut sent = 0;
    while let Some(frame) = agent.next_frame().expect("frame") {
        session.observe(frame.observation).await.expect("observe");
        session.answers().await.expect("answers");
        sent += 1;
    }
    sent
}

/// (surveyed, installed) positions of every surveyed LED: the installed LED is the one of its
/// colour in the landmark of its name nearest to it (the simulator installs the map's LEDs with
/// its 2 mm survey error).
fn led_pairs(result: &Value, s: &Scenario) -> Vec<(Vector3<f64>, Vector3<f64>)> {
    let doc = &s.map_document;
    let installed = asterism_edge::sim::render::installed_leds(s);
    let xyz = |v: &Value| {
        Vector3::new(
            v["x"].as_f64().unwrap(),
            v["y"].as_f64().unwrap(),
            v["z"].as_f64().unwrap(),
        )
    };
    result["leds"]
        .as_array()
        .unwrap()
        .iter()
        .map(|led| {
            let p = xyz(led);
            let t = installed
                .iter()
                .filter(|(l, i, _)| {
                    let lm = &doc.landmarks[*l];
                    led["landmark"] == lm.id.as_str()
                        && led["colour"] == lm.leds[*i].colour.as_str()
                })
                .map(|(_, _, t)| *t)
                .min_by(|a, b| (a - p).norm().total_cmp(&(b - p).norm()))
                .expect("an installed LED of its landmark and colour");
            (p, t)
        })
        .collect()
}

fn rms(pairs: &[(Vector3<f64>, Vector3<f64>)]) -> f64 {
    (pairs
        .iter()
        .map(|(a, b)| (a - b).norm_squared())
        .sum::<f64>()
        / pairs.len() as f64)
        .sqrt()
}

/// RMS error of the (surveyed, installed) pairs after the planar fit onto the truth (the map's
/// shape) and as they are (the map's frame), m.
fn shape_and_frame_rms(pairs: &[(Vector3<f64>, Vector3<f64>)]) -> (f64, f64) {
    let (from, to): (Vec<_>, Vec<_>) = pairs.iter().copied().unzip();
    let fit = group::rigid_2d(&from, &to).unwrap();
    let aligned: Vec<_> = pairs
        .iter()
        .map(|(a, b)| (group::transform_point(&fit, a), *b))
        .collect();
    (rms(&aligned), rms(pairs))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_survey_records_a_drive_solves_it_and_applies_it_as_a_new_version() {
    let app = spawn_app().await;
    let s = scenario();
    let doc = serde_json::to_value(&s.map_document).unwrap();
    let (status, body) = app.post("/v1/maps", &doc).await;
    assert_eq!(status, StatusCode::CREATED, "{body}");
    let token = app.register("surveyor", "lab").await;

    // Refusals name their field.
    let (status, body) = app
        .post("/v1/maps/lab/surveys", &json!({"references": ["nope"]}))
        .await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{body}");
    assert!(body.to_string().contains("references[0]"), "{body}");
    let (status, body) = app
        .post("/v1/maps/lab/surveys", &json!({"ceiling_height_m": -1.0}))
        .await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{body}");

    let (status, survey) = app
        .post("/v1/maps/lab/surveys", &json!({"references": ["scl-13"]}))
        .await;
    assert_eq!(status, StatusCode::CREATED, "{survey}");
    assert_eq!(survey["status"], "recording");
    let id = survey["id"].as_str().unwrap().to_owned();
    let (status, _) = app.post("/v1/maps/lab/surveys", &json!({})).await;
    assert_eq!(
        status,
        StatusCode::CONFLICT,
        "one survey records a map at a time"
    );

    let sent = drive(&app, &s, &token).await;
    let path = format!("/v1/maps/lab/surveys/{id}");
    let (_, progress) = app.get(&path).await;
    assert_eq!(progress["robots"], 1, "{progress}");
    // The site is as mapped: a full run gives no false report.
    let (_, health) = app.get("/v1/maps/lab/health").await;
    let judged = health["landmarks"].as_array().unwrap();
    assert!(
        judged
            .iter()
            .all(|l| l["status"] == "ok" || l["status"] == "unobserved"),
        "{health}"
    );
    assert!(
        judged.iter().filter(|l| l["status"] == "ok").count() >= 10,
        "{health}"
    );
    assert!(
        health["appeared"].as_array().unwrap().is_empty(),
        "{health}"
    );

    // Solving right away: the frames still on their way to the database are stored first.
    let (status, solved) = app.post(&format!("{path}/solve"), &json!({})).await;
    assert_eq!(status, StatusCode::OK, "{solved}");
    assert_eq!(
        solved["frames"].as_u64(),
        Some(sent as u64),
        "every applied observation is recorded"
    );
    assert_eq!(solved["status"], "solved", "{}", solved["error"]);
    let result = &solved["result"];
    assert_eq!(result["anchored_to"], json!(["scl-13"]));
    assert_eq!(result["map"]["landmarks"].as_array().unwrap().len(), 25);
    let pairs = led_pairs(result, &s);
    assert_eq!(pairs.len(), 75, "every LED once");
    // The map's shape (after the planar fit onto the truth) is within a centimetre:
    // rocking and the camera's 0.2 % focal-length error are what is left, which only a tilt per
    // keyframe and self-calibration would remove. In the reference's frame it is as good as one
    // 20 cm landmark fixes the heading (±0.01 rad at σ 2 mm per LED: centimetres at 3 m).
    let (shape, anchored) = shape_and_frame_rms(&pairs);
    eprintln!(
        "survey: LED RMS error {:.1} mm (shape) / {:.1} mm (reference frame) over 75 LEDs, {} keyframes, {} bearings, solved in {:.2} s",
        shape * 1e3,
        anchored * 1e3,
        result["keyframes"],
        result["bearings"],
        result["solve_s"].as_f64().unwrap()
    );
    assert!(
        shape < 0.01 && anchored < 0.03,
        "shape {shape} m, anchored {anchored} m"
    );
    let changes = result["changes"].as_array().unwrap();
    assert!(
        changes
            .iter()
            .all(|c| c["change"] != "added" && c["change"] != "not_seen"),
        "{changes:?}"
    );

    let (status, applied) = app.post(&format!("{path}/apply"), &json!({})).await;
    assert_eq!(status, StatusCode::OK, "{applied}");
    let previous = applied["previous_version"].as_i64().unwrap();
    assert!(applied["version"].as_i64().unwrap() > previous);
    let (status, old) = app.get(&format!("/v1/maps/lab/versions/{previous}")).await;
    assert_eq!(status, StatusCode::OK);
    assert_eq!(
        old["landmarks"], doc["landmarks"],
        "the replaced map is kept as it was"
    );
    let (status, _) = app.post(&format!("{path}/apply"), &json!({})).await;
    assert_eq!(status, StatusCode::CONFLICT, "a survey is applied once");
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_robots_survey_overlapping_parts_of_the_lab_into_one_map() {
    let app = spawn_app().await;
    let s = scenario();
    let doc = serde_json::to_value(&s.map_document).unwrap();
    let (status, body) = app.post("/v1/maps", &doc).await;
    assert_eq!(status, StatusCode::CREATED, "{body}");
    let (token_a, token_b) = (
        app.register("surveyor-a", "lab").await,
        app.register("surveyor-b", "lab").await,
    );
    // Robot A drives the first two rows; robot B starts elsewhere, facing the other way, and
    // drives the last row: both see the landmarks between (y = 4.2). Each odometry starts at
    // its own origin; the survey knows neither start.
    let mut a = s.clone();
    a.robot.waypoints = vec![[5.7, 0.6], [5.7, 3.0], [0.3, 3.0]];
    let mut b = s.clone();
    b.seed += 1;
    b.robot.start = [5.7, 5.4, std::f64::consts::PI];
    b.robot.waypoints = vec![[0.3, 5.4]];
    let (_, survey) = app
        .post("/v1/maps/lab/surveys", &json!({"references": ["scl-13"]}))
        .await;
    let path = format!("/v1/maps/lab/surveys/{}", survey["id"].as_str().unwrap());
    let (sent_a, sent_b) = tokio::join!(
        drive_as(&app, &a, "surveyor-a", &token_a),
        drive_as(&app, &b, "surveyor-b", &token_b)
    );
    let (status, solved) = app.post(&format!("{path}/solve"), &json!({})).await;
    assert_eq!(status, StatusCode::OK, "{solved}");
    assert_eq!(solved["status"], "solved", "{}", solved["error"]);
    assert_eq!(solved["frames"].as_u64(), Some((sent_a + sent_b) as u64));
    assert_eq!(solved["robots"], 2, "{solved}");
    let result = &solved["result"];
    assert_eq!(result["robots"], 2, "both robots placed");
    assert_eq!(result["unplaced_robots"], json!([]));
    assert_eq!(result["anchored_to"], json!(["scl-13"]));
    // Every landmark whole and every LED once, whichever robots saw it.
    let landmarks = result["map"]["landmarks"].as_array().unwrap();
    assert_eq!(landmarks.len(), 25, "{landmarks:?}");
    assert!(
        landmarks
            .iter()
            .all(|l| l["leds"].as_array().unwrap().len() == 3)
    );
    let pairs = led_pairs(result, &s);
    assert_eq!(pairs.len(), 75, "every LED once");
    let (shape, anchored) = shape_and_frame_rms(&pairs);
    eprintln!(
        "two-robot survey: LED RMS error {:.1} mm (shape) / {:.1} mm (reference frame) over 75 LEDs, {} + {} frames, {} keyframes, {} bearings, solved in {:.2} s",
        shape * 1e3,
        anchored * 1e3,
        sent_a,
        sent_b,
        result["keyframes"],
        result["bearings"],
        result["solve_s"].as_f64().unwrap()
    );
    // The one-robot drive's bounds (1 cm shape, 3 cm in the reference's frame) with a margin.
    assert!(
        shape < 0.012 && anchored < 0.035,
        "shape {shape} m, anchored {anchored} m"
    );
    app.stop().await;
}

/// The map the server is given differs from the site: `scl-08` hangs 30 cm east of where the
/// map has it, a landmark of the map (`ghost`) is not there, and `scl-20` is missing from the map.
fn changed_map(s: &Scenario) -> asterism_model::map::MapDocument {
    use asterism_model::map::{Landmark, Led};
    let mut doc = s.map_document.clone();
    doc.landmarks.retain(|l| l.id != "scl-20");
    for l in doc.landmarks.iter_mut().filter(|l| l.id == "scl-08") {
        l.leds.iter_mut().for_each(|d| d.x -= 0.3);
    }
    let led = |colour: &str, x: f64, y: f64| Led {
        colour: colour.into(),
        x,
        y,
        z: 2.8,
    };
    doc.landmarks.push(Landmark {
        id: "ghost".into(),
        leds: vec![
            led("red", 2.4, 0.6),
            led("green", 2.6, 0.6),
            led("red", 2.4, 0.72),
        ],
    });
    doc
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn map_health_reports_a_dead_a_moved_and_a_new_landmark_after_one_pass() {
    let app = spawn_app().await;
    let s = scenario();
    let (status, body) = app
        .post("/v1/maps", &serde_json::to_value(changed_map(&s)).unwrap())
        .await;
    assert_eq!(status, StatusCode::CREATED, "{body}");
    let token = app.register("surveyor", "lab").await;
    let (status, before) = app.get("/v1/maps/lab/health").await;
    assert_eq!(status, StatusCode::OK);
    assert!(
        before["landmarks"]
            .as_array()
            .unwrap()
            .iter()
            .all(|l| l["status"] == "unobserved"),
        "nothing judged before any robot drove: {before}"
    );
    // The live stream of the map tells of the changes as they are found.
    let mut subscriber = Subscriber::open(&app, "map=lab&max_hz=1", None).await;
    let watcher = tokio::spawn(async move {
        loop {
            let e = subscriber.next().await;
            let d = &e.data;
            if e.event == "map_health"
                && d["died"] == json!(["ghost"])
                && d["moved"] == json!(["scl-08"])
                && d["appeared"] == 1
            {
                return e.data;
            }
        }
    });
    drive(&app, &s, &token).await;
    let event = tokio::time::timeout(std::time::Duration::from_secs(5), watcher)
        .await
        .expect("a map_health event within 5 s of the drive")
        .unwrap();
    assert_eq!(event["map_id"], "lab", "{event}");
    let samples = scrape(&app).await;
    for (status, n) in [("died", 1.0), ("moved", 1.0)] {
        let key = format!("asterism_map_landmarks{{map=\"lab\",status=\"{status}\"}}");
        assert_eq!(value(&samples, &key), n, "{key}");
    }
    assert_eq!(
        value(&samples, "asterism_map_appeared_landmarks{map=\"lab\"}"),
        1.0
    );
    let (_, report) = app.get("/v1/maps/lab/health").await;
    let status_of = |id: &str| {
        report["landmarks"]
            .as_array()
            .unwrap()
            .iter()
            .find(|l| l["id"] == id)
            .unwrap_or_else(|| panic!("{id} in {report}"))
            .clone()
    };
    assert_eq!(status_of("ghost")["status"], "died", "{report}");
    let moved = status_of("scl-08");
    assert_eq!(moved["status"], "moved", "{report}");
    let dx = moved["moved_by_m"][0].as_f64().unwrap();
    let dy = moved["moved_by_m"][1].as_f64().unwrap();
    assert!(
        (dx - 0.3).abs() < 0.08 && dy.abs() < 0.08,
        "moved by ({dx}, {dy})"
    );
    let appeared = report["appeared"].as_array().unwrap();
    assert_eq!(appeared.len(), 1, "{report}");
    let (x, y) = (
        appeared[0]["x"].as_f64().unwrap(),
        appeared[0]["y"].as_f64().unwrap(),
    );
    assert!((x - 4.27).hypot(y - 5.44) < 0.15, "appeared at ({x}, {y})");
    // Nothing else is reported: every other landmark is ok or not judged.
    let others_fine = report["landmarks"].as_array().unwrap().iter().all(|l| {
        l["id"] == "ghost"
            || l["id"] == "scl-08"
            || l["status"] == "ok"
            || l["status"] == "unobserved"
    });
    assert!(others_fine, "{report}");
    let mut subscriber = Subscriber::open(&app, "map=lab&max_hz=1", None).await;
    let (status, _) = app.delete("/v1/maps/lab/health").await;
    assert_eq!(status, StatusCode::NO_CONTENT);
    // The streams hear that the verdicts are gone.
    let cleared = tokio::time::timeout(std::time::Duration::from_secs(5), async {
        loop {
            let e = subscriber.next().await;
            if e.event == "map_health" {
                return e.data;
            }
        }
    })
    .await
    .expect("a map_health event after the reset");
    assert_eq!(
        (&cleared["died"], &cleared["moved"], &cleared["appeared"]),
        (&json!([]), &json!([]), &json!(0)),
        "{cleared}"
    );
    let (_, after) = app.get("/v1/maps/lab/health").await;
    assert!(after["appeared"].as_array().unwrap().is_empty());
    app.stop().await;
}
