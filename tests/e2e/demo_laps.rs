//! The demo keeps going: its robots drive the path lap after lap, so a robot that finished its
//! first lap is still `online`, `tracking` and moving, as the live map shows it. The path is the
//! demo's own A-B-C-B-A run, driven faster (no pauses) so that a lap takes seconds.

use std::path::Path;
use std::time::{Duration, Instant};

use asterism::demo::{Demo, DemoOptions};
use asterism_edge::sim::robot::RobotSim;
use asterism_edge::sim::scenario::Scenario;
use asterism_edge::sim::scenarios;

/// The A-B-C-B-A run at 1.5 m/s, turning at 2 rad/s, without its pauses.
fn fast_abcba() -> Scenario {
    let mut s = Scenario::parse(scenarios::ABCBA, Path::new(".")).unwrap();
    s.robot.speed_m_per_s = 1.5;
    s.robot.turn_rate_rad_per_s = 2.0;
    s.robot.pause_s = 0.0;
    s
}

/// `GET /v1/robots/robot-0`: (status, connection, x, y).
async fn robot_0(client: &reqwest::Client, demo: &Demo) -> (String, String, f64, f64) {
    let url = format!("http://{}/v1/robots/robot-0", demo.http_addr());
    let r: serde_json::Value = client
        .get(url)
        .bearer_auth(demo.admin_key())
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let text = |v: &serde_json::Value| v.as_str().unwrap_or("").to_owned();
    (
        text(&r["pose"]["status"]),
        text(&r["connection"]["state"]),
        r["pose"]["x"].as_f64().unwrap_or(f64::NAN),
        r["pose"]["y"].as_f64().unwrap_or(f64::NAN),
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_demo_robot_is_online_tracking_and_moving_after_its_first_lap() {
    let scenario = fast_abcba();
    let mut one_lap = scenario.robot.clone();
    one_lap.laps = 1;
    let lap_s = RobotSim::path_time_estimate(&one_lap);
    assert!(lap_s.is_finite() && lap_s < 30.0, "one lap takes {lap_s} s");
    let demo = Demo::start(DemoOptions {
        robots: 1,
        http_addr: "127.0.0.1:0".parse().unwrap(),
        grpc_addr: "127.0.0.1:0".parse().unwrap(),
        stagger_s: 0.0,
        ros2: false,
        scenario: Some(scenario),
        ..DemoOptions::default()
    })
    .await
    .unwrap();
    let client = reqwest::Client::new();
    // Past the end of the first lap (its estimate is an upper bound), then a few seconds into
    // the second: the robot must still stream, be tracked and move.
    tokio::time::sleep(Duration::from_secs_f64(lap_s + 2.0)).await;
    let start = Instant::now();
    let first = robot_0(&client, &demo).await;
    let (mut moved, mut tracked) = (0.0_f64, 0);
    while start.elapsed() < Duration::from_secs(10) && (moved < 0.3 || tracked == 0) {
        tokio::time::sleep(Duration::from_millis(250)).await;
        let (status, connection, x, y) = robot_0(&client, &demo).await;
        assert_eq!(connection, "online", "after a lap of {lap_s:.0} s");
        // Between two landmarks a robot dead-reckons for a moment; it is never lost.
        assert!(
            status == "tracking" || status == "dead_reckoning",
            "{status} after a lap of {lap_s:.0} s"
        );
        tracked += usize::from(status == "tracking");
        moved = moved.max((x - first.2).hypot(y - first.3));
    }
    assert_eq!(first.1, "online");
    assert!(tracked > 0, "never tracking in its second lap");
    assert!(
        moved >= 0.3,
        "the robot moved only {moved:.2} m in its second lap"
    );
    demo.stop().await.unwrap();
}
