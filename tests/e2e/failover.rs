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

/// A server child on `db` with the harness's admin key.
pub(crate) async fn start(db: &str) -> ChildServer {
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

/// `method path` on `server`'s REST API with the admin key: the status and the JSON answer.
pub(crate) async fn rest(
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
    let token = register(&first, &doc).await;
    let mut robot = synth_robot(&doc, 11);
    let hello = robot.hello("rb");
    let obs: Vec<pb::Observation> = (0..FRAMES).map(|_| robot.next_observation()).collect();
    let reference = uninterrupted(&doc, &obs).await;

    let grpc = [first.grpc.to_string(), second.grpc.to_string()];
    let addrs = grpc.clone().map(|a| format!("http://{a}"));
    let mut config = LinkConfig::with_servers(addrs.clone(), &token, hello);
    config.backoff_initial = Duration::from_millis(50);
    config.backoff_max = Duration::from_millis(500);
    let link = EdgeLink::spawn(config);
    let run = drive_through_a_kill(&link, &obs, first, &addrs).await;
    let after = run
        .localized_after
        .expect("localized again by the second server");
    eprintln!("failover: localized by the second server {after:?} after the kill");
    assert!(
        after < Duration::from_secs(3),
        "localized again only after {after:?}"
    );

    // Continuous: every pose, before and after the failover, within 2 cm of the uninterrupted run.
    let worst = run
        .seen
        .iter()
        .map(|(seq, p)| (p.x - reference[seq].x).hypot(p.y - reference[seq].y))
        .fold(0.0f64, f64::max);
    eprintln!(
        "failover: largest pose difference from the uninterrupted run {worst:.2e} m over {} poses",
        run.seen.len()
    );
    assert!(worst < 0.02, "a pose {worst} m from the uninterrupted run");
    assert!(run.seen.keys().any(|s| *s <= run.seq_at_kill));
    assert!(run.seen.keys().any(|s| *s > run.seq_at_kill));

    // Nothing acknowledged is lost: every observation was acknowledged, and the survivor's final
    // pose is the uninterrupted run's.
    let last = &reference[&(FRAMES as u64)];
    let (s, v) = rest(&second, reqwest::Method::GET, "/robots/rb", None).await;
    assert_eq!(s, 200, "{v}");
    assert!(distance(&v, last) < 0.02, "REST on the survivor: {v}");
    assert_eq!(v["connection"]["state"], "online", "{v}");

    let back = start(&db).await;
    the_first_comes_back(&db, &back, &grpc, last).await;
    assert_eq!(
        link.status.borrow().server.as_deref(),
        Some(addrs[1].as_str())
    );
    link.close(Duration::from_secs(2)).await;
    back.stop().await.unwrap();
    second.stop().await.unwrap();
}

/// Map `hall` (`doc`) and robot `rb` through `server`; the robot's token.
pub(crate) async fn register(
    server: &ChildServer,
    doc: &asterism_model::map::MapDocument,
) -> String {
    let map = serde_json::to_value(doc).unwrap();
    let (s, b) = rest(server, reqwest::Method::POST, "/maps", Some(map)).await;
    assert_eq!(s, 201, "{b}");
    let robot = json!({"id": "rb", "name": "R", "map_id": "hall"});
    let (s, b) = rest(server, reqwest::Method::POST, "/robots", Some(robot)).await;
    assert_eq!(s, 201, "{b}");
    b["token"].as_str().unwrap().to_owned()
}

/// What the link saw of a run with the first server killed.
struct Run {
    /// The poses received, by sequence number.
    seen: BTreeMap<u64, pb::PoseEstimate>,
    /// The newest pose's sequence number at the kill.
    seq_at_kill: u64,
    /// From the kill to the first tracking pose of a later observation from the second server.
    localized_after: Option<Duration>,
}

/// Streams `obs` at 20 Hz, killing `first` with SIGKILL after [`KILL_AFTER`] of them, and waits
/// until every observation is acknowledged.
async fn drive_through_a_kill(
    link: &EdgeLink,
    obs: &[pb::Observation],
    first: ChildServer,
    addrs: &[String; 2],
) -> Run {
    let mut seen = BTreeMap::new();
    let mut poses = link.poses.clone();
    for o in &obs[..KILL_AFTER] {
        link.send(o.clone()).await.unwrap();
        tokio::time::sleep(Duration::from_millis(50)).await;
        note(&mut poses, &mut seen);
    }
    assert!(
        link.wait_acked(40, Duration::from_secs(10)).await,
        "{:?}",
        *link.status.borrow()
    );
    let server = link.status.borrow().server.clone();
    assert_eq!(
        server.as_deref(),
        Some(addrs[0].as_str()),
        "streams to the first"
    );
    let seq_at_kill = seen.keys().next_back().copied().unwrap_or(0);
    first.kill().await.expect("SIGKILL");
    let killed = Instant::now();
    let mut localized_after = None;
    for o in &obs[KILL_AFTER..] {
        link.send(o.clone()).await.unwrap();
        tokio::time::sleep(Duration::from_millis(50)).await;
        note(&mut poses, &mut seen);
        let on_second = link.status.borrow().server.as_deref() == Some(addrs[1].as_str());
        let tracking = seen.values().next_back().is_some_and(|p| {
            p.seq > seq_at_kill && p.status == pb::TrackingStatus::Tracking as i32
        });
        if localized_after.is_none() && on_second && tracking {
            localized_after = Some(killed.elapsed());
        }
    }
    let all = obs.len() as u64;
    assert!(
        link.wait_acked(all, Duration::from_secs(10)).await,
        "{:?}",
        *link.status.borrow()
    );
    note(&mut poses, &mut seen);
    Run {
        seen,
        seq_at_kill,
        localized_after,
    }
}

/// The first server back (a new one on the same database, `back`): the robot stays with the
/// survivor (`grpc[1]`), leased once; the killed one (`grpc[0]`) is marked stopped; the returning
/// server answers for the robot from the database and refuses an operator's pose.
async fn the_first_comes_back(
    db: &str,
    back: &ChildServer,
    grpc: &[String; 2],
    last: &pb::PoseEstimate,
) {
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let store = Store::open(std::path::Path::new(db)).await.unwrap();
    let servers = store.servers().await.unwrap();
    let leases = store.leases().await.unwrap();
    store.close().await;
    let survivor = servers.iter().find(|s| s.grpc_addr == grpc[1]).unwrap();
    let now = asterism_server::store::now_ns();
    let live: Vec<_> = leases.iter().filter(|l| l.expires_ns > now).collect();
    assert_eq!(live.len(), 1, "{leases:?}");
    let holder = (live[0].robot_id.as_str(), live[0].owner.as_str());
    assert_eq!(holder, ("rb", survivor.id.as_str()));
    let dead = servers.iter().find(|s| s.grpc_addr == grpc[0]).unwrap();
    assert!(
        dead.stopped_ns.is_some(),
        "the killed server is marked stopped: {servers:?}"
    );
    let (s, v) = rest(back, reqwest::Method::GET, "/robots/rb", None).await;
    assert_eq!(s, 200, "{v}");
    assert_eq!(v["served_by"], survivor.id.as_str(), "{v}");
    assert!(
        distance(&v, last) < 0.05,
        "the returning server follows: {v}"
    );
    // An operator's pose belongs to the server the robot streams to.
    let pose = json!({"x": 1.0, "y": 1.0, "theta": 0.0});
    let (s, e) = rest(back, reqwest::Method::POST, "/robots/rb/pose", Some(pose)).await;
    assert_eq!(s, 409, "{e}");
    let message = e["error"]["message"].as_str().unwrap();
    assert!(message.contains(&survivor.id), "{e}");
}

/// How far a REST robot view's pose is from `p`, metres.
fn distance(view: &Value, p: &pb::PoseEstimate) -> f64 {
    let (x, y) = (
        view["pose"]["x"].as_f64().unwrap(),
        view["pose"]["y"].as_f64().unwrap(),
    );
    (x - p.x).hypot(y - p.y)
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
