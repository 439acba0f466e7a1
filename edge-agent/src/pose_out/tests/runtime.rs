//! The task around the tracker: odometry in (queued, or live over UDP), server poses and the
//! link's state from the link's watches, poses out to a subscriber and as UDP JSON datagrams.

use std::time::Duration;

use asterism_model::Pose2;
use asterism_proto::v1 as pb;
use nalgebra::Matrix3;
use tokio::net::UdpSocket;
use tokio::sync::watch;

use super::{assert_pose, odom};
use crate::agent::LiveOdometry;
use crate::link::LinkStatus;
use crate::pose_out::udp::{UdpLabels, spawn_udp};
use crate::pose_out::{
    Estimate, FrameIds, OdometrySourceKind, PoseDatagram, PoseOutParams, PoseOutput, PoseStatus,
    RobotPose, ServerStatus, spawn_live_feed,
};

/// The server's pose of observation `seq` for capture time `t_s`.
fn estimate(seq: u64, t_s: f64, x: f64) -> pb::PoseEstimate {
    pb::PoseEstimate {
        seq,
        map_id: "lab".into(),
        x,
        y: 0.0,
        theta: 0.0,
        covariance: vec![1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-6],
        stamp: Some(asterism_proto::timestamp_from_ns(
            asterism_model::time::s_to_ns(t_s),
        )),
        status: pb::TrackingStatus::Tracking as i32,
        last_fix_age_s: 0.0,
        ..pb::PoseEstimate::default()
    }
}

fn connected() -> LinkStatus {
    LinkStatus {
        connected: true,
        ..LinkStatus::default()
    }
}

#[test]
fn a_datagram_has_the_rest_names_and_units() {
    #[rustfmt::skip]
    let covariance = Matrix3::new(
        0.01, 0.002, 0.003,
        0.002, 0.04, 0.005,
        0.003, 0.005, 0.0006,
    );
    let pose = RobotPose {
        stamp_s: 1_700_000_000.25,
        odom: Pose2::new(1.0, 2.0, 0.5),
        status: PoseStatus::LinkLost,
        link_connected: false,
        estimate: Some(Estimate {
            pose: Pose2::new(3.0, 4.0, -0.5),
            covariance,
            map_to_odom: Pose2::new(0.5, 0.25, -1.0),
            server_seq: 42,
            server_stamp_s: 1_700_000_000.0,
            server_status: ServerStatus::Tracking,
            map_id: "lab-2f".into(),
            server_age_s: 0.25,
            last_fix_age_s: Some(1.25),
            blend_remaining_s: 0.0,
        }),
    };
    let doc = PoseDatagram::new("robot-0", &FrameIds::default(), "wheels", &pose);
    let json = serde_json::to_value(&doc).unwrap();
    assert_eq!(json["x"], 3.0);
    assert_eq!(json["theta"], -0.5);
    assert_eq!(json["covariance"][1], 0.002);
    assert_eq!(json["covariance"][5], 0.005);
    // Nanoseconds from f64 seconds: within a microsecond at this epoch.
    assert!(
        json["stamp"]
            .as_str()
            .unwrap()
            .starts_with("2023-11-14T22:13:20.2"),
        "{json}"
    );
    let ns = json["stamp_ns"].as_i64().unwrap();
    assert!((ns - 1_700_000_000_250_000_000).abs() < 1000, "{ns}");
    assert_eq!(json["server_stamp"], "2023-11-14T22:13:20Z");
    assert_eq!(
        (json["status"].as_str(), json["server_status"].as_str()),
        (Some("link_lost"), Some("tracking"))
    );
    assert_eq!(
        (json["seq"].as_u64(), json["map_id"].as_str()),
        (Some(42), Some("lab-2f"))
    );
    assert_eq!(json["map_to_odom"]["theta"], -1.0);
    assert_eq!(json["odom"]["y"], 2.0);
    assert_eq!(
        (json["frame_id"].as_str(), json["child_frame_id"].as_str()),
        (Some("map"), Some("base_link"))
    );
    assert_eq!(json["odom_frame_id"], "odom");
    assert_eq!(
        (
            json["last_fix_age_s"].as_f64(),
            json["link_connected"].as_bool()
        ),
        (Some(1.25), Some(false))
    );
    let bare = RobotPose {
        estimate: None,
        status: PoseStatus::Uninitialized,
        ..pose
    };
    let json = serde_json::to_value(PoseDatagram::new(
        "robot-0",
        &FrameIds::default(),
        "visual",
        &bare,
    ))
    .unwrap();
    for field in [
        "x",
        "y",
        "theta",
        "covariance",
        "map_id",
        "map_to_odom",
        "last_fix_age_s",
    ] {
        assert!(json[field].is_null(), "{field}: {json}");
    }
    assert_eq!(
        (json["seq"].as_u64(), json["odometry"].as_str()),
        (Some(0), Some("visual"))
    );
}

/// Odometry queued, a server pose on the link's watch, the poses as UDP datagrams to a plain
/// socket.
#[tokio::test]
async fn poses_go_out_as_udp_json_at_the_odometrys_rate() {
    let (pose_tx, poses) = watch::channel(None);
    let (_link_tx, link) = watch::channel(connected());
    let output = PoseOutput::spawn(PoseOutParams::default(), poses, link);
    let receiver = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let labels = UdpLabels {
        robot_id: "robot-0".into(),
        frames: FrameIds::default(),
        odometry: OdometrySourceKind::Wheels,
    };
    let _udp = spawn_udp(receiver.local_addr().unwrap(), labels, output.subscribe())
        .await
        .unwrap();
    let mut latest = output.latest();
    output
        .odometry(odom(100.0, 0.0, 0.0, 0.0, Matrix3::zeros()))
        .await;
    // The first sample is out (uninitialized) before the server's pose arrives.
    latest.wait_for(Option::is_some).await.unwrap();
    pose_tx.send_replace(Some(estimate(1, 100.0, 5.0)));
    // Wait until the task has the server pose before the next sample.
    tokio::time::sleep(Duration::from_millis(50)).await;
    for k in 1..=3 {
        let x = f64::from(k) * 0.25;
        output
            .odometry(odom(100.0 + x, x, 0.0, 0.0, Matrix3::zeros()))
            .await;
    }
    let mut buf = vec![0u8; 4096];
    let mut docs = Vec::new();
    while docs.len() < 4 {
        let n = tokio::time::timeout(Duration::from_secs(5), receiver.recv(&mut buf))
            .await
            .expect("a datagram")
            .unwrap();
        docs.push(serde_json::from_slice::<PoseDatagram>(&buf[..n]).unwrap());
    }
    assert_eq!(docs[0].status, "uninitialized");
    assert_eq!(docs[3].status, "tracking");
    assert_eq!(
        (docs[3].x, docs[3].seq, docs[3].robot_id.as_str()),
        (Some(5.75), 1, "robot-0")
    );
    let last = latest
        .wait_for(|p| p.as_ref().is_some_and(|p| p.stamp_s == 100.75))
        .await
        .unwrap();
    assert_pose(
        &last.as_ref().unwrap().estimate.as_ref().unwrap().pose,
        5.75,
        0.0,
        0.0,
        1e-12,
    );
}

/// Every live odometry line becomes one robot-side pose.
#[tokio::test]
async fn live_odometry_drives_the_output_sample_by_sample() {
    let live = LiveOdometry::bind("127.0.0.1:0".parse().unwrap())
        .await
        .unwrap();
    let (_pose_tx, poses) = watch::channel(None);
    let (_link_tx, link) = watch::channel(connected());
    let output = PoseOutput::spawn(PoseOutParams::default(), poses, link);
    let mut out = output.subscribe();
    let _feed = spawn_live_feed(&live, output.feed());
    let tx = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    tx.send_to(
        b"10.0,0,0,0,0,0,0\n10.02,0.02,0,0,0,0,0\n",
        live.local_addr(),
    )
    .await
    .unwrap();
    tx.send_to(b"10.04,0.04,0,0.01,0.001,0.001,0.0001", live.local_addr())
        .await
        .unwrap();
    let mut stamps = Vec::new();
    while stamps.len() < 3 {
        let p = tokio::time::timeout(Duration::from_secs(5), out.recv())
            .await
            .expect("a pose")
            .unwrap();
        assert_eq!(p.status, PoseStatus::Uninitialized);
        stamps.push(p.stamp_s);
    }
    assert_eq!(stamps, [10.0, 10.02, 10.04]);
}
