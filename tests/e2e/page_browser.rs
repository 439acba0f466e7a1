//! The live map page in a real browser: headless Chromium, driven over WebDriver by chromedriver
//! (Debian's `chromium` and `chromium-driver`), loads `/` from a real server with a simulated
//! robot streaming, and the landmarks and the robot appear and the robot moves; with a solved
//! survey, the page draws its LEDs with their 2σ ellipses. Screenshots are saved under
//! `target/screenshots/` for a reviewer.

use std::path::PathBuf;
use std::time::Duration;

use asterism::bench::browser::Driver;
use fantoccini::Client;
use serde_json::{Value, json};

use asterism_edge::sim::scenario::Scenario;
use asterism_model::map::MapDocument;
use tokio::task::JoinHandle;

use crate::harness::{ADMIN_KEY, TestApp, spawn_app, synth_robot};
use crate::surveys;

/// Starts chromedriver (panics when it cannot: the test needs it).
pub(crate) async fn start_driver() -> Driver {
    Driver::start().await.unwrap_or_else(|e| panic!("{e:#}"))
}

/// A headless Chromium session of `width` × `height` CSS pixels.
pub(crate) async fn browser(driver: &Driver, width: u32, height: u32) -> Client {
    driver
        .browser(width, height)
        .await
        .unwrap_or_else(|e| panic!("{e:#}"))
}

/// Runs `script` in the page until it returns something other than null, for up to `secs` of
/// wall time (generous: the tests share two cores with the rest of the suite).
pub(crate) async fn wait_for(client: &Client, script: &str, secs: u64) -> Value {
    asterism::bench::browser::wait_for(client, script, secs)
        .await
        .unwrap_or_else(|e| panic!("{e:#}"))
}

/// The robot's drawn position (m) once it is `min_m` or more from `from`, within `secs`; the
/// page's position and the distance when it never gets that far.
async fn wait_until_moved(client: &Client, from: &Value, min_m: f64, secs: u64) -> Value {
    let xy = |v: &Value| (v[0].as_f64().unwrap(), v[1].as_f64().unwrap());
    let (x0, y0) = xy(from);
    let deadline = tokio::time::Instant::now() + Duration::from_secs(secs);
    let mut last = from.clone();
    while tokio::time::Instant::now() < deadline {
        let v = client.execute(ROBOT_XY, vec![]).await.expect("script runs");
        if !v.is_null() {
            let (x, y) = xy(&v);
            if (x - x0).hypot(y - y0) >= min_m {
                return v;
            }
            last = v;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let (x, y) = xy(&last);
    panic!(
        "the drawn robot moved only {:.3} m in {secs} s: {from} → {last}",
        (x - x0).hypot(y - y0)
    );
}

const DETAILS: &str = "const d = document.getElementById('robot-details'); \
     return d && d.textContent.includes('amr-1') ? d.textContent : null;";

/// Where robot amr-1's marker is painted, viewport CSS px (the map's canvas has no element per
/// robot: `window.asterismMap.drawn()` says where each robot is, from the map's top-left).
const ROBOT_AT: &str = "const d = window.asterismMap && asterismMap.drawn().find((r) => r.id === 'amr-1'); \
     if (!d) return null; const b = document.getElementById('map').getBoundingClientRect(); \
     return [Math.round(b.left + d.px), Math.round(b.top + d.py)];";

/// Clicks the map where the robot's marker is until the details panel shows it, and returns the
/// panel's text. The marker moves while WebDriver aims (under load a click can land beside it):
/// each try asks afresh where it is and clicks there, as a person would.
async fn click_robot(client: &Client) -> Value {
    let mut why = Vec::new();
    for _ in 0..8 {
        let clicked = match client.execute(ROBOT_AT, vec![]).await {
            Ok(at) if at.is_array() => click_at(client, &at).await,
            Ok(at) => Err(format!("not drawn: {at}")),
            Err(e) => Err(format!("where: {e}")),
        };
        for _ in 0..10 {
            let v = client.execute(DETAILS, vec![]).await.expect("script runs");
            if !v.is_null() {
                if !why.is_empty() {
                    eprintln!(
                        "page: the details showed after {} missed tries: {why:?}",
                        why.len()
                    );
                }
                return v;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        why.push(
            clicked
                .err()
                .unwrap_or_else(|| "clicked; no details".to_owned()),
        );
    }
    let html = client.source().await.unwrap_or_default();
    panic!("clicking the robot's marker never showed its details: {why:?}; the page:\n{html}");
}

/// A left click of the mouse at viewport point `at` ([x, y], CSS px).
async fn click_at(client: &Client, at: &Value) -> Result<(), String> {
    use fantoccini::actions::{InputSource, MOUSE_BUTTON_LEFT, MouseActions, PointerAction};
    let (x, y) = (at[0].as_f64().unwrap_or(0.0), at[1].as_f64().unwrap_or(0.0));
    let click = MouseActions::new("mouse".into())
        .then(PointerAction::MoveTo {
            duration: None,
            x,
            y,
        })
        .then(PointerAction::Down {
            button: MOUSE_BUTTON_LEFT,
        })
        .then(PointerAction::Up {
            button: MOUSE_BUTTON_LEFT,
        });
    client
        .perform_actions(click)
        .await
        .map_err(|e| format!("click at {at}: {e}"))
}

/// Streams a synthetic robot's observations at its own frame rate (30 Hz) until aborted.
fn drive(app: &TestApp, map: &MapDocument, robot_id: &str, token: &str) -> JoinHandle<()> {
    let (grpc, mut robot) = (app.grpc, synth_robot(map, 21));
    let (robot_id, token) = (robot_id.to_owned(), token.to_owned());
    tokio::spawn(async move {
        let hello = robot.hello(&robot_id);
        let mut link = asterism::link::open(grpc, &token, hello)
            .await
            .expect("the link opens");
        let mut tick = tokio::time::interval(Duration::from_millis(33));
        loop {
            tick.tick().await;
            if link.observe(robot.next_observation()).await.is_err() {
                return;
            }
            let _ = link.answers().await;
        }
    })
}

/// Where the screenshots go: `target/screenshots/`.
pub(crate) fn screenshot_dir() -> PathBuf {
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target"));
    let dir = target.join("screenshots");
    std::fs::create_dir_all(&dir).expect("screenshot directory");
    dir
}

/// Robot amr-1's pose as the map last painted it, [x, y] m, or null before it is drawn.
const ROBOT_XY: &str = "const d = window.asterismMap && asterismMap.drawn().find((r) => r.id === 'amr-1'); \
     return d ? [d.x, d.y] : null;";

/// The canvas's alpha (0–255) where robot amr-1 is, or null before it is drawn.
const MARKER_ALPHA: &str = "const d = window.asterismMap && asterismMap.drawn().find((r) => r.id === 'amr-1'); \
     if (!d) return null; const c = document.getElementById('robot-canvas'), k = c.width / c.clientWidth; \
     return c.getContext('2d').getImageData(Math.round(d.px * k), Math.round(d.py * k), 1, 1).data[3];";

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_map_page_shows_the_landmarks_and_a_moving_robot() {
    let app = spawn_app().await;
    let map = app.create_demo_map("hall").await;
    let token = app.register("amr-1", "hall").await;
    let bay = json!({ "id": "east-bay", "name": "East bay", "landmarks": ["scl-03", "scl-07"],
        "region": [[5.0, -0.6], [6.8, -0.6], [6.8, 4.6], [5.0, 4.6]] });
    let (status, body) = app.post("/v1/maps/hall/places", &bay).await;
    assert_eq!(status, 201, "{body}");
    let driving = drive(&app, &map, "amr-1", &token);

    let driver = start_driver().await;
    let client = browser(&driver, 1280, 800).await;
    client
        .goto(&format!("{}/#key={ADMIN_KEY}", app.base))
        .await
        .expect("the page loads");

    // The key leaves the address bar, and the stream goes live.
    let url = client.current_url().await.unwrap();
    assert!(!url.as_str().contains(ADMIN_KEY), "{url}");
    wait_for(
        &client,
        "const s = document.getElementById('stream-state'); \
         return s && s.textContent.trim() === 'live' ? true : null;",
        30,
    )
    .await;

    // Every landmark of the map, with its LEDs.
    let ids = wait_for(
        &client,
        "const ids = [...document.querySelectorAll('#map g.landmark')].map(g => g.dataset.id); \
         return ids.length ? ids.sort() : null;",
        30,
    )
    .await;
    let mut expected: Vec<&str> = map.landmarks.iter().map(|l| l.id.as_str()).collect();
    expected.sort();
    assert_eq!(ids, json!(expected));
    let leds = client
        .execute(
            "return document.querySelectorAll('#map g.landmark circle.led').length;",
            vec![],
        )
        .await
        .unwrap();
    let total: usize = map.landmarks.iter().map(|l| l.leds.len()).sum();
    assert_eq!(leds, json!(total));

    // The place's region, with its name.
    wait_for(
        &client,
        "return document.querySelector('#regions [data-id=\"east-bay\"]') \
             && document.getElementById('map').textContent.includes('East bay') ? true : null;",
        30,
    )
    .await;

    // The robot appears and moves (0.5 m/s on its circle, 1 m in 2 s at full speed: the wait
    // leaves room for a loaded machine, where the simulated robot streams more slowly).
    let first = wait_for(&client, ROBOT_XY, 30).await;
    let later = wait_until_moved(&client, &first, 0.3, 30).await;
    eprintln!("page: the drawn robot went from {first} to {later}");
    // The canvas is painted there: its marker covers the robot's position.
    let alpha = wait_for(&client, MARKER_ALPHA, 10).await;
    assert!(
        alpha.as_f64().unwrap() > 200.0,
        "the marker's alpha {alpha}"
    );

    // Clicking it shows its details.
    let details = click_robot(&client).await;
    assert!(details.as_str().unwrap().contains("amr-1"), "{details}");

    let png = client.screenshot().await.expect("a screenshot");
    let file = screenshot_dir().join("map-page.png");
    std::fs::write(&file, &png).expect("screenshot written");
    assert!(png.starts_with(b"\x89PNG"), "{}", file.display());

    client.close().await.expect("the session closes");
    drop(driver);
    driving.abort();
    app.stop().await;
}

/// The survey lab's robot on its first row only (y = 0.6 m, under five landmarks): about 12 s,
/// some 360 frames.
fn one_row() -> Scenario {
    let mut s = surveys::scenario();
    s.robot.waypoints = vec![[5.7, 0.6]];
    s
}

/// The 2σ semi-axes (major, minor) of a horizontal covariance `[xx, xy, yy]` (m²), metres: twice
/// the square roots of its eigenvalues.
fn semi_axes_2sigma([xx, xy, yy]: [f64; 3]) -> (f64, f64) {
    let (mid, rad) = ((xx + yy) / 2.0, ((xx - yy) / 2.0).hypot(xy));
    (
        2.0 * (mid + rad).max(0.0).sqrt(),
        2.0 * (mid - rad).max(0.0).sqrt(),
    )
}

/// The survey LEDs drawn (their test hooks and tooltip), or null while there are none.
const SURVEY_LEDS: &str = "const els = [...document.querySelectorAll('#map .survey-led')]; \
     return els.length ? els.map(e => ({ landmark: e.dataset.landmark, colour: e.dataset.colour, \
         x: parseFloat(e.dataset.x), y: parseFloat(e.dataset.y), \
         rx: parseFloat(e.dataset.rx), ry: parseFloat(e.dataset.ry), title: e.textContent })) \
         : null;";

/// True once no survey is drawn (no ellipse, no marker, no survey line), else null.
const NO_SURVEY: &str = "return !document.querySelector('#map .survey-led, #map .survey-mark') \
         && document.getElementById('survey-info').hidden ? true : null;";

fn f64_of(v: &Value, k: &str) -> f64 {
    v[k].as_f64()
        .unwrap_or_else(|| panic!("`{k}` is not a number in {v}"))
}

/// Every LED of the survey result's `leds` is drawn once, where the result has it, with the 2σ
/// ellipse of its horizontal covariance and a tooltip naming it.
fn assert_drawn_as_surveyed(drawn: &Value, leds: &[Value]) {
    let drawn = drawn.as_array().expect("a list of drawn LEDs");
    assert_eq!(
        drawn.len(),
        leds.len(),
        "one ellipse per surveyed LED: {drawn:?}"
    );
    let mut left: Vec<&Value> = drawn.iter().collect();
    for led in leds {
        let at = left
            .iter()
            .position(|d| {
                d["landmark"] == led["landmark"]
                    && d["colour"] == led["colour"]
                    && (f64_of(d, "x") - f64_of(led, "x")).abs() < 1e-6
                    && (f64_of(d, "y") - f64_of(led, "y")).abs() < 1e-6
            })
            .unwrap_or_else(|| panic!("{led} is not drawn where surveyed: {left:?}"));
        let d = left.swap_remove(at);
        let cov: [f64; 3] = serde_json::from_value(led["cov_xy_m2"].clone()).expect("cov_xy_m2");
        let (major, minor) = semi_axes_2sigma(cov);
        let (rx, ry) = (f64_of(d, "rx"), f64_of(d, "ry"));
        assert!(rx >= ry && ry > 0.0, "{d}");
        assert!(
            (rx - major).abs() < 1e-6 && (ry - minor).abs() < 1e-6,
            "{d}: the 2σ semi-axes of {cov:?} are {major} and {minor} m"
        );
        let title = d["title"].as_str().unwrap_or_default();
        let (landmark, colour) = (
            led["landmark"].as_str().unwrap(),
            led["colour"].as_str().unwrap(),
        );
        assert!(
            title.contains(landmark) && title.contains(colour) && title.contains("mm"),
            "tooltip {title:?}"
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_page_draws_a_surveys_leds_with_their_ellipses() {
    let app = spawn_app().await;
    let s = one_row();
    let doc = serde_json::to_value(&s.map_document).unwrap();
    let (status, body) = app.post("/v1/maps", &doc).await;
    assert_eq!(status, 201, "{body}");
    let token = app.register("surveyor", "lab").await;
    // scl-11 hangs over the row: the result is in the map's frame, over the map's landmarks.
    let (status, survey) = app
        .post("/v1/maps/lab/surveys", &json!({"references": ["scl-11"]}))
        .await;
    assert_eq!(status, 201, "{survey}");
    let id = survey["id"].as_str().unwrap().to_owned();
    surveys::drive(&app, &s, &token).await;
    let (status, solved) = app
        .post(&format!("/v1/maps/lab/surveys/{id}/solve"), &json!({}))
        .await;
    assert_eq!(status, 200, "{solved}");
    assert_eq!(solved["status"], "solved", "{}", solved["error"]);
    let leds = solved["result"]["leds"].as_array().unwrap().clone();
    assert!(!leds.is_empty(), "{solved}");

    let driver = start_driver().await;
    let client = browser(&driver, 1280, 800).await;
    client
        .goto(&format!(
            "{}/#key={ADMIN_KEY}&map=lab&survey={id}",
            app.base
        ))
        .await
        .expect("the page loads");

    // The survey the URL names is drawn, and the picker shows it.
    let drawn = wait_for(&client, SURVEY_LEDS, 30).await;
    assert_eq!(drawn.as_array().unwrap().len(), leds.len(), "{drawn}");
    let picked = client
        .execute(
            "return document.getElementById('survey-select').value;",
            vec![],
        )
        .await
        .unwrap();
    assert_eq!(picked, json!(id));

    // "none" takes it away; picking the survey again fetches and draws it afresh.
    let picker = client
        .find(fantoccini::Locator::Css("#survey-select"))
        .await
        .expect("the survey picker");
    picker.select_by_value("").await.expect("a `none` option");
    wait_for(&client, NO_SURVEY, 30).await;
    picker
        .select_by_value(&id)
        .await
        .expect("the survey's option");
    let drawn = wait_for(&client, SURVEY_LEDS, 30).await;
    assert_drawn_as_surveyed(&drawn, &leds);
    let info = client
        .execute(
            "return document.getElementById('survey-info').textContent;",
            vec![],
        )
        .await
        .unwrap();
    assert!(
        info.as_str().unwrap_or_default().contains("true scale"),
        "{info}"
    );

    let png = client.screenshot().await.expect("a screenshot");
    let file = screenshot_dir().join("map-page-survey.png");
    std::fs::write(&file, &png).expect("screenshot written");
    assert!(png.starts_with(b"\x89PNG"), "{}", file.display());

    picker.select_by_value("").await.expect("a `none` option");
    wait_for(&client, NO_SURVEY, 30).await;

    client.close().await.expect("the session closes");
    drop(driver);
    app.stop().await;
}
