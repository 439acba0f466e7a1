use std::sync::Arc;

use nalgebra::Matrix3;

use super::*;
use asterism_model::Pose2;

fn header(version: Version) -> Header<'static> {
    Header {
        header_id: 7,
        // 2026-12-17T10:00:00.123456789Z
        now_ns: 1_797_501_600_123_456_789,
        version,
        manufacturer: "Asterism",
        serial_number: "amr-1",
    }
}

fn pose(initialized: bool) -> PoseSnapshot {
    let mut s = PoseSnapshot::uninitialized(Arc::from("hall"), 0);
    s.initialized = initialized;
    s.pose = Pose2::new(1.5, -2.0, 0.5);
    // σ = 1 cm on x and y: score exp(−1/5), deviation 2σ = 0.02 m.
    s.cov = Matrix3::from_diagonal(&nalgebra::Vector3::new(1e-4, 1e-4, 1e-4));
    s
}

#[test]
fn topics_and_headers_follow_the_standard() {
    let h = header(Version::V2_1);
    assert_eq!(
        topic("uagv", &h, "visualization"),
        "uagv/v2/Asterism/amr-1/visualization"
    );
    assert_eq!(
        topic("uagv", &header(Version::V3_0), "connection"),
        "uagv/v3/Asterism/amr-1/connection"
    );
    assert_eq!(timestamp(h.now_ns), "2026-12-17T10:00:00.123Z");
    let m = connection(&h, ConnectionState::Online);
    assert_eq!(m["headerId"], 7);
    assert_eq!(m["version"], "2.1.0");
    assert_eq!(m["manufacturer"], "Asterism");
    assert_eq!(m["serialNumber"], "amr-1");
    assert_eq!(m["timestamp"], "2026-12-17T10:00:00.123Z");
    assert_eq!(m["connectionState"], "ONLINE");
}

#[test]
fn connection_states_take_each_version_s_spelling() {
    let broken = ConnectionState::ConnectionBroken;
    assert_eq!(
        connection(&header(Version::V2_1), broken)["connectionState"],
        "CONNECTIONBROKEN"
    );
    assert_eq!(
        connection(&header(Version::V3_0), broken)["connectionState"],
        "CONNECTION_BROKEN"
    );
    let offline = ConnectionState::Offline;
    assert_eq!(
        connection(&header(Version::V3_0), offline)["connectionState"],
        "OFFLINE"
    );
}

#[test]
fn visualization_carries_the_pose_and_its_quality() {
    let m = visualization(&header(Version::V2_1), &pose(true), Some([0.5, 0.0, 0.1]));
    let p = &m["agvPosition"];
    assert_eq!(
        (p["x"].as_f64(), p["y"].as_f64(), p["theta"].as_f64()),
        (Some(1.5), Some(-2.0), Some(0.5))
    );
    assert_eq!(p["mapId"], "hall");
    assert_eq!(p["positionInitialized"], true);
    assert!((p["localizationScore"].as_f64().unwrap() - (-0.2f64).exp()).abs() < 1e-12);
    assert!((p["deviationRange"].as_f64().unwrap() - 0.02).abs() < 1e-12);
    assert_eq!(
        m["velocity"],
        serde_json::json!({ "vx": 0.5, "vy": 0.0, "omega": 0.1 })
    );

    let m = visualization(&header(Version::V3_0), &pose(false), None);
    let p = &m["mobileRobotPosition"];
    assert_eq!(p["localized"], false);
    assert_eq!(p["x"], 0.0);
    assert_eq!(p["localizationScore"], 0.0);
    assert_eq!(m["referenceStateHeaderId"], 0);
    assert!(m.get("agvPosition").is_none() && m.get("velocity").is_none());
}

#[test]
fn velocity_is_in_the_robot_frame() {
    // Facing +y (θ = π/2), moving 1 m along +y in 2 s and turning 0.2 rad: forward 0.5 m/s.
    let before = Pose2::new(0.0, 0.0, std::f64::consts::FRAC_PI_2 - 0.2);
    let after = Pose2::new(0.0, 1.0, std::f64::consts::FRAC_PI_2);
    let [vx, vy, omega] = velocity(&before, &after, 2.0);
    assert!((vx - 0.5).abs() < 1e-12 && vy.abs() < 1e-12, "{vx} {vy}");
    assert!((omega - 0.1).abs() < 1e-12);
    // Across ±π the turn is the short way round.
    let [_, _, w] = velocity(&Pose2::new(0.0, 0.0, 3.1), &Pose2::new(0.0, 0.0, -3.1), 1.0);
    assert!(
        (w - (2.0 * std::f64::consts::PI - 6.2)).abs() < 1e-12,
        "{w}"
    );
}
