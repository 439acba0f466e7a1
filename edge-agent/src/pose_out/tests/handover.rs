//! The hand-over to a new server pose (taken within the gate, blended beyond it) and the status
//! transitions through link loss, with hand-checked numbers. Times step by 1/8 s so that they are
//! exact in binary.

use asterism_model::Pose2;
use nalgebra::Matrix3;

use super::{assert_matrix, assert_pose, odom, server, tracker, tracker_with};
use crate::pose_out::{Handover, OdomRefused, PoseOutParams, PoseStatus, ServerStatus};

/// Driving along x at 1 m/s in an odometry frame that is the map's, sample `k` at 100 + k/8 s,
/// without odometry noise.
fn drive(k: u32) -> crate::pose_out::OdomPose {
    let x = f64::from(k) / 8.0;
    odom(100.0 + x, x, 0.0, 0.0, Matrix3::zeros())
}

fn diag(x: f64, y: f64, theta: f64) -> Matrix3<f64> {
    Matrix3::from_diagonal(&[x, y, theta].into())
}

/// A new server pose 1 cm off: `d² = 0.01² / (0.01 + 0.01) = 0.005 ≤ 11.34`, taken at once.
#[test]
fn a_pose_within_the_gate_is_taken_at_once() {
    let mut t = tracker();
    t.on_odometry(drive(0)).unwrap();
    let cov = diag(0.01, 0.01, 1e-4);
    t.on_server_pose(server(
        1,
        100.0,
        Pose2::new(0.0, 0.0, 0.0),
        cov,
        ServerStatus::Tracking,
    ));
    t.on_odometry(drive(4)).unwrap();
    let s = server(
        2,
        100.5,
        Pose2::new(0.51, 0.0, 0.0),
        cov,
        ServerStatus::Tracking,
    );
    match t.on_server_pose(s) {
        Handover::Taken { mahalanobis2 } => assert!((mahalanobis2 - 0.005).abs() < 1e-12),
        other => panic!("{other:?}"),
    }
    let e = t.on_odometry(drive(5)).unwrap().estimate.unwrap();
    assert_pose(&e.pose, 0.635, 0.0, 0.0, 1e-12);
    assert_eq!((e.server_seq, e.blend_remaining_s), (2, 0.0));
}

/// The dead-reckoned pose is at x = 0.5 when the server says 1.5 (σ 0.1 m each):
/// `e = 0.5 − 1.5 = −1`, `d² = 1 / 0.02 = 50` — beyond the gate, so the published pose starts at
/// the old one and reaches the server's by the end of `blend_s` = 1 s. At k = 5 (1/8 s in) the
/// new correction gives 1.625 and 7/8 of the offset is left: 1.625 − 0.875 = 0.75, a step of
/// 0.125 m — the odometry's own — where taking it at once would have jumped 1 m. The covariance
/// carries the offset left as `r rᵀ`: `σ_x² = 0.01 + 0.875²`.
#[test]
fn a_pose_beyond_the_gate_is_blended_in() {
    let mut t = tracker();
    t.on_odometry(drive(0)).unwrap();
    let cov = diag(0.01, 0.01, 1e-4);
    t.on_server_pose(server(
        1,
        100.0,
        Pose2::new(0.0, 0.0, 0.0),
        cov,
        ServerStatus::Tracking,
    ));
    for k in 1..=4 {
        t.on_odometry(drive(k)).unwrap();
    }
    let s = server(
        2,
        100.5,
        Pose2::new(1.5, 0.0, 0.0),
        cov,
        ServerStatus::Tracking,
    );
    match t.on_server_pose(s) {
        Handover::Blending {
            mahalanobis2,
            offset,
        } => {
            assert!((mahalanobis2 - 50.0).abs() < 1e-9, "{mahalanobis2}");
            assert_eq!(offset, nalgebra::Vector3::new(-1.0, 0.0, 0.0));
        }
        other => panic!("{other:?}"),
    }
    let e = t.on_odometry(drive(5)).unwrap().estimate.unwrap();
    assert_pose(&e.pose, 0.75, 0.0, 0.0, 1e-12);
    assert_eq!(e.blend_remaining_s, 0.875);
    // The new anchor's own covariance after 1/8 m: J = [[1, 0, 0], [0, 1, 1/8], [0, 0, 1]].
    #[rustfmt::skip]
    let expected = Matrix3::new(
        0.01 + 0.875 * 0.875, 0.0, 0.0,
        0.0, 0.01 + 1e-4 / 64.0, 1e-4 / 8.0,
        0.0, 1e-4 / 8.0, 1e-4,
    );
    assert_matrix(&e.covariance, &expected, 1e-15);
    // A server pose during the blend becomes its target; the blend still ends at 101.5 s.
    t.on_odometry(drive(6)).unwrap();
    let s = server(
        3,
        100.75,
        Pose2::new(1.75, 0.0, 0.0),
        cov,
        ServerStatus::Tracking,
    );
    assert!(matches!(t.on_server_pose(s), Handover::Blending { .. }));
    // At k = 7: 1.875 with 5/6 of the 0.75 left at 100.75 s: 1.875 − 0.625 = 1.25, on the line.
    let e = t.on_odometry(drive(7)).unwrap().estimate.unwrap();
    assert_pose(&e.pose, 1.25, 0.0, 0.0, 1e-12);
    for k in 8..=11 {
        t.on_odometry(drive(k)).unwrap();
    }
    let e = t.on_odometry(drive(12)).unwrap().estimate.unwrap();
    assert_pose(&e.pose, 2.5, 0.0, 0.0, 1e-12);
    assert_eq!(e.blend_remaining_s, 0.0);
    assert_pose(&e.map_to_odom, 1.0, 0.0, 0.0, 1e-12);
}

/// With `blend_s = 0` every hand-over is taken at once, and a pose on another map is never
/// blended.
#[test]
fn no_blend_time_or_another_map_takes_the_pose_at_once() {
    let params = PoseOutParams {
        blend_s: 0.0,
        ..PoseOutParams::default()
    };
    let mut t = tracker_with(params);
    let cov = diag(0.01, 0.01, 1e-4);
    t.on_odometry(drive(0)).unwrap();
    t.on_server_pose(server(
        1,
        100.0,
        Pose2::new(0.0, 0.0, 0.0),
        cov,
        ServerStatus::Tracking,
    ));
    t.on_odometry(drive(1)).unwrap();
    let far = server(
        2,
        100.125,
        Pose2::new(5.0, 0.0, 0.0),
        cov,
        ServerStatus::Tracking,
    );
    assert!(matches!(t.on_server_pose(far), Handover::Taken { .. }));
    let mut t = tracker();
    t.on_odometry(drive(0)).unwrap();
    t.on_server_pose(server(
        1,
        100.0,
        Pose2::new(0.0, 0.0, 0.0),
        cov,
        ServerStatus::Tracking,
    ));
    t.on_odometry(drive(1)).unwrap();
    let mut other = server(
        2,
        100.125,
        Pose2::new(5.0, 0.0, 0.0),
        cov,
        ServerStatus::Tracking,
    );
    other.map_id = "lab-3f".into();
    assert_eq!(t.on_server_pose(other), Handover::Initialized);
    let e = t.on_odometry(drive(2)).unwrap().estimate.unwrap();
    assert_eq!((e.map_id.as_str(), e.pose.x), ("lab-3f", 5.125));
}

/// Server poses are used in stamp order: one newer than the odometry waits for it, one not newer
/// than the anchor is stale, one older than the history is dropped; the server's
/// `uninitialized` changes nothing.
#[test]
fn late_early_and_stale_server_poses() {
    let params = PoseOutParams {
        history_s: 1.0,
        ..PoseOutParams::default()
    };
    let mut t = tracker_with(params);
    let cov = diag(0.01, 0.01, 1e-4);
    let at = |seq, stamp: f64, x| {
        server(
            seq,
            stamp,
            Pose2::new(x, 0.0, 0.0),
            cov,
            ServerStatus::Tracking,
        )
    };
    assert_eq!(t.on_server_pose(at(1, 100.0, 1.0)), Handover::Pending);
    assert!(
        t.on_odometry(drive(0)).unwrap().estimate.is_some(),
        "applied on arrival"
    );
    assert_eq!(t.on_server_pose(at(1, 100.0, 1.0)), Handover::Stale);
    for k in 1..=16 {
        t.on_odometry(drive(k)).unwrap();
    }
    // The history keeps 1 s: 101.0 … 102.0; a pose for 100.5 s comes too late.
    assert_eq!(t.on_server_pose(at(2, 100.5, 1.5)), Handover::OutOfHistory);
    let unknown = server(3, 101.5, Pose2::default(), cov, ServerStatus::Uninitialized);
    assert_eq!(t.on_server_pose(unknown), Handover::Uninitialized);
    let e = t.on_odometry(drive(17)).unwrap().estimate.unwrap();
    assert_eq!((e.server_seq, e.pose.x), (1, 1.0 + 17.0 / 8.0));
    let bad = server(4, f64::NAN, Pose2::default(), cov, ServerStatus::Tracking);
    assert!(matches!(t.on_server_pose(bad), Handover::Refused(_)));
}

/// The statuses through a link loss: uninitialized before any server pose; tracking while the
/// tracking server pose is at most 1 s old; dead reckoning after that, and at once when the link
/// drops; link lost once no server pose came for 3 s — the pose goes on, its covariance growing;
/// tracking again when the link returns with a fresh pose. The server's own `lost` shows through.
#[test]
fn link_loss_status_transitions() {
    let noisy = |k: u32| {
        // 1e-4 m² of variance per metre driven along x, cumulative.
        let x = f64::from(k) / 8.0;
        odom(100.0 + x, x, 0.0, 0.0, diag(1e-4 * x, 0.0, 0.0))
    };
    let mut t = tracker();
    let status = |t: &mut crate::pose_out::PoseTracker, k| t.on_odometry(noisy(k)).unwrap().status;
    assert_eq!(status(&mut t, 0), PoseStatus::Uninitialized);
    let cov = diag(1e-4, 1e-4, 1e-6);
    t.on_server_pose(server(
        1,
        100.0,
        Pose2::default(),
        cov,
        ServerStatus::Tracking,
    ));
    assert_eq!(status(&mut t, 8), PoseStatus::Tracking, "1 s old");
    assert_eq!(status(&mut t, 9), PoseStatus::DeadReckoning, "1.125 s old");
    t.on_server_pose(server(
        2,
        101.125,
        Pose2::new(1.125, 0.0, 0.0),
        cov,
        ServerStatus::Tracking,
    ));
    assert_eq!(status(&mut t, 10), PoseStatus::Tracking);
    t.set_link(false);
    assert_eq!(
        status(&mut t, 11),
        PoseStatus::DeadReckoning,
        "the link dropped"
    );
    let mut last_var = 0.0;
    // The last server pose is for 101.125 s; 3 s later is k = 33 (104.125 s), still not longer.
    for k in 12..=33 {
        let out = t.on_odometry(noisy(k)).unwrap();
        assert_eq!(out.status, PoseStatus::DeadReckoning, "k = {k}");
        let var = out.estimate.unwrap().covariance[(0, 0)];
        assert!(var > last_var, "the covariance grows: {var} at k = {k}");
        last_var = var;
    }
    let out = t.on_odometry(noisy(34)).unwrap();
    assert_eq!(
        out.status,
        PoseStatus::LinkLost,
        "3.125 s without a server pose"
    );
    let e = out.estimate.expect("the pose goes on");
    assert_pose(&e.pose, 34.0 / 8.0, 0.0, 0.0, 1e-12);
    // σ_x² = 1e-4 (server) + 1e-4 · (34 − 9)/8 m driven since the pose of 101.125 s.
    assert!((e.covariance[(0, 0)] - (1e-4 + 1e-4 * 25.0 / 8.0)).abs() < 1e-15);
    assert!(!out.link_connected);
    // The link returns; replayed old poses do not end link_lost, a fresh one does.
    t.set_link(true);
    t.on_server_pose(server(
        3,
        101.25,
        Pose2::new(1.25, 0.0, 0.0),
        cov,
        ServerStatus::Tracking,
    ));
    assert_eq!(status(&mut t, 35), PoseStatus::LinkLost);
    t.on_server_pose(server(
        4,
        104.375,
        Pose2::new(4.375, 0.0, 0.0),
        cov,
        ServerStatus::Tracking,
    ));
    assert_eq!(status(&mut t, 36), PoseStatus::Tracking);
    t.on_server_pose(server(
        5,
        104.5,
        Pose2::new(4.5, 0.0, 0.0),
        cov,
        ServerStatus::Lost,
    ));
    assert_eq!(status(&mut t, 37), PoseStatus::Lost);
    t.on_server_pose(server(
        6,
        104.625,
        Pose2::new(4.625, 0.0, 0.0),
        cov,
        ServerStatus::DeadReckoning,
    ));
    assert_eq!(status(&mut t, 38), PoseStatus::DeadReckoning);
}

/// Bad odometry is refused; a jump longer than `max_step_m` is a reset of the odometry.
#[test]
fn bad_odometry_and_resets() {
    let mut t = tracker();
    t.on_odometry(drive(0)).unwrap();
    let cov = diag(0.01, 0.01, 1e-4);
    t.on_server_pose(server(
        1,
        100.0,
        Pose2::default(),
        cov,
        ServerStatus::Tracking,
    ));
    assert_eq!(t.on_odometry(drive(0)), Err(OdomRefused::NotNewer));
    let nan = odom(101.0, f64::NAN, 0.0, 0.0, Matrix3::zeros());
    assert_eq!(t.on_odometry(nan), Err(OdomRefused::NonFinite));
    assert_eq!(
        t.on_odometry(drive(1)).unwrap().status,
        PoseStatus::Tracking
    );
    let reset = odom(100.25, 50.0, 0.0, 0.0, Matrix3::zeros());
    let out = t.on_odometry(reset).unwrap();
    assert_eq!(
        (out.status, out.estimate),
        (PoseStatus::Uninitialized, None)
    );
    // A server pose from before the reset finds no odometry for it.
    let old = server(2, 100.125, Pose2::default(), cov, ServerStatus::Tracking);
    assert_eq!(t.on_server_pose(old), Handover::OutOfHistory);
}
