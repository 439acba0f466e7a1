//! The robot's own pose end to end: a simulated robot streams to a real server while its pose
//! output runs beside the link, as `asterism-edge run` runs it. The UDP datagrams a plain socket
//! receives agree with the server's REST pose. Then the server stops for 10 s of driving: the
//! robot-side pose goes on at the odometry's rate (`dead_reckoning`, then `link_lost`) with its
//! covariance growing and the truth inside it; the server comes back on the same database, the
//! link replays, and the pose rejoins (`tracking`, on the server's pose again) without a step
//! beyond what the covariances allow.

use std::net::SocketAddr;
use std::time::Duration;

use asterism_edge::agent::{OdometryMode, SimAgent, SimFrame};
use asterism_edge::link::EdgeLink;
use asterism_edge::pose_out::udp::{UdpLabels, spawn_udp};
use asterism_edge::pose_out::{
    FrameFeed, FrameIds, OdometrySourceKind, PoseDatagram, PoseOutParams, PoseOutput, PoseStatus,
    RobotPose, frame_feed,
};
use asterism_server::store::now_ns;
use tokio::net::UdpSocket;
use tokio::sync::{broadcast, mpsc};

use crate::edge_sim::{drained, link_config, pose_with_seq, scenario, setup};
use crate::harness::spawn_app_at;

/// Frames driven before the server stops, while it is down (10 s at 30 Hz), and after.
const BEFORE: usize = 150;
const DOWN: usize = 300;
const AFTER: usize = 60;

/// The robot, its link and its pose output.
struct Robot {
    agent: SimAgent,
    link: EdgeLink,
    output: PoseOutput,
    feed: FrameFeed,
    sent: u64,
    /// The capture time of the last frame driven, UNIX-epoch s.
    last_t_s: f64,
}

impl Robot {
    /// Drives one frame: its odometry to the pose output first (as `run` does), then the
    /// observation to the server.
    async fn drive(&mut self) -> SimFrame {
        let f = self.agent.next_frame().unwrap().expect("the path goes on");
        self.feed.frame(&f.observation, &self.output).await;
        self.link.send(f.observation.clone()).await.unwrap();
        self.sent = f.observation.seq;
        let t = f.observation.capture_time.as_ref().expect("a capture time");
        self.last_t_s = t.seconds as f64 + f64::from(t.nanos) * 1e-9;
        f
    }
}

/// Collects every robot-side pose as it is published (a broadcast receiver left unread falls
/// behind and loses the oldest).
fn collect(mut rx: broadcast::Receiver<RobotPose>) -> mpsc::UnboundedReceiver<RobotPose> {
    let (tx, out) = mpsc::unbounded_channel();
    tokio::spawn(async move {
        loop {
            match rx.recv().await {
                Ok(p) => {
                    if tx.send(p).is_err() {
                        return;
                    }
                }
                Err(broadcast::error::RecvError::Lagged(n)) => panic!("{n} poses missed"),
                Err(broadcast::error::RecvError::Closed) => return,
            }
        }
    });
    out
}

/// Every robot-side pose collected since the last call, through the one published for the
/// odometry of `t_s` (UNIX-epoch s): the collector is a task of its own and may lag the driving.
async fn published(rx: &mut mpsc::UnboundedReceiver<RobotPose>, t_s: f64) -> Vec<RobotPose> {
    let mut out = Vec::new();
    loop {
        let Ok(Some(p)) = tokio::time::timeout(Duration::from_secs(20), rx.recv()).await else {
            panic!("no pose for the odometry of {t_s} after {}", out.len());
        };
        let done = p.stamp_s >= t_s - 1e-6;
        out.push(p);
        if done {
            return out;
        }
    }
}

/// Waits until the link says its stream is closed; returns how long that took.
async fn link_closed(link: &EdgeLink) -> Duration {
    let start = std::time::Instant::now();
    let mut status = link.status.clone();
    let wait = status.wait_for(|s| !s.connected);
    if tokio::time::timeout(Duration::from_secs(10), wait)
        .await
        .is_err()
    {
        panic!(
            "the link did not notice the server gone within 10 s: {:?}",
            *link.status.borrow()
        );
    }
    start.elapsed()
}

/// Waits until the robot-side pose rests on the server's pose of `seq` with `status`.
async fn robot_side(output: &PoseOutput, seq: u64, status: PoseStatus) -> RobotPose {
    let mut latest = output.latest();
    let wait = latest.wait_for(|p| {
        p.as_ref().is_some_and(|p| {
            p.status == status && p.estimate.as_ref().is_some_and(|e| e.server_seq >= seq)
        })
    });
    match tokio::time::timeout(Duration::from_secs(20), wait).await {
        Ok(Ok(p)) => p.clone().unwrap(),
        _ => panic!(
            "no {status:?} pose on {seq}: {:?}",
            *output.latest().borrow()
        ),
    }
}

/// Reads every datagram on `socket` as it arrives (a socket left unread drops what its buffer
/// cannot hold), parsed.
fn receive(socket: UdpSocket) -> mpsc::UnboundedReceiver<PoseDatagram> {
    let (tx, rx) = mpsc::unbounded_channel();
    tokio::spawn(async move {
        let mut buf = vec![0u8; 8192];
        while let Ok(n) = socket.recv(&mut buf).await {
            let d = serde_json::from_slice(&buf[..n]).expect("one JSON pose");
            if tx.send(d).is_err() {
                return;
            }
        }
    });
    rx
}

/// The datagrams received until one rests on the server's pose of `seq` and is `tracking`.
async fn datagrams_until(
    rx: &mut mpsc::UnboundedReceiver<PoseDatagram>,
    seq: u64,
) -> Vec<PoseDatagram> {
    let mut out: Vec<PoseDatagram> = Vec::new();
    loop {
        let Ok(Some(d)) = tokio::time::timeout(Duration::from_secs(10), rx.recv()).await else {
            panic!("no datagram on {seq} after {}: {:?}", out.len(), out.last());
        };
        let done = d.seq >= seq && d.status == "tracking";
        out.push(d);
        if done {
            return out;
        }
    }
}

/// Position and heading of the server's REST pose.
fn rest_xyt(body: &serde_json::Value) -> (f64, f64, f64) {
    let f = |k: &str| body[k].as_f64().unwrap_or_else(|| panic!("{k}: {body}"));
    (f("x"), f("y"), f("theta"))
}

/// The largest step of the correction between consecutive poses, in units of the σ the pair
/// allows: the published pose minus the previous correction applied to the new odometry.
fn largest_correction_step(poses: &[RobotPose]) -> f64 {
    poses
        .windows(2)
        .filter_map(|w| {
            let (a, b) = (w[0].estimate.as_ref()?, w[1].estimate.as_ref()?);
            let predicted = a.map_to_odom.compose(&w[1].odom);
            let jump = (b.pose.x - predicted.x).hypot(b.pose.y - predicted.y);
            let var = (a.covariance[(0, 0)] + a.covariance[(1, 1)]) / 2.0
                + (b.covariance[(0, 0)] + b.covariance[(1, 1)]) / 2.0;
            Some(jump / var.sqrt())
        })
        .fold(0.0, f64::max)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_robot_side_pose_goes_out_over_udp_and_rides_through_a_server_outage() {
    let s = scenario();
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("fleet.db");
    let app = spawn_app_at(&db).await;
    let token = setup(&app, &s).await;
    let agent = SimAgent::new(&s, now_ns()).expect("agent starts");
    let link = EdgeLink::spawn(link_config(&app, &token, &agent, &s));
    let output = PoseOutput::spawn(
        PoseOutParams::default(),
        link.poses.clone(),
        link.status.clone(),
    );
    let feed = frame_feed(None, OdometryMode::Wheels, &output);
    let socket = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let target: SocketAddr = socket.local_addr().unwrap();
    let labels = UdpLabels {
        robot_id: "wheelchair-1".into(),
        frames: FrameIds::default(),
        odometry: OdometrySourceKind::Wheels,
    };
    let _udp = spawn_udp(target, labels, output.subscribe()).await.unwrap();
    let mut grams_rx = receive(socket);
    let mut rx = collect(output.subscribe());
    let mut robot = Robot {
        agent,
        link,
        output,
        feed,
        sent: 0,
        last_t_s: 0.0,
    };

    // Driving with the server up: the datagrams carry the server's pose, REST's names and units.
    for _ in 0..BEFORE {
        robot.drive().await;
        pose_with_seq(&robot.link, robot.sent).await;
    }
    // A pose goes out with each odometry sample, so the newest rests on the server's pose of the
    // frame before the last, carried over one odometry step.
    let tracking = robot_side(&robot.output, robot.sent - 1, PoseStatus::Tracking).await;
    let grams = datagrams_until(&mut grams_rx, robot.sent - 1).await;
    assert!(grams.len() >= BEFORE, "{} datagrams", grams.len());
    let last = grams.last().unwrap();
    let (status, rest) = app.get("/v1/robots/wheelchair-1/pose").await;
    assert_eq!(status, reqwest::StatusCode::OK, "{rest}");
    let (x, y, theta) = rest_xyt(&rest);
    assert_eq!(rest["seq"].as_u64(), Some(last.seq + 1), "{rest}");
    // The two differ by what the last frame's fix moved the server's pose: millimetres.
    let got = (last.x.unwrap(), last.y.unwrap(), last.theta.unwrap());
    let turn = asterism_model::wrap_angle(got.2 - theta).abs();
    assert!(
        (got.0 - x).hypot(got.1 - y) < 0.01 && turn < 0.01,
        "UDP {got:?} vs REST ({x}, {y}, {theta})"
    );
    assert_eq!(
        (
            last.status.as_str(),
            last.map_id.as_deref(),
            last.frame_id.as_str()
        ),
        ("tracking", Some(s.map_document.id.as_str()), "map")
    );
    let rest_cov: Vec<f64> = rest["covariance"]
        .as_array()
        .expect("REST covariance")
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let udp_cov = last.covariance.expect("a covariance");
    assert!(
        rest_cov
            .iter()
            .zip(udp_cov)
            .all(|(a, b)| (a - b).abs() < 0.5 * a.abs().max(1e-6)),
        "UDP {udp_cov:?} vs REST {rest_cov:?}"
    );
    published(&mut rx, robot.last_t_s).await;

    // The server stops for 10 s of driving: the pose goes on by dead reckoning and says so.
    let (http, grpc) = (app.http, app.grpc);
    app.stop().await;
    // The link notices the server gone (the stream ends with the server); a pose published
    // after that never claims `tracking`, and `link_lost` follows `dead_reckoning` after the
    // link timeout.
    let noticed = link_closed(&robot.link).await;
    assert!(
        noticed < Duration::from_secs(5),
        "noticed after {noticed:?}"
    );
    let mut truth = None;
    for _ in 0..DOWN {
        truth = Some(robot.drive().await.step.truth);
        // as a robot drives: the sinks keep up
        tokio::time::sleep(Duration::from_millis(1)).await;
    }
    let outage = published(&mut rx, robot.last_t_s).await;
    assert!(
        outage.len() >= DOWN - 5,
        "{} poses in {DOWN} frames",
        outage.len()
    );
    let statuses: Vec<PoseStatus> = outage.iter().map(|p| p.status).collect();
    assert!(
        !statuses.contains(&PoseStatus::Tracking)
            && statuses.first() == Some(&PoseStatus::DeadReckoning),
        "{statuses:?}"
    );
    let end = outage.last().unwrap();
    assert_eq!(end.status, PoseStatus::LinkLost);
    let e = end.estimate.as_ref().expect("a dead-reckoned pose");
    let before = tracking.estimate.as_ref().unwrap().covariance;
    assert!(
        e.covariance.trace() > 2.0 * before.trace(),
        "the covariance grew"
    );
    let truth = truth.unwrap();
    let sigma = ((e.covariance[(0, 0)] + e.covariance[(1, 1)]) / 2.0).sqrt();
    let off = (e.pose.x - truth.x).hypot(e.pose.y - truth.y);
    assert!(
        off < 4.0 * sigma,
        "after 10 s without the server: {off:.3} m from the truth, σ {sigma:.3} m"
    );

    // The server is back: the link replays, and the pose rejoins the server's.
    let app = crate::harness::spawn_app_on(
        &db,
        std::sync::Arc::new(asterism_server::clock::SystemClock),
        http,
        grpc,
    )
    .await;
    drained(&robot.link, robot.sent).await;
    for _ in 0..AFTER {
        robot.drive().await;
        pose_with_seq(&robot.link, robot.sent).await;
    }
    let rejoined = robot_side(&robot.output, robot.sent - 1, PoseStatus::Tracking).await;
    let after = published(&mut rx, robot.last_t_s).await;
    let step = largest_correction_step(&after);
    assert!(
        step <= 11.34f64.sqrt(),
        "the correction stepped by {step:.2} σ on rejoining"
    );
    let (status, rest) = app.get("/v1/robots/wheelchair-1/pose").await;
    assert_eq!(status, reqwest::StatusCode::OK, "{rest}");
    let (x, y, _) = rest_xyt(&rest);
    let p = rejoined.estimate.unwrap().pose;
    assert!(
        (p.x - x).hypot(p.y - y) < 0.01,
        "robot-side ({}, {}) vs REST ({x}, {y}) after the blend",
        p.x,
        p.y
    );
    robot.link.close(Duration::from_secs(1)).await;
    app.stop().await;
}
