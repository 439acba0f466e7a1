//! A recording replayed as a robot: the simulator writes frames (PNG with
//! timestamps), wheel odometry (CSV), the camera calibration (ROS YAML) and
//! the learned palette; `asterism-edge run --config edge.toml` streams it to
//! a real server, whose final pose must match the simulator's truth; `asterism-edge survey` drives
//! a recording into a survey of the robot's map.

use std::fmt::Write as _;
use std::path::Path;

use asterism_edge::agent::calibrate_colours;
use asterism_edge::cli::run::run_robot;
use asterism_edge::cli::survey::{SurveyArgs, survey};
use asterism_edge::sim::scenario::{DistortionModel, Scenario};
use asterism_edge::sim::world::{SimOptions, Simulation};

use crate::edge_sim::{scenario, setup};
use crate::harness::{ADMIN_KEY, spawn_app};

/// The believed calibration in the ROS camera_calibration format.
fn calibration_yaml(s: &Scenario) -> String {
    let c = s.camera.believed();
    let model = match c.model {
        DistortionModel::Equidistant => "equidistant",
        _ => "plumb_bob",
    };
    let n = if model == "equidistant" { 4 } else { 5 };
    let d: Vec<String> = (0..n)
        .map(|i| c.distortion.get(i).copied().unwrap_or(0.0).to_string())
        .collect();
    format!(
        "image_width: {}\nimage_height: {}\ncamera_name: sim\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [{}, 0, {}, 0, {}, {}, 0, 0, 1]\ndistortion_model: {model}\ndistortion_coefficients:\n  rows: 1\n  cols: {n}\n  data: [{}]\n",
        c.width,
        c.height,
        c.fx,
        c.cx,
        c.fy,
        c.cy,
        d.join(", ")
    )
}

/// Records `frames` frames of the scenario into `dir`; returns the truth of
/// the last frame (x, y, θ).
pub fn record(s: &Scenario, dir: &Path, frames: usize, start_s: f64) -> (f64, f64, f64) {
    let images = dir.join("recording");
    std::fs::create_dir_all(&images).unwrap();
    let mut sim = Simulation::from_scenario(s, SimOptions::default()).unwrap();
    let (mut times, mut odometry) = (
        String::new(),
        String::from("t_s,x,y,theta,var_x,var_y,var_theta\n"),
    );
    let mut truth = (0.0, 0.0, 0.0);
    for k in 0..frames {
        let step = sim
            .step()
            .unwrap()
            .expect("the path is longer than the recording");
        let f = sim.frame();
        image::RgbImage::from_raw(f.width, f.height, f.data.clone())
            .unwrap()
            .save(images.join(format!("frame{k:04}.png")))
            .unwrap();
        let t = start_s + step.time_s;
        writeln!(times, "{t:.9}").unwrap();
        let (o, c) = (&step.odometry.pose, &step.odometry.covariance);
        writeln!(
            odometry,
            "{t:.9},{},{},{},{},{},{}",
            o.x,
            o.y,
            o.theta,
            c[(0, 0)],
            c[(1, 1)],
            c[(2, 2)]
        )
        .unwrap();
        truth = (step.truth.x, step.truth.y, step.truth.theta);
    }
    std::fs::write(images.join("timestamps.txt"), times).unwrap();
    std::fs::write(images.join("odometry.csv"), odometry).unwrap();
    std::fs::write(dir.join("camera.yaml"), calibration_yaml(s)).unwrap();
    let palette = calibrate_colours(s).unwrap();
    std::fs::write(
        dir.join("palette.json"),
        serde_json::to_string(&palette).unwrap(),
    )
    .unwrap();
    truth
}

/// `edge.toml` for the recording in `dir`, streaming to `grpc` with `token`; `odometry` is the body
/// of the `[odometry]` section.
pub fn edge_toml(s: &Scenario, grpc: std::net::SocketAddr, token: &str, odometry: &str) -> String {
    let m = &s.camera.believed().mount;
    format!(
        "realtime = false\n[server]\nurl = \"http://{}\"\nrobot_id = \"wheelchair-1\"\ntoken = \"{token}\"\n[camera]\nimages = \"recording\"\nformat = \"rgb\"\ncalibration = \"camera.yaml\"\n[mounting]\noffset_m = [{}, {}, {}]\nroll_deg = {}\npitch_deg = {}\nyaw_deg = {}\n[detector]\npalette = \"palette.json\"\n[odometry]\n{odometry}\n",
        grpc,
        m.offset_m[0],
        m.offset_m[1],
        m.offset_m[2],
        m.roll_rad.to_degrees(),
        m.pitch_rad.to_degrees(),
        m.yaw_rad.to_degrees()
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recording_replays_through_the_edge_config_and_localizes() {
    let s = scenario();
    let dir = tempfile::tempdir().unwrap();
    let start_s = asterism_model::time::ns_to_s(asterism_server::store::now_ns());
    let truth = record(&s, dir.path(), 150, start_s);
    let app = spawn_app().await;
    let token = setup(&app, &s).await;
    let config = edge_toml(&s, app.grpc, &token, "csv = \"recording/odometry.csv\"");
    let path = dir.path().join("edge.toml");
    std::fs::write(&path, config).unwrap();
    let summary = run_robot(&path).await.expect("the recording streams");
    assert_eq!((summary.sent, summary.acked), (150, 150), "{summary:?}");
    let pose = summary.last_pose.expect("a pose");
    let d = (pose.x - truth.0).hypot(pose.y - truth.1);
    let a = asterism_model::wrap_angle(pose.theta - truth.2)
        .abs()
        .to_degrees();
    assert!(
        d < 0.03 && a < 1.0,
        "final pose {d:.4} m, {a:.3}° from the truth"
    );
    app.stop().await;

    std::fs::write(&path, "[server]\nurl = 1\n").unwrap();
    let err = run_robot(&path).await.unwrap_err().to_string();
    assert!(err.contains("edge.toml"), "{err}");
}

/// A robot without encoders: `mode = "visual"` tracks the recorded frames' ceiling and the server
/// predicts with the visual odometry alone (the optical-flow paper's laboratory route, 5 s).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_visual_odometry_robot_replays_and_localizes() {
    let s = Scenario::parse(asterism_edge::sim::scenarios::VO_LAB, Path::new(".")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let start_s = asterism_model::time::ns_to_s(asterism_server::store::now_ns());
    let truth = record(&s, dir.path(), 150, start_s);
    let app = spawn_app().await;
    let token = setup(&app, &s).await;
    let path = dir.path().join("edge.toml");
    let odometry = "mode = \"visual\"\n[visual_odometry]\nceiling_height_m = 2.5";
    std::fs::write(&path, edge_toml(&s, app.grpc, &token, odometry)).unwrap();
    let summary = run_robot(&path).await.expect("the recording streams");
    assert_eq!((summary.sent, summary.acked), (150, 150), "{summary:?}");
    let pose = summary.last_pose.expect("a pose");
    let d = (pose.x - truth.0).hypot(pose.y - truth.1);
    assert!(d < 0.05, "final pose {d:.4} m from the truth");
    assert!(pose.ceiling_height_m > 0.0 || pose.landmarks_identified == 0);
    app.stop().await;
}

/// `asterism-edge survey`: a recorded drive along the static lab's first row, from an edge.toml,
/// into a new survey of the robot's map anchored to one landmark; solved, applied, and the
/// replaced map kept as version 1.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recorded_drive_surveys_the_robots_map_through_the_edge_command() {
    let mut s = crate::surveys::scenario();
    s.robot.waypoints = vec![[5.7, 0.6]];
    let dir = tempfile::tempdir().unwrap();
    let start_s = asterism_model::time::ns_to_s(asterism_server::store::now_ns());
    record(&s, dir.path(), 300, start_s);
    let app = spawn_app().await;
    let token = setup(&app, &s).await;
    let config = edge_toml(&s, app.grpc, &token, "csv = \"recording/odometry.csv\"");
    let path = dir.path().join("edge.toml");
    std::fs::write(&path, config).unwrap();
    let out = dir.path().join("survey.json");
    let args = SurveyArgs {
        config: path,
        api: format!("{}/v1", app.base),
        api_key: ADMIN_KEY.into(),
        map: None,
        references: vec!["scl-01".into()],
        ceiling_height_m: None,
        solve: true,
        apply: true,
        out: Some(out.clone()),
    };
    let outcome = survey(&args, tokio::sync::watch::channel(false).1)
        .await
        .expect("the survey drive");
    assert!(outcome.started, "no survey was recording, so one started");
    assert_eq!(outcome.map_id, "lab");
    assert_eq!((outcome.run.sent, outcome.run.acked), (300, 300));
    let solved = outcome.solved.as_ref().expect("solved");
    assert_eq!(solved["frames"], 300, "{solved}");
    let landmarks: Vec<&str> = solved["result"]["map"]["landmarks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l["id"].as_str().unwrap())
        .collect();
    for id in ["scl-01", "scl-06", "scl-11", "scl-16"] {
        assert!(
            landmarks.contains(&id),
            "{id} surveyed and named: {landmarks:?}"
        );
    }
    assert_eq!(outcome.applied_version, Some(2));
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(written["id"], outcome.survey_id.as_str());
    let text = asterism_edge::cli::survey::summary(&outcome);
    eprintln!("{text}");
    assert!(
        text.contains("(started)") && text.contains("now version 2"),
        "{text}"
    );
    let (status, old) = app.get("/v1/maps/lab/versions/1").await;
    assert_eq!(status, reqwest::StatusCode::OK, "{old}");
    app.stop().await;
}
