//! Server and edge together: a simulated robot renders its camera frames,
//! the edge pipeline turns them into bearings, the edge link streams them,
//! and the server's pose is compared with the simulator's truth. Then the
//! server is stopped mid-run and started again on the same database: the
//! link reconnects and replays, and no odometry is lost. Last, `sim` with an
//! API key prepares a fresh server itself over REST (map and robot).

use std::path::Path;
use std::time::Duration;

use asterism_edge::agent::{SimAgent, SimFrame};
use asterism_edge::cli::api::Api;
use asterism_edge::cli::simulate::{SimulateOptions, ensure_map, prepare, simulate};
use asterism_edge::link::{EdgeLink, LinkConfig};
use asterism_edge::pose_out::PoseOutConfig;
use asterism_edge::sim::scenario::Scenario;
use asterism_edge::sim::scenarios;
use asterism_model::map::MapDocument;
use asterism_proto::v1 as pb;
use asterism_server::store::now_ns;

use crate::harness::{ADMIN_KEY, TestApp, spawn_app_at};

/// The paper's A-B-C-B-A scenario (three 2-LED landmarks, wheelchair
/// odometry) on a rigid robot under a carefully surveyed ceiling. Two error
/// sources of the example scenario set floors this test is not about (the
/// accuracy benchmark keeps them): the wheelchair's rocking (0.3° σ) moves a
/// fix by 1.4 cm σ at this ceiling height, and a 2 mm survey error per LED
/// turns a 25 cm two-LED landmark by 0.6° σ. Here: an AGV's 0.06° and 0.5 mm.
pub fn scenario() -> Scenario {
    let mut s =
        Scenario::parse(scenarios::ABCBA, Path::new(".")).expect("the example scenario parses");
    s.camera.mount.tilt_sigma_rad = 0.001;
    s.map.survey_sigma_m = 0.0005;
    s
}

fn hello(robot_id: &str, agent: &SimAgent, scenario: &Scenario) -> pb::Hello {
    pb::Hello {
        session: 4242,
        bearing_errors: Some(scenario.camera.mount.declared_errors()),
        sent_time: None,
        ..agent.hello(robot_id, scenario)
    }
}

pub async fn setup(app: &TestApp, scenario: &Scenario) -> String {
    let map = serde_json::to_value(&scenario.map_document).unwrap();
    let (status, body) = app.post("/v1/maps", &map).await;
    assert_eq!(status, reqwest::StatusCode::CREATED, "{body}");
    app.register("wheelchair-1", scenario.map_document.id.as_str())
        .await
}

/// Waits until the link has every observation acknowledged.
pub async fn drained(link: &EdgeLink, seq: u64) {
    let ok = link.wait_acked(seq, Duration::from_secs(30)).await;
    assert!(ok, "acknowledged up to {seq}: {:?}", *link.status.borrow());
}

/// Sends the next `n` frames; returns them.
async fn stream(agent: &mut SimAgent, link: &EdgeLink, n: usize) -> Vec<SimFrame> {
    let mut frames = Vec::new();
    for _ in 0..n {
        let Some(f) = agent.next_frame().expect("simulated frame") else {
            break;
        };
        link.send(f.observation.clone()).await.unwrap();
        frames.push(f);
    }
    frames
}

pub fn link_config(
    app: &TestApp,
    token: &str,
    agent: &SimAgent,
    scenario: &Scenario,
) -> LinkConfig {
    let mut config = LinkConfig::new(
        format!("http://{}", app.grpc),
        token,
        hello("wheelchair-1", agent, scenario),
    );
    config.backoff_initial = Duration::from_millis(20);
    config.backoff_max = Duration::from_millis(200);
    config
}

/// Waits for the server's pose of observation `seq`.
pub async fn pose_with_seq(link: &EdgeLink, seq: u64) -> pb::PoseEstimate {
    let mut poses = link.poses.clone();
    let wait = poses.wait_for(|p| p.as_ref().is_some_and(|p| p.seq >= seq));
    match tokio::time::timeout(Duration::from_secs(20), wait).await {
        Ok(Ok(pose)) => pose.clone().expect("a pose"),
        _ => panic!("no pose for {seq}: {:?}", *link.status.borrow()),
    }
}

/// Sends one frame and waits for the server's pose of it.
async fn step(agent: &mut SimAgent, link: &EdgeLink) -> (SimFrame, pb::PoseEstimate) {
    let f = stream(agent, link, 1).await.pop().expect("frame");
    let pose = pose_with_seq(link, f.observation.seq).await;
    (f, pose)
}

/// The served pose after all `n` frames, without interruption.
async fn reference_run(scenario: &Scenario, start: i64, n: u64) -> pb::PoseEstimate {
    let app = crate::harness::spawn_app().await;
    let token = setup(&app, scenario).await;
    let mut agent = SimAgent::new(scenario, start).expect("agent starts");
    let link = EdgeLink::spawn(link_config(&app, &token, &agent, scenario));
    stream(&mut agent, &link, n as usize).await;
    drained(&link, n).await;
    let pose = pose_with_seq(&link, n).await;
    link.close(Duration::from_secs(1)).await;
    app.stop().await;
    pose
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_simulated_robot_localizes_and_survives_a_server_restart() {
    let scenario = scenario();
    let start = now_ns();
    let (before, gap) = (240u64, 60u64);
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("fleet.db");
    let app = spawn_app_at(&db).await;
    let token = setup(&app, &scenario).await;
    let mut agent = SimAgent::new(&scenario, start).expect("agent starts");
    let link = EdgeLink::spawn(link_config(&app, &token, &agent, &scenario));

    // Drive, checking every served pose where a landmark is in view.
    let (mut worst_d, mut worst_a, mut in_view) = (0.0f64, 0.0f64, 0);
    for _ in 0..before {
        let (f, pose) = step(&mut agent, &link).await;
        if f.observation.leds.len() >= 2 && pose.status == pb::TrackingStatus::Tracking as i32 {
            let t = &f.step.truth;
            worst_d = worst_d.max(((pose.x - t.x).powi(2) + (pose.y - t.y).powi(2)).sqrt());
            worst_a = worst_a.max(
                asterism_model::wrap_angle(pose.theta - t.theta)
                    .abs()
                    .to_degrees(),
            );
            in_view += 1;
        }
    }
    assert!(in_view > 50, "landmarks were in view for {in_view} frames");
    assert!(
        worst_d < 0.03 && worst_a < 1.0,
        "worst error with a landmark in view: {worst_d:.4} m, {worst_a:.3}°"
    );

    // The server stops; the robot drives on and its link buffers.
    let (http, grpc) = (app.http, app.grpc);
    app.stop().await;
    stream(&mut agent, &link, gap as usize).await;
    let app = crate::harness::spawn_app_on(
        &db,
        std::sync::Arc::new(asterism_server::clock::SystemClock),
        http,
        grpc,
    )
    .await;
    drained(&link, before + gap).await;
    let status = link.status.borrow().clone();
    assert!(status.connects >= 2, "the link reconnected: {status:?}");
    let resumed = pose_with_seq(&link, before + gap).await;
    link.close(Duration::from_secs(1)).await;
    app.stop().await;

    // No odometry was lost: the same frames without the gap give the same pose.
    let reference = reference_run(&scenario, start, before + gap).await;
    assert_eq!(resumed.seq, reference.seq);
    let d = ((resumed.x - reference.x).powi(2) + (resumed.y - reference.y).powi(2)).sqrt();
    let a = asterism_model::wrap_angle(resumed.theta - reference.theta).abs();
    assert!(
        d < 1e-6 && a < 1e-6,
        "after the gap {d} m, {a} rad from the uninterrupted run"
    );
}

/// `sim` with an admin key prepares a fresh server itself: it creates the scenario's map,
/// registers its robot and streams, and the server acknowledges everything. With the map in
/// place a robot registered by hand is checked and keeps its token; a robot registered already
/// is not registered again; a map whose landmarks differ from the scenario's is refused, by name.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sim_creates_its_map_and_registers_its_robot_over_rest() {
    let app = crate::harness::spawn_app().await;
    let scenario = scenario();
    let map_id = scenario.map_document.id.clone();
    let poses = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let api = Api {
        url: format!("{}/v1", app.base),
        key: ADMIN_KEY.into(),
    };
    let opts = SimulateOptions {
        server: format!("http://{}", app.grpc),
        robot_id: "sim-1".into(),
        token: None,
        api: Some(api.clone()),
        realtime: false,
        frames: Some(40),
        report_every: 1000,
        pose_out: PoseOutConfig {
            udp: Some(poses.local_addr().unwrap()),
            ..PoseOutConfig::default()
        },
    };
    let summary = simulate(&scenario, &opts, now_ns())
        .await
        .expect("sim runs");
    assert_eq!((summary.sent, summary.acked), (40, 40));
    // The robot-side pose went out as UDP JSON, one datagram per frame's odometry.
    let mut buf = vec![0u8; 4096];
    let mut statuses = Vec::new();
    while let Ok(Ok(n)) =
        tokio::time::timeout(Duration::from_millis(200), poses.recv(&mut buf)).await
    {
        let doc: serde_json::Value = serde_json::from_slice(&buf[..n]).unwrap();
        assert_eq!(doc["robot_id"], "sim-1");
        statuses.push(doc["status"].as_str().unwrap().to_owned());
    }
    assert_eq!(statuses.len(), 40, "{statuses:?}");
    assert!(statuses.iter().any(|s| s == "tracking"), "{statuses:?}");
    let (status, map) = app.get(&format!("/v1/maps/{map_id}")).await;
    assert_eq!(status, reqwest::StatusCode::OK, "{map}");
    let map: MapDocument = serde_json::from_value(map).unwrap();
    assert_eq!(map, scenario.map_document);
    let (status, robot) = app.get("/v1/robots/sim-1").await;
    assert_eq!(status, reqwest::StatusCode::OK, "{robot}");
    assert_eq!(robot["map_id"], map_id.as_str());

    let token = app.register("sim-2", &map_id).await;
    let checked = prepare(&api, &scenario, "sim-2", Some(&token)).await;
    assert_eq!(checked.expect("the map matches"), token);
    let err = prepare(&api, &scenario, "sim-1", None).await.unwrap_err();
    assert!(
        err.to_string()
            .starts_with("robot `sim-1` is registered already"),
        "{err:#}"
    );

    // Someone moves a landmark on the server: sim refuses to run against that map.
    let mut moved = scenario.map_document.clone();
    for led in &mut moved.landmarks[1].leds {
        led.x += 0.25;
    }
    let (status, body) = app
        .put(
            &format!("/v1/maps/{map_id}"),
            &serde_json::to_value(&moved).unwrap(),
        )
        .await;
    assert_eq!(status, reqwest::StatusCode::OK, "{body}");
    let landmark = &scenario.map_document.landmarks[1].id;
    let expected = format!("landmark `{landmark}` has an LED 0.250 m from the scenario's");
    let err = ensure_map(&api, &scenario.map_document).await.unwrap_err();
    assert!(err.to_string().contains(&expected), "{err:#}");
    let again = SimulateOptions {
        robot_id: "sim-2".into(),
        token: Some(token),
        ..opts
    };
    let err = simulate(&scenario, &again, now_ns()).await.unwrap_err();
    assert!(err.to_string().contains(&expected), "{err:#}");
    app.stop().await;
}
