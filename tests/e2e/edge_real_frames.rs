//! Real ceiling frames through the whole product path: the shared `cycloid-ceiling` recording (100
//! frames of a small car's upward fisheye, no `timestamps.txt`, no landmarks of any map) streamed
//! by `asterism-edge run` in visual-odometry mode to a real server, from an operator's pose. The
//! stored trajectory must be what `asterism-edge vo` measures on the same frames (path length and
//! net turn within 5 %), and within 10 % of the recording's own reference track (`golden.txt`, in
//! ceiling heights). Nothing here is tuned to these frames: the calibration, mount and ceiling
//! height are the data's README's, the settings the defaults (the saturation mask off, the frames
//! being thresholded), and the robot declares a small car's top speed.

use std::path::{Path, PathBuf};
use std::time::Duration;

use asterism_edge::cli::run::{RunSummary, run_robot};
use asterism_edge::cli::vo::{VoArgs, VoReport, vo};
use serde_json::{Value, json};
use time::OffsetDateTime;
use time::format_description::well_known::Rfc3339;

use crate::harness::{ADMIN_KEY, TestApp, spawn_app_with_config};

/// The ceiling above the camera: 8.25 ft.
const CEILING_M: f64 = 2.5146;
/// The frames of the recording.
const FRAMES: usize = 100;

fn frames() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/cycloid-ceiling")
}

/// The README's calibration (equidistant, k1 = 0.015) in the ROS camera_calibration format.
fn calibration_yaml() -> String {
    let (f, cx, cy) = (765.0 / 4.05, 1280.0 / 4.05, 920.0 / 4.05);
    format!(
        "image_width: 640\nimage_height: 480\ncamera_name: cycloid\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [{f}, 0, {cx}, 0, {f}, {cy}, 0, 0, 1]\ndistortion_model: equidistant\ndistortion_coefficients:\n  rows: 1\n  cols: 4\n  data: [0.015, 0, 0, 0]\n"
    )
}

/// The robot's edge.toml: the recording, the README's mount (optical axis tilted 22° about the
/// image's y axis, which is the robot's x axis) and ceiling height.
fn edge_toml(app: &TestApp, token: &str, realtime: bool) -> String {
    format!(
        "realtime = {realtime}\n[server]\nurl = \"http://{}\"\nrobot_id = \"car-1\"\ntoken = \"{token}\"\n\
         [camera]\nsource = \"images\"\nimages = \"{}\"\nformat = \"gray\"\nrate_hz = 30.0\ncalibration = \"camera.yaml\"\n\
         [mounting]\nroll_deg = -22.0\n[motion]\nmax_speed_m_s = 10.0\n[odometry]\nmode = \"visual\"\n\
         [visual_odometry]\nceiling_height_m = {CEILING_M}\nsaturation_dn = 0\n",
        app.grpc,
        frames().display()
    )
}

/// The `vo` command on the same frames.
fn vo_report(dir: &Path) -> VoReport {
    let args = VoArgs {
        images: frames(),
        rate_hz: 30.0,
        calibration: Some(dir.join("camera.yaml")),
        focal_px: None,
        tilt: asterism_edge::cli::TiltArgs {
            roll_deg: -22.0,
            pitch_deg: 0.0,
        },
        ceiling_height_m: CEILING_M,
        saturation: 0,
        json: true,
    };
    vo(&args).expect("vo runs")
}

/// A stored pose: capture time (UNIX-epoch s), x, y (m), θ (rad).
type Row = (f64, f64, f64, f64);

/// The robot's stored history once it holds `n` rows (every pose is kept), oldest first.
async fn history(app: &TestApp, n: usize) -> Vec<Row> {
    let mut poses = Vec::new();
    for _ in 0..200 {
        let (_, page) = app.get("/v1/robots/car-1/trajectory?limit=1000").await;
        poses = page["poses"].as_array().cloned().unwrap_or_default();
        if poses.len() >= n {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    poses.iter().map(row).collect()
}

fn row(p: &Value) -> Row {
    let stamp = p["stamp"].as_str().expect("a stamp");
    let t = OffsetDateTime::parse(stamp, &Rfc3339).expect("RFC 3339");
    let f = |k: &str| p[k].as_f64().unwrap_or(f64::NAN);
    (
        t.unix_timestamp_nanos() as f64 * 1e-9,
        f("x"),
        f("y"),
        f("theta"),
    )
}

/// Path length (m) and net turn (rad, the wrapped steps summed) of consecutive poses.
fn path_and_turn(poses: impl Iterator<Item = (f64, f64, f64)>) -> (f64, f64) {
    let (mut path, mut turn, mut last) = (0.0, 0.0, None::<(f64, f64, f64)>);
    for p in poses {
        if let Some(q) = last {
            path += (p.0 - q.0).hypot(p.1 - q.1);
            turn += asterism_model::wrap_angle(p.2 - q.2);
        }
        last = Some(p);
    }
    (path, turn)
}

/// golden.txt's path (m) and net turn (rad, in the robot's sense: its θ turns the other way).
fn golden() -> (f64, f64) {
    let text = std::fs::read_to_string(frames().join("golden.txt")).expect("golden.txt");
    let poses = text.lines().map(|l| {
        let v: Vec<f64> = l.split_whitespace().map(|t| t.parse().unwrap()).collect();
        (v[0] * CEILING_M, v[1] * CEILING_M, -v[2])
    });
    path_and_turn(poses)
}

/// A server keeping every pose, a map, the robot registered and put at (0, 0, 0) by an operator;
/// then `asterism-edge run` on the recording. Returns the server, the run's summary, the wall
/// clock before and after the run (s) and the poses stored for the recording's frames.
async fn drive(dir: &Path, realtime: bool) -> (TestApp, RunSummary, f64, f64, Vec<Row>) {
    let app = spawn_app_with_config(|c| {
        c.history.min_interval_ms = 0;
        c.history.flush_interval_ms = 50;
    })
    .await;
    app.create_demo_map("hall").await;
    let token = app.register("car-1", "hall").await;
    let pose = json!({ "x": 0.0, "y": 0.0, "theta": 0.0 });
    let (status, body) = app.post("/v1/robots/car-1/pose", &pose).await;
    assert_eq!(status, reqwest::StatusCode::OK, "{body}");
    let config = dir.join("edge.toml");
    std::fs::write(&config, edge_toml(&app, &token, realtime)).unwrap();
    let before = asterism_model::time::ns_to_s(asterism_server::store::now_ns());
    let summary = run_robot(&config).await.expect("the recording streams");
    let after = asterism_model::time::ns_to_s(asterism_server::store::now_ns());
    // The operator's pose, then one row per frame.
    let rows = history(&app, FRAMES + 1).await;
    assert_eq!(
        rows.len(),
        FRAMES + 1,
        "every frame's pose is stored: {:?}",
        rows.iter().map(|r| r.0).collect::<Vec<_>>()
    );
    (app, summary, before, after, rows[1..].to_vec())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn real_ceiling_frames_reach_the_server_as_vo_measures_them() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("camera.yaml"), calibration_yaml()).unwrap();
    let measured = vo_report(dir.path());
    assert_eq!((measured.frames, measured.measured), (FRAMES, FRAMES - 1));
    let vo_turn: f64 = measured.steps.iter().map(|s| s.dtheta_rad).sum();
    let (app, summary, _, _, rows) = drive(dir.path(), false).await;
    assert_eq!((summary.sent, summary.acked), (100, 100), "{summary:?}");
    let (path, turn) = path_and_turn(rows.iter().map(|r| (r.1, r.2, r.3)));
    let (golden_path, golden_turn) = golden();
    eprintln!(
        "path {path:.3} m (vo {:.3}, golden {golden_path:.3}); net turn {turn:.4} rad (vo {vo_turn:.4}, golden {golden_turn:.4})",
        measured.path_m
    );
    let within = |a: f64, b: f64, share: f64| (a - b).abs() <= share * b.abs();
    assert!(
        within(path, measured.path_m, 0.05),
        "path {path} vs vo {}",
        measured.path_m
    );
    assert!(within(turn, vo_turn, 0.05), "turn {turn} vs vo {vo_turn}");
    assert!(
        within(path, golden_path, 0.10),
        "path {path} vs golden {golden_path}"
    );
    assert!(
        within(turn, golden_turn, 0.10),
        "turn {turn} vs golden {golden_turn}"
    );
    let metrics = app
        .client
        .get(format!("{}/metrics", app.base))
        .bearer_auth(ADMIN_KEY)
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(
        !metrics
            .lines()
            .any(|l| l.starts_with("asterism_observations_refused_total{") && !l.ends_with(" 0")),
        "no observation refused:\n{metrics}"
    );
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recording_without_timestamps_is_stamped_from_the_start_of_the_run() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("camera.yaml"), calibration_yaml()).unwrap();
    assert!(!frames().join("timestamps.txt").exists());
    let (app, summary, before, after, rows) = drive(dir.path(), true).await;
    assert_eq!((summary.sent, summary.acked), (100, 100), "{summary:?}");
    let (first, last) = (rows[0].0, rows[FRAMES - 1].0);
    assert!(
        (before..before + 1.0).contains(&first),
        "the first frame is stamped when the run starts: {:.3} s after it",
        first - before
    );
    assert!(
        last <= after + 1.0 && (last - first - 99.0 / 30.0).abs() < 1e-3,
        "stamped at camera.rate_hz, within the run: last {:.3} s after the run ended",
        last - after
    );
    assert!(
        after - before >= 99.0 / 30.0 - 0.05,
        "paced at its stamps in real time: {:.3} s",
        after - before
    );
    app.stop().await;
}
