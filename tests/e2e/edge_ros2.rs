//! The robot-side pose over ROS 2 against an independent DDS implementation: Eclipse Cyclone DDS
//! through its Python binding (`tools/ros2/peer.py`, ROS 2's wire names, no ROS installation).
//! A recording replays through `edge.toml` with `[odometry] ros2 = "odom"` and `[pose_out.ros2]`
//! on a domain of its own: the peer publishes the recording's odometry as `nav_msgs/Odometry`
//! (the only odometry the edge has), receives `<ns>/asterism/pose` and `<ns>/tf`, and publishes
//! an RViz-like `/initialpose` that the edge forwards to the server.

use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use asterism_edge::sim::scenario::Scenario;
use serde_json::{Value, json};

use crate::edge_replay::{edge_toml, record};
use crate::edge_sim::{scenario, setup};
use crate::harness::{ADMIN_KEY, TestApp, spawn_app};

/// Frames of the recording (6 s at 30 Hz).
const FRAMES: usize = 180;
/// `/tf` is dated this far ahead of the odometry (`transform_tolerance_s` in the test's config).
const TOLERANCE_S: f64 = 0.25;

/// A DDS domain of this test alone: from the process id, clear of the default 0.
fn domain_id() -> u32 {
    100 + std::process::id() % 120
}

/// The peer, killed (by its own id) when dropped; its JSON lines arrive on `lines`.
struct Peer {
    child: Child,
    lines: tokio::sync::mpsc::UnboundedReceiver<Value>,
    stderr: std::path::PathBuf,
}

impl Peer {
    fn start(domain: u32, csv: &Path, dir: &Path) -> Self {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/ros2/peer.py");
        let stderr = dir.join("peer.stderr");
        let mut child = Command::new(asterism::bench::vision::peer::python())
            .arg(script)
            .args([
                "--domain",
                &domain.to_string(),
                "--namespace",
                "wheelchair_1",
            ])
            .arg("--odometry")
            .arg(csv)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(&stderr).unwrap())
            .spawn()
            .unwrap_or_else(|e| panic!("python: {e}; run tools/test-env.sh first"));
        let out = child.stdout.take().unwrap();
        let (tx, lines) = tokio::sync::mpsc::unbounded_channel();
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                let value = serde_json::from_str(&line).unwrap_or(Value::String(line));
                if tx.send(value).is_err() {
                    return;
                }
            }
        });
        Self {
            child,
            lines,
            stderr,
        }
    }

    fn send(&mut self, command: &Value) {
        let stdin = self.child.stdin.as_mut().expect("piped");
        writeln!(stdin, "{command}").expect("the peer reads its input");
    }

    fn stderr(&self) -> String {
        std::fs::read_to_string(&self.stderr).unwrap_or_default()
    }

    /// The next line within `timeout`; panics with the peer's error output when it ended.
    async fn next(&mut self, timeout: Duration) -> Option<Value> {
        match tokio::time::timeout(timeout, self.lines.recv()).await {
            Ok(Some(v)) => Some(v),
            Ok(None) => panic!("the DDS peer ended:\n{}", self.stderr()),
            Err(_) => None,
        }
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A message's stamp, s.
fn stamp_s(m: &Value) -> f64 {
    m["sec"].as_f64().unwrap() + m["nanosec"].as_f64().unwrap() * 1e-9
}

/// The yaw of a message's quaternion.
fn yaw(m: &Value) -> f64 {
    let q = |k: &str| m[k].as_f64().unwrap();
    (2.0 * (q("qw") * q("qz") + q("qx") * q("qy")))
        .atan2(1.0 - 2.0 * (q("qy") * q("qy") + q("qz") * q("qz")))
}

/// The recording's odometry rows (t_s, x, y, θ).
fn odometry_rows(csv: &Path) -> Vec<[f64; 4]> {
    std::fs::read_to_string(csv)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|f| f.parse().unwrap()).collect();
            [v[0], v[1], v[2], v[3]]
        })
        .collect()
}

/// What the peer received during the run.
#[derive(Default)]
struct Received {
    poses: Vec<Value>,
    tfs: Vec<Value>,
    /// The diagnostic statuses.
    diagnostics: Vec<Value>,
    /// The peer's other lines.
    events: Vec<Value>,
    initial: Option<(f64, f64, f64)>,
}

/// Reads the peer until the run ends; sends `/initialpose` (the latest pose moved by 15 cm and
/// 0.1 rad) once 40 poses have arrived.
async fn receive(
    peer: &mut Peer,
    run: &mut tokio::task::JoinHandle<anyhow::Result<asterism_edge::cli::run::RunSummary>>,
) -> (Received, asterism_edge::cli::run::RunSummary) {
    let mut got = Received::default();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(90);
    loop {
        assert!(
            tokio::time::Instant::now() < deadline,
            "the run took over 90 s"
        );
        tokio::select! {
            summary = &mut *run => {
                // What is still in flight.
                while let Some(v) = peer.next(Duration::from_millis(300)).await {
                    take(&mut got, v);
                }
                return (got, summary.unwrap().expect("the recording streams"));
            }
            v = peer.next(Duration::from_secs(5)) => if let Some(v) = v { take(&mut got, v) },
        }
        if got.initial.is_none() && got.poses.len() >= 40 {
            let p = got.poses.last().unwrap();
            let target = (
                p["x"].as_f64().unwrap() + 0.15,
                p["y"].as_f64().unwrap() - 0.10,
                asterism_model::wrap_angle(yaw(p) + 0.1),
            );
            peer.send(&json!({"initialpose": {"x": target.0, "y": target.1, "theta": target.2}}));
            got.initial = Some(target);
        }
    }
}

fn take(got: &mut Received, v: Value) {
    if let Some(p) = v.get("pose") {
        got.poses.push(p.clone());
    } else if let Some(t) = v.get("tf") {
        got.tfs.extend(t.as_array().unwrap().iter().cloned());
    } else if let Some(d) = v.get("diagnostics") {
        got.diagnostics
            .extend(d.as_array().unwrap().iter().cloned());
    } else {
        got.events.push(v);
    }
}

/// Every pose is `map → base_link` = the newest `/tf` `map → odom` sent at or before its stamp
/// (each is dated ahead by the tolerance; it is sent on every correction, so it holds until the
/// next) composed with the odometry the peer sent for that stamp. The transform a pose rests on
/// was sent less than half the tolerance before it, so it never lapses.
fn check_tf(got: &Received, rows: &[[f64; 4]]) -> usize {
    let mut checked = 0;
    for p in &got.poses {
        let t = stamp_s(p);
        let Some(row) = rows.iter().find(|r| (r[0] - t).abs() < 1e-6) else {
            continue;
        };
        let Some(tf) = got
            .tfs
            .iter()
            .filter(|tf| stamp_s(tf) - TOLERANCE_S <= t + 1e-6)
            .max_by(|a, b| stamp_s(a).total_cmp(&stamp_s(b)))
        else {
            continue;
        };
        assert!(
            stamp_s(tf) - TOLERANCE_S > t - TOLERANCE_S / 2.0 - 1e-6,
            "the transform of {t} (dated {}) was sent half the tolerance or more before it",
            stamp_s(tf)
        );
        assert_eq!(
            (tf["frame_id"].as_str(), tf["child_frame_id"].as_str()),
            (Some("map"), Some("odom"))
        );
        let (cx, cy, ct) = (
            tf["x"].as_f64().unwrap(),
            tf["y"].as_f64().unwrap(),
            yaw(tf),
        );
        let (s, c) = ct.sin_cos();
        let x = cx + c * row[1] - s * row[2];
        let y = cy + s * row[1] + c * row[2];
        let theta = asterism_model::wrap_angle(ct + row[3]);
        let (px, py) = (p["x"].as_f64().unwrap(), p["y"].as_f64().unwrap());
        assert!(
            (x - px).abs() < 1e-6 && (y - py).abs() < 1e-6,
            "map → odom ∘ odom ({x}, {y}) is not the pose ({px}, {py}) at {t}"
        );
        assert!(asterism_model::wrap_angle(theta - yaw(p)).abs() < 1e-6);
        checked += 1;
    }
    checked
}

/// Every pose: in the map frame, the 6×6 covariance with z not estimated, stamped with an
/// odometry sample the peer sent (a recording row, or the standstill after it).
fn check_poses(got: &Received, rows: &[[f64; 4]]) {
    let last_row = rows.last().unwrap()[0];
    for p in &got.poses {
        assert_eq!(p["frame_id"], "map");
        assert_eq!(p["z"], 0.0);
        let cov = p["covariance"].as_array().unwrap();
        assert_eq!(cov.len(), 36);
        assert_eq!(cov[14], 1.0e6, "z: not estimated");
        assert!(cov[0].as_f64().unwrap() > 0.0 && cov[35].as_f64().unwrap() > 0.0);
        let t = stamp_s(p);
        assert!(
            t > last_row || rows.iter().any(|r| (r[0] - t).abs() < 1e-6),
            "pose stamp {t} is no odometry sample's"
        );
    }
}

/// Diagnostics: about this robot, throttled (once a second and on a change of status), and OK
/// while tracking on `map_id`.
fn check_diagnostics(got: &Received, map_id: &str) {
    let d = &got.diagnostics;
    assert!(
        !d.is_empty() && d.len() * 5 < got.poses.len(),
        "{} diagnostics",
        d.len()
    );
    assert!(
        d.iter()
            .all(|st| st["name"] == "asterism: wheelchair-1 localization"
                && st["hardware_id"] == "wheelchair-1")
    );
    assert!(
        d.iter().any(|st| st["level"] == 0
            && st["values"]["status"] == "tracking"
            && st["values"]["map_id"] == map_id),
        "{d:?}"
    );
}

/// The latest robot-side pose against the server's REST pose (the robot stands still at the
/// end, so they agree); returns the distance (m) and the heading difference (rad).
fn check_against_rest(got: &Received, rest: &Value) -> (f64, f64) {
    let last = got
        .poses
        .iter()
        .max_by(|a, b| stamp_s(a).total_cmp(&stamp_s(b)))
        .unwrap();
    let d = (last["x"].as_f64().unwrap() - rest["x"].as_f64().unwrap())
        .hypot(last["y"].as_f64().unwrap() - rest["y"].as_f64().unwrap());
    let a = asterism_model::wrap_angle(yaw(last) - rest["theta"].as_f64().unwrap()).abs();
    assert!(
        d < 0.05 && a < 0.035,
        "robot-side {last} vs REST {rest}: {d:.4} m, {a:.4} rad"
    );
    (d, a)
}

/// The `/initialpose` reached the server as the operator's pose: stored in its history, once,
/// with RViz's covariance.
async fn check_initial_pose(app: &TestApp, (x, y, theta): (f64, f64, f64)) {
    let (status, history) = app
        .get("/v1/robots/wheelchair-1/trajectory?format=ndjson")
        .await;
    assert_eq!(status, reqwest::StatusCode::OK);
    let text = history
        .as_str()
        .map(str::to_owned)
        .unwrap_or(history.to_string());
    let operator: Vec<Value> = text
        .lines()
        .map(|l| serde_json::from_str::<Value>(l).unwrap())
        .filter(|r| {
            (r["x"].as_f64().unwrap() - x).abs() < 1e-9
                && (r["y"].as_f64().unwrap() - y).abs() < 1e-9
        })
        .collect();
    assert_eq!(
        operator.len(),
        1,
        "the operator's pose in the history:\n{text}"
    );
    let row = &operator[0];
    assert!(
        (row["theta"].as_f64().unwrap() - theta).abs() < 1e-9,
        "{row}"
    );
    assert_eq!(row["covariance"][0], 0.25, "{row}");
    assert_eq!(row["covariance"][8], 0.068_538_919_452_009_42, "{row}");
}

/// `edge.toml` of the recording: paced (realtime: the frames meet the odometry the peer sends
/// at its own pace), the ROS 2 odometry, and ROS 2 on `domain` with `/initialpose` to `app`.
fn ros2_edge_toml(s: &Scenario, app: &TestApp, token: &str, domain: u32) -> String {
    edge_toml(s, app.grpc, token, "ros2 = \"odom\"").replace("realtime = false\n", "")
        + &format!(
            "[pose_out]\nblend_s = 0.2\n[pose_out.ros2]\ndomain_id = {domain}\n\
             transform_tolerance_s = {TOLERANCE_S}\nrest_url = \"{}\"\napi_key = \"{ADMIN_KEY}\"\n",
            app.base
        )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robot_speaks_ros2_with_an_independent_dds_implementation() {
    let s = scenario();
    let dir = tempfile::tempdir().unwrap();
    let start_s = asterism_model::time::ns_to_s(asterism_server::store::now_ns());
    let truth = record(&s, dir.path(), FRAMES, start_s);
    let app = spawn_app().await;
    let token = setup(&app, &s).await;
    let domain = domain_id();
    let path = dir.path().join("edge.toml");
    std::fs::write(&path, ros2_edge_toml(&s, &app, &token, domain)).unwrap();
    let csv = dir.path().join("recording/odometry.csv");
    let rows = odometry_rows(&csv);
    let mut peer = Peer::start(domain, &csv, dir.path());
    let ready = peer.next(Duration::from_secs(60)).await;
    assert_eq!(ready, Some(json!({"event": "ready"})), "{}", peer.stderr());

    let stop = tokio::sync::watch::channel(false).1;
    let mut run =
        tokio::spawn(async move { asterism_edge::cli::run::run_robot_until(&path, stop).await });
    let (got, summary) = receive(&mut peer, &mut run).await;

    // The ROS 2 odometry is the edge's only odometry: a frame without it is not sent (those
    // before the peer's first sample arrives are not), and the server localizes with it.
    assert!(
        summary.sent >= 100,
        "{summary:?}; the peer said {:?}:\n{}",
        got.events,
        peer.stderr()
    );
    assert_eq!(summary.acked, summary.sent, "{summary:?}");
    assert!(
        got.poses.len() >= 60,
        "{} poses:\n{}",
        got.poses.len(),
        peer.stderr()
    );
    check_poses(&got, &rows);
    let checked = check_tf(&got, &rows);
    assert!(checked >= 30, "{checked} poses checked against /tf");

    check_diagnostics(&got, s.map_document.id.as_str());
    let (status, rest) = app.get("/v1/robots/wheelchair-1/pose").await;
    assert_eq!(status, reqwest::StatusCode::OK, "{rest}");
    let (d, a) = check_against_rest(&got, &rest);
    let truth_m =
        (rest["x"].as_f64().unwrap() - truth.0).hypot(rest["y"].as_f64().unwrap() - truth.1);
    assert!(
        truth_m < 0.05,
        "the server's pose is {truth_m:.4} m from the truth"
    );
    eprintln!(
        "ROS 2: {} of {FRAMES} frames sent, {} poses, {} transforms and {} diagnostics received, \
         {checked} poses checked against /tf; robot-side {d:.4} m / {a:.5} rad from REST, REST \
         {truth_m:.4} m from the truth",
        summary.sent,
        got.poses.len(),
        got.tfs.len(),
        got.diagnostics.len()
    );
    check_initial_pose(&app, got.initial.expect("an /initialpose was sent")).await;
    peer.send(&json!({"quit": true}));
    app.stop().await;
}
