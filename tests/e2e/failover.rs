//! Two servers on one PostgreSQL database, each in a process of its own
//! (`asterism bench child-server`). A simulated robot streams through the edge link, which knows
//! both addresses, to the first; the first is killed with SIGKILL mid-run. The robot must be
//! localized by the second within 3 s, its poses within 2 cm of an uninterrupted run of the same
//! observations, every acknowledged observation kept, REST on the survivor serving it; then the
//! first comes back and no robot is leased twice.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use asterism::bench::child::{ChildArgs, ChildServer};
use asterism_edge::link::{EdgeLink, LinkConfig};
use asterism_proto::v1 as pb;
use asterism_server::store::{Store, scratch};
use serde_json::{Value, json};

use crate::harness::{ADMIN_KEY, pose_of, spawn_app, synth_robot};

/// Observations in the run, at 20 Hz.
const FRAMES: usize = 200;
/// The observation after which the first server is killed.
const KILL_AFTER: usize = 80;

async fn start(db: &str) -> ChildServer {
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_asterism"));
    let args = ChildArgs {
        db: Some(PathBuf::from(db)),
        admin_key: Some(ADMIN_KEY.into()),
        ..ChildArgs::default()
    };
    ChildServer::spawn_with(&exe, &args)
        .await
        .expect("a server child starts")
}

async fn rest(
    server: &ChildServer,
    method: reqwest::Method,
    path: &str,
    body: Option<Value>,
) -> (u16, Value) {
    let client = reqwest::Client::new();
    let mut req = client
        .request(method, format!("http://{}/v1{path}", server.http))
        .bearer_auth(ADMIN_KEY);
    if let Some(body) = body {
        req = req.json(&body);
    }
    let r = req.send().await.expect("REST answers");
    let status = r.status().as_u16();
    (status, r.json().await.unwrap_or(Value::Null))
}

/// The poses of the same observations on one server that never stops, by sequence number.
async fn uninterrupted(
    doc: &asterism_model::map::MapDocument,
    obs: &[pb::Observation],
) -> BTreeMap<u64, pb::PoseEstimate> {
    let app = spawn_app().await;
    let (s, b) = app
        .post("/v1/maps", &serde_json::to_value(doc).unwrap())
        .await;
    assert!(s.is_success(), "{b}");
    let token = app.register("rb", &doc.id).await;
    let robot = synth_robot(doc, 11);
    let mut session = app.link("rb", &token, &robot).await;
    let mut poses = BTreeMap::new();
    for o in obs {
        session.observe(o.clone()).await.unwrap();
        if let Some(p) = pose_of(&session.answers().await.unwrap()) {
            poses.insert(p.seq, p);
        }
    }
    app.stop().await;
    poses
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robot_fails_over_to_the_second_server_when_the_first_is_killed() {
    let db = scratch::fresh_database().await;
    let first = start(&db).await;
    let second = start(&db).await;
    let doc = asterism::synth::demo_map("hall", 4, 4, 1.5);
    let (s, b) = rest(
        &first,
        reqwest::Method::POST,
        "/maps",
        Some(serde_json::to_value(&doc).unwrap()),
    )
    .await;
    assert_eq!(s, 201, "{b}");
    let (s, b) = rest(
        &first,
        reqwest::Method::POST,
        "/robots",
        Some(json!({"id": "rb", "name": "R", "map_id": "hall"})),
    )
    .await;
    assert_eq!(s, 201, "{b}");
    let token = b["token"].as_str().unwrap().to_owned();
    let mut robot = synth_robot(&doc, 11);
    let hello = robot.hello("rb");
    let obs: Vec<pb::Observation> = (0..FRAMES).map(|_| robot.next_observation()).collect();
    let reference = uninterrupted(&doc, &obs).await;

    // The robot registered on the first server reaches the second within its sync interval.
    let (first_grpc, second_grpc) = (first.grpc.to_string(), second.grpc.to_string());
    let addrs = [
        format!("http://{first_grpc}"),
        format!("http://{second_grpc}"),
    ];
    let mut config = LinkConfig::with_servers(addrs.clone(), &token, hello);
    config.backoff_initial = Duration::from_millis(50);
    config.backoff_max = Duration::from_millis(500);
    let link = EdgeLink::spawn(config);
    let mut seen: BTreeMap<u64, pb::PoseEstimate> = BTreeMap::new();
    let mut poses = link.poses.clone();
    let mut feed = obs.iter();
    for o in feed.by_ref().take(KILL_AFTER) {
        link.send(o.clone()).await.unwrap();
        tokio::time::sleep(Duration::from_millis(50)).await;
        note(&mut poses, &mut seen);
    }
    assert!(
        link.wait_acked(40, Duration::from_secs(10)).await,
        "{:?}",
        *link.status.borrow()
    );
    let status = link.status.borrow().clone();
    assert_eq!(
        status.server.as_deref(),
        Some(addrs[0].as_str()),
        "streams to the first"
    );
    let acked_before = status.acked;
    let seq_at_kill = seen.keys().next_back().copied().unwrap_or(0);

    first.kill().await.expect("SIGKILL");
    let killed = Instant::now();
    let mut localized_after = None;
    for o in feed {
        link.send(o.clone()).await.unwrap();
        tokio::time::sleep(Duration::from_millis(50)).await;
        note(&mut poses, &mut seen);
        let st = link.status.borrow().clone();
        let newest = seen.values().next_back();
        if localized_after.is_none()
            && st.server.as_deref() == Some(addrs[1].as_str())
            && newest.is_some_and(|p| {
                p.seq > seq_at_kill && p.status == pb::TrackingStatus::Tracking as i32
            })
        {
            localized_after = Some(killed.elapsed());
        }
    }
    assert!(
        link.wait_acked(FRAMES as u64, Duration::from_secs(10))
            .await,
        "{:?}",
        *link.status.borrow()
    );
    note(&mut poses, &mut seen);
    let after = localized_after.expect("localized again by the second server");
    eprintln!(
        "failover: localized by the second server {after:?} after the kill; acked {acked_before} before it"
    );
    assert!(
        after < Duration::from_secs(3),
        "localized again only after {after:?}"
    );

    // Continuous: every pose, before and after the failover, within 2 cm of the uninterrupted run.
    let mut worst = 0.0f64;
    for (seq, p) in &seen {
        let r = &reference[seq];
        worst = worst.max((p.x - r.x).hypot(p.y - r.y));
    }
    eprintln!(
        "failover: largest pose difference from the uninterrupted run {:.2e} m over {} poses",
        worst,
        seen.len()
    );
    assert!(worst < 0.02, "a pose {worst} m from the uninterrupted run");
    assert!(seen.keys().any(|s| *s <= seq_at_kill) && seen.keys().any(|s| *s > seq_at_kill));

    // Nothing acknowledged is lost: the survivor's session continued past the first's acks, and
    // its final pose is the uninterrupted run's.
    let (s, v) = rest(&second, reqwest::Method::GET, "/robots/rb", None).await;
    assert_eq!(s, 200, "{v}");
    let last = &reference[&(FRAMES as u64)];
    let (x, y) = (
        v["pose"]["x"].as_f64().unwrap(),
        v["pose"]["y"].as_f64().unwrap(),
    );
    assert!(
        (x - last.x).hypot(y - last.y) < 0.02,
        "REST on the survivor: {v}"
    );
    assert_eq!(v["connection"]["state"], "online", "{v}");

    // The first comes back (a new server on the same database): the robot stays where it is,
    // leased once, and the returning server answers for it from the database.
    let back = start(&db).await;
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let store = Store::open(std::path::Path::new(&db)).await.unwrap();
    let servers = store.servers().await.unwrap();
    let leases = store.leases().await.unwrap();
    let survivor = servers.iter().find(|s| s.grpc_addr == second_grpc).unwrap();
    let live: Vec<_> = leases
        .iter()
        .filter(|l| l.expires_ns > asterism_server::store::now_ns())
        .collect();
    assert_eq!(live.len(), 1, "{leases:?}");
    assert_eq!(
        (live[0].robot_id.as_str(), live[0].owner.as_str()),
        ("rb", survivor.id.as_str())
    );
    let dead = servers.iter().find(|s| s.grpc_addr == first_grpc).unwrap();
    assert!(
        dead.stopped_ns.is_some(),
        "the killed server is marked stopped: {servers:?}"
    );
    let (s, v) = rest(&back, reqwest::Method::GET, "/robots/rb", None).await;
    assert_eq!(s, 200, "{v}");
    assert_eq!(v["served_by"], survivor.id.as_str(), "{v}");
    // An operator's pose belongs to the server running the filter.
    let pose = json!({"x": 1.0, "y": 1.0, "theta": 0.0});
    let (s, e) = rest(&back, reqwest::Method::POST, "/robots/rb/pose", Some(pose)).await;
    assert_eq!(s, 409, "{e}");
    assert!(
        e["error"]["message"]
            .as_str()
            .unwrap()
            .contains(&survivor.id),
        "{e}"
    );
    let (bx, by) = (
        v["pose"]["x"].as_f64().unwrap(),
        v["pose"]["y"].as_f64().unwrap(),
    );
    assert!(
        (bx - last.x).hypot(by - last.y) < 0.05,
        "the returning server follows: {v}"
    );
    assert_eq!(
        link.status.borrow().server.as_deref(),
        Some(addrs[1].as_str())
    );
    link.close(Duration::from_secs(2)).await;
    store.close().await;
    back.stop().await.unwrap();
    second.stop().await.unwrap();
}

/// Keeps the newest pose the link received.
fn note(
    poses: &mut tokio::sync::watch::Receiver<Option<pb::PoseEstimate>>,
    seen: &mut BTreeMap<u64, pb::PoseEstimate>,
) {
    if let Some(p) = poses.borrow_and_update().clone() {
        seen.insert(p.seq, p);
    }
}
