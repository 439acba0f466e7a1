//! The live map page at fleet scale in a real browser: 300 of `bench fleet`'s synthetic robots
//! stream to a real server (plus 6 that streamed and stopped, and 6 that never connected), and
//! the page keeps its labels apart, its summary in step with REST, its list in natural order, and
//! its search and status filter narrowing both the list and the map. Correctness only: the frame
//! rate and the heap over minutes are `asterism bench page`'s.

use std::collections::BTreeSet;
use std::time::Duration;

use asterism::bench::fleet_load::{FleetLoad, Registered, create_hall, register};
use fantoccini::{Client, Locator};
use serde_json::Value;

use crate::harness::{ADMIN_KEY, TestApp, spawn_app_with_config};
use crate::page_browser::{browser, screenshot_dir, start_driver, wait_for};

/// Robots streaming meanwhile, and their rate (Hz): correctness needs them moving, not fast
/// (the page's frame rate at 30 Hz is `bench page`'s), and the test shares its cores.
const FLEET: usize = 300;
const RATE_HZ: f64 = 1.0;
/// The test server's `filter.tracking_timeout_s`: longer than the default 2 s, so robots that
/// stream on two loaded cores stay tracking while the stopped ones dead-reckon.
const TRACKING_S: f64 = 8.0;
/// The test server's `filter.lost_after_s`: the stopped robots dead-reckon for the whole test
/// (the default 120 s can pass before the status filter is checked on a loaded machine).
const LOST_S: f64 = 3600.0;

/// Every visible text of the map (not hidden, not inside a hidden group) with its box (CSS px).
const VISIBLE_TEXTS: &str = "return [...document.querySelectorAll('#map text')].filter((e) => { \
       const cs = getComputedStyle(e); \
       return cs.visibility !== 'hidden' && cs.display !== 'none' && e.getClientRects().length \
         && e.textContent.trim(); }) \
     .map((e) => { const b = e.getBoundingClientRect(); \
       return { text: e.textContent, cls: e.getAttribute('class') || '', \
         x: b.left, y: b.top, w: b.width, h: b.height }; });";
/// The summary's counts: [[kind, value, count]…].
const SUMMARY: &str = "return [...document.querySelectorAll('#summary .chip')] \
     .map((b) => [b.dataset.filter, b.dataset.value, Number(b.dataset.count)]);";
/// The list's robots in order: [[id, name]…].
const LIST: &str = "return [...document.querySelectorAll('#robot-list li')] \
     .map((li) => [li.dataset.id, li.querySelector('.ri-name').textContent]);";
/// The stream rate the page asked for, pose events per robot per second, once it says.
const MAX_HZ: &str = "return Number(document.getElementById('conn').dataset.maxHz || 0) || null;";
/// The ids of the robots painted on the map, in the order the map has them (natural order; a
/// selected robot last).
const ON_MAP: &str = "return window.asterismMap.drawn().map((r) => r.id);";

/// The REST view of the map's robots: (id, status, connection).
async fn rest_robots(app: &TestApp) -> Vec<(String, String, String)> {
    let (status, body) = app.get("/v1/robots").await;
    assert_eq!(status, 200, "{body}");
    body["robots"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["map_id"] == "hall")
        .map(|r| {
            let s = r["pose"]["status"].as_str().unwrap_or("uninitialized");
            let c = r["connection"]["state"].as_str().unwrap_or("offline");
            (r["id"].as_str().unwrap().to_owned(), s.into(), c.into())
        })
        .collect()
}

/// Counts per (kind, value) as the summary shows them, from REST.
fn counts(robots: &[(String, String, String)]) -> BTreeSet<(String, String, u64)> {
    let mut out = BTreeSet::new();
    for s in ["tracking", "dead_reckoning", "lost", "uninitialized"] {
        let n = robots.iter().filter(|r| r.1 == s).count() as u64;
        out.insert(("status".to_owned(), s.to_owned(), n));
    }
    for c in ["online", "connection_broken", "offline"] {
        let n = robots.iter().filter(|r| r.2 == c).count() as u64;
        out.insert(("connection".to_owned(), c.to_owned(), n));
    }
    out
}

fn page_counts(v: &Value) -> BTreeSet<(String, String, u64)> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|c| {
            let s = |i: usize| c[i].as_str().unwrap().to_owned();
            (s(0), s(1), c[2].as_u64().unwrap())
        })
        .collect()
}

/// Polls until the page's summary equals REST's counts (statuses age while the test runs).
async fn assert_summary_matches_rest(app: &TestApp, client: &Client) {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    loop {
        let page = page_counts(&client.execute(SUMMARY, vec![]).await.unwrap());
        let rest = counts(&rest_robots(app).await);
        if page == rest {
            return;
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "the summary {page:?} never matched REST's {rest:?}"
        );
        tokio::time::sleep(Duration::from_millis(300)).await;
    }
}

/// No two visible texts of the map overlap (by more than half a pixel either way); the number
/// of visible robot and landmark labels.
async fn assert_no_overlap(client: &Client, when: &str) -> (usize, usize) {
    let texts = client.execute(VISIBLE_TEXTS, vec![]).await.unwrap();
    let t = texts.as_array().unwrap();
    let f = |v: &Value, k: &str| v[k].as_f64().unwrap();
    for (i, a) in t.iter().enumerate() {
        for b in &t[i + 1..] {
            let ox = (f(a, "x") + f(a, "w")).min(f(b, "x") + f(b, "w")) - f(a, "x").max(f(b, "x"));
            let oy = (f(a, "y") + f(a, "h")).min(f(b, "y") + f(b, "h")) - f(a, "y").max(f(b, "y"));
            assert!(ox <= 0.5 || oy <= 0.5, "{when}: {a} overlaps {b}");
        }
    }
    let of = |c: &str| {
        t.iter()
            .filter(|v| v["cls"].as_str().unwrap().contains(c))
            .count()
    };
    (of("r-label"), of("lm-label"))
}

/// Natural order of names: digit runs compare as numbers, the rest without case.
fn natural_key(s: &str) -> Vec<(String, u64)> {
    let mut out = Vec::new();
    let (mut text, mut digits) = (String::new(), String::new());
    for ch in s.chars() {
        if ch.is_ascii_digit() {
            digits.push(ch);
        } else {
            if !digits.is_empty() {
                out.push((std::mem::take(&mut text), digits.parse().unwrap()));
                digits.clear();
            }
            text.extend(ch.to_lowercase());
        }
    }
    out.push((text, digits.parse().unwrap_or(0)));
    out
}

/// The drawn robots' ids (`ON_MAP`: a list of ids), in the map's order.
fn map_order(v: &Value) -> Vec<String> {
    let list = v.as_array().unwrap().iter();
    list.map(|x| x.as_str().unwrap().to_owned()).collect()
}

/// The listed robots' ids (`LIST`: rows whose first item is the id), in the list's order.
fn list_order(v: &Value) -> Vec<String> {
    let list = v.as_array().unwrap().iter();
    list.map(|x| x[0].as_str().unwrap().to_owned()).collect()
}

/// Clicks the element `css` selects.
async fn click(client: &Client, css: &str) {
    client
        .find(Locator::Css(css))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
}

/// Waits until the list and the map show exactly the robots `want` gives (from REST's view), the
/// map in the list's order.
async fn assert_shows(
    app: &TestApp,
    client: &Client,
    want: impl Fn(&(String, String, String)) -> bool,
    what: &str,
) -> BTreeSet<String> {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(15);
    loop {
        let rest = rest_robots(app).await;
        let want: BTreeSet<String> = rest.into_iter().filter(|r| want(r)).map(|r| r.0).collect();
        let in_order = list_order(&client.execute(LIST, vec![]).await.unwrap());
        let on_map = map_order(&client.execute(ON_MAP, vec![]).await.unwrap());
        let list: BTreeSet<String> = in_order.iter().cloned().collect();
        let map: BTreeSet<String> = on_map.iter().cloned().collect();
        if list == want && map == want && on_map == in_order {
            return want;
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "{what}: the list shows {list:?}, the map {map:?}; wanted {want:?}"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// Robots that streamed for a while and stopped (dead reckoning, offline), the streaming
/// fleet, and robots that never connected (no pose, offline).
async fn fleet(app: &TestApp) -> (FleetLoad, Vec<Registered>) {
    let api = format!("{}/v1", app.base);
    let map = create_hall(&api, ADMIN_KEY, "hall").await.unwrap();
    let reg = |p, n, r| register(&api, ADMIN_KEY, "hall", (p, n), r);
    let parked = reg("parked", "Parked robot", FLEET..FLEET + 6)
        .await
        .unwrap();
    reg("idle", "Idle robot", FLEET + 6..FLEET + 12)
        .await
        .unwrap();
    let robots = reg("amr", "Bench robot", 0..FLEET).await.unwrap();
    let brief = FleetLoad::start(app.grpc, &map, &parked, 10.0)
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_secs(2)).await;
    brief.stop().await;
    let load = FleetLoad::start(app.grpc, &map, &robots, RATE_HZ)
        .await
        .unwrap();
    // The parked robots' last fix ages past the tracking limit and their links close.
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    while !rest_robots(app)
        .await
        .iter()
        .any(|r| r.1 == "dead_reckoning")
    {
        assert!(
            tokio::time::Instant::now() < deadline,
            "no robot ever dead-reckoned"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    (load, parked)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_page_keeps_300_robots_readable_counted_and_filterable() {
    // Every robot connects from 127.0.0.1: room for all of them on one address.
    let app = spawn_app_with_config(|c| {
        c.limits.max_connections_per_address = 1024;
        c.filter.tracking_timeout_s = TRACKING_S;
        c.filter.lost_after_s = LOST_S;
    })
    .await;
    let started = std::time::Instant::now();
    let (load, parked) = fleet(&app).await;
    eprintln!(
        "page_fleet: {} robots streaming after {:.1?}",
        FLEET,
        started.elapsed()
    );
    let driver = start_driver().await;
    let client = browser(&driver, 1280, 800).await;
    client
        .goto(&format!("{}/#key={ADMIN_KEY}&map=hall", app.base))
        .await
        .expect("the page loads");
    let all_drawn = format!(
        "return document.getElementById('stream-state').textContent.trim() === 'live' \
         && Number(document.getElementById('robot-canvas').dataset.drawn || 0) >= {} ? true : null;",
        FLEET + parked.len()
    );
    wait_for(&client, &all_drawn, 60).await;
    eprintln!(
        "page_fleet: every robot drawn after {:.1?}",
        started.elapsed()
    );
    // The page asks the stream for what it can draw: 3 poses a second each for 312 robots.
    let hz = wait_for(&client, MAX_HZ, 10).await;
    assert_eq!(hz.as_f64(), Some(3.0), "max_hz {hz}");
    check_page(&app, &client, &parked).await;
    eprintln!("page_fleet: checked after {:.1?}", started.elapsed());
    let png = client.screenshot().await.expect("a screenshot");
    std::fs::write(screenshot_dir().join("map-page-300.png"), &png).expect("screenshot written");
    client.close().await.expect("the session closes");
    drop(driver);
    load.stop().await;
    // The links close and the robots' leases are released before the server stops.
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    while rest_robots(&app).await.iter().any(|r| r.2 == "online")
        && tokio::time::Instant::now() < deadline
    {
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    app.stop().await;
}

/// The summary, the labels at two zooms, the natural order, the search and a status filter.
async fn check_page(app: &TestApp, client: &Client, parked: &[Registered]) {
    assert_summary_matches_rest(app, client).await;

    // At the fitted zoom: robots labelled where there is room, landmark ids hidden.
    let (robots, landmarks) = assert_no_overlap(client, "fitted").await;
    assert!((10..FLEET).contains(&robots), "{robots} robot labels shown");
    assert_eq!(landmarks, 0, "landmark ids are hidden at low zoom");
    // Zoomed in: landmark ids too, still apart.
    for _ in 0..2 {
        click(client, "#zoom-in").await;
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    let (_, landmarks) = assert_no_overlap(client, "zoomed in").await;
    assert!(landmarks > 0, "landmark ids are shown when zoomed in");

    // Natural order: Bench robot 2 before Bench robot 10.
    let list = client.execute(LIST, vec![]).await.unwrap();
    let names: Vec<(String, String)> = serde_json::from_value(list).unwrap();
    assert_eq!(names.len(), FLEET + 12);
    for w in names.windows(2) {
        let key = |(id, name): &(String, String)| (natural_key(name), natural_key(id));
        assert!(
            key(&w[0]) <= key(&w[1]),
            "{:?} listed before {:?}",
            w[0],
            w[1]
        );
    }

    // A search narrows the list and the map, and holds while the stream goes on.
    let search = client.find(Locator::Css("#robot-search")).await.unwrap();
    search.send_keys("amr-7").await.unwrap();
    let found = |r: &(String, String, String)| r.0.contains("amr-7");
    let shown = assert_shows(app, client, found, "searching amr-7").await;
    assert_eq!(shown.len(), 11, "amr-7 and amr-70 … amr-79");
    tokio::time::sleep(Duration::from_secs(2)).await;
    assert_shows(app, client, found, "searching amr-7, two seconds on").await;
    assert_no_overlap(client, "searching").await;

    // A status filter from the summary, the search cleared: the dead-reckoning robots only.
    click(client, "#filter-clear").await;
    let chip = "#summary .chip[data-filter=\"status\"][data-value=\"dead_reckoning\"]";
    click(client, chip).await;
    let dr = |r: &(String, String, String)| r.1 == "dead_reckoning";
    let shown = assert_shows(app, client, dr, "dead reckoning only").await;
    assert!(parked.iter().all(|p| shown.contains(&p.id)), "{shown:?}");
    // Clicking it again clears it.
    click(client, chip).await;
    let every = FLEET + parked.len();
    let all =
        format!("const n = window.asterismMap.drawn().length; return n >= {every} ? n : null;");
    let n = wait_for(client, &all, 10).await;
    assert_eq!(n.as_u64(), Some(every as u64), "robots on the map");
}
