//! The message conversions, exact: time, yaw ↔ quaternion, the covariance layout, the pose, TF
//! and diagnostics of a robot-side pose, odometry and `/initialpose` in.

use std::f64::consts::{FRAC_1_SQRT_2, FRAC_PI_2, PI};

use asterism_model::Pose2;
use nalgebra::Matrix3;

use super::convert::*;
use super::msgs::*;
use crate::pose_out::{Estimate, FrameIds, PoseStatus, RobotPose, ServerStatus};

fn robot_pose(status: PoseStatus) -> RobotPose {
    RobotPose {
        stamp_s: 1_700_000_000.25,
        odom: Pose2::new(1.0, 0.0, 0.0),
        status,
        link_connected: true,
        estimate: Some(Estimate {
            pose: Pose2::new(3.0, 4.0, FRAC_PI_2),
            covariance: Matrix3::new(0.01, 0.002, 0.003, 0.002, 0.04, 0.005, 0.003, 0.005, 0.06),
            map_to_odom: Pose2::new(2.0, 4.0, FRAC_PI_2),
            server_seq: 42,
            server_stamp_s: 1_700_000_000.2,
            server_status: ServerStatus::Tracking,
            map_id: "lab".into(),
            server_age_s: 0.05,
            last_fix_age_s: Some(0.05),
            blend_remaining_s: 0.0,
        }),
    }
}

#[test]
fn times_split_into_seconds_and_nanoseconds() {
    let t = ros_time(1_700_000_000.25);
    assert_eq!((t.sec, t.nanosec), (1_700_000_000, 250_000_000));
    assert_eq!(
        ros_time(-0.5),
        Time {
            sec: -1,
            nanosec: 500_000_000
        }
    );
    assert_eq!(ros_time(0.0), Time::default());
    assert_eq!(
        ros_time(9.999_999_999_9),
        Time {
            sec: 10,
            nanosec: 0
        }
    );
    assert_eq!(ros_time(f64::NAN), Time::default());
    assert!((seconds(t) - 1_700_000_000.25).abs() < 1e-6);
}

#[test]
fn yaw_turns_into_a_quaternion_about_z_and_back() {
    let q = yaw_quaternion(FRAC_PI_2);
    assert_eq!((q.x, q.y), (0.0, 0.0));
    assert!((q.z - FRAC_1_SQRT_2).abs() < 1e-15 && (q.w - FRAC_1_SQRT_2).abs() < 1e-15);
    let q = yaw_quaternion(PI);
    assert!((q.z - 1.0).abs() < 1e-15 && q.w.abs() < 1e-15);
    for k in -12..=12 {
        let theta = f64::from(k) * PI / 12.0;
        let back = yaw(&yaw_quaternion(theta)).unwrap();
        let expected = asterism_model::wrap_angle(theta);
        assert!((back - expected).abs() < 1e-12, "{theta}: {back}");
        // The same rotation as −q, and scaled: the same yaw.
        let q = yaw_quaternion(theta);
        let neg = Quaternion {
            x: -q.x,
            y: -q.y,
            z: -q.z,
            w: -q.w,
        };
        let big = Quaternion {
            z: 3.0 * q.z,
            w: 3.0 * q.w,
            ..q
        };
        assert!(asterism_model::wrap_angle(yaw(&neg).unwrap() - expected).abs() < 1e-12);
        assert!(asterism_model::wrap_angle(yaw(&big).unwrap() - expected).abs() < 1e-12);
    }
    // A 30° roll does not move the heading.
    let (s, c) = (15f64.to_radians().sin(), 15f64.to_radians().cos());
    let roll = Quaternion {
        x: s,
        y: 0.0,
        z: 0.0,
        w: c,
    };
    assert!(yaw(&roll).unwrap().abs() < 1e-15);
    let zero = Quaternion {
        x: 0.0,
        y: 0.0,
        z: 0.0,
        w: 0.0,
    };
    assert_eq!(yaw(&zero), None);
}

#[test]
fn the_planar_covariance_sits_at_x_y_and_yaw_of_the_six_by_six() {
    let c = Matrix3::new(1.0, 2.0, 3.0, 2.0, 4.0, 5.0, 3.0, 5.0, 6.0);
    let six = covariance6(&c).0;
    let mut expected = [0.0; 36];
    for (index, value) in [
        (0, 1.0),
        (1, 2.0),
        (5, 3.0),
        (6, 2.0),
        (7, 4.0),
        (11, 5.0),
        (30, 3.0),
        (31, 5.0),
        (35, 6.0),
        (14, UNKNOWN_VARIANCE),
        (21, UNKNOWN_VARIANCE),
        (28, UNKNOWN_VARIANCE),
    ] {
        expected[index] = value;
    }
    assert_eq!(six, expected);
    assert_eq!(covariance3(&Covariance6(six)), c);
}

#[test]
fn a_robot_side_pose_becomes_its_pose_its_transform_and_its_diagnostics() {
    let frames = FrameIds::default();
    let p = robot_pose(PoseStatus::Tracking);
    let m = pose_message(&p, &frames).unwrap();
    assert_eq!(m.header.frame_id, "map");
    assert_eq!(m.header.stamp, ros_time(1_700_000_000.25));
    let pose = m.pose.pose;
    assert_eq!(
        (pose.position.x, pose.position.y, pose.position.z),
        (3.0, 4.0, 0.0)
    );
    assert!((yaw(&pose.orientation).unwrap() - FRAC_PI_2).abs() < 1e-15);
    assert_eq!(m.pose.covariance.0[7], 0.04);
    assert_eq!(m.pose.covariance.0[35], 0.06);

    let tf = tf_message(&p, &frames, 0.1).unwrap();
    let t = &tf.transforms[0];
    assert_eq!(
        (t.header.frame_id.as_str(), t.child_frame_id.as_str()),
        ("map", "odom")
    );
    assert_eq!(t.header.stamp, ros_time(1_700_000_000.35));
    assert_eq!(
        (t.transform.translation.x, t.transform.translation.y),
        (2.0, 4.0)
    );
    assert!((yaw(&t.transform.rotation).unwrap() - FRAC_PI_2).abs() < 1e-15);

    let d = diagnostics_message(&p, "robot-0");
    let s = &d.status[0];
    assert_eq!(s.level, DiagnosticStatus::OK);
    assert_eq!(
        (s.name.as_str(), s.hardware_id.as_str()),
        ("asterism: robot-0 localization", "robot-0")
    );
    let value = |key: &str| {
        s.values
            .iter()
            .find(|kv| kv.key == key)
            .map(|kv| kv.value.clone())
    };
    assert_eq!(value("status").as_deref(), Some("tracking"));
    assert_eq!(value("map_id").as_deref(), Some("lab"));
    assert_eq!(value("server_seq").as_deref(), Some("42"));
    assert_eq!(value("sigma_xy_m").as_deref(), Some("0.1581"));

    let mut lost = robot_pose(PoseStatus::LinkLost);
    assert_eq!(
        diagnostics_message(&lost, "r").status[0].level,
        DiagnosticStatus::ERROR
    );
    lost.status = PoseStatus::Uninitialized;
    lost.estimate = None;
    assert!(pose_message(&lost, &frames).is_none() && tf_message(&lost, &frames, 0.0).is_none());
    let d = diagnostics_message(&lost, "r");
    assert_eq!(
        (d.status[0].level, d.status[0].values.len()),
        (DiagnosticStatus::WARN, 2)
    );
}

#[test]
fn map_to_odom_goes_out_on_each_correction_and_is_re_dated_within_half_the_tolerance() {
    let p = robot_pose(PoseStatus::Tracking);
    let t = p.stamp_s;
    // The pose's own correction is (2, 4, π/2) on "lab".
    let sent = |stamp_s: f64, c: (f64, f64, f64), map_id: &str| TfSent {
        stamp_s,
        map_to_odom: Pose2::new(c.0, c.1, c.2),
        map_id: map_id.into(),
    };
    let same = (2.0, 4.0, FRAC_PI_2);
    assert_eq!(TfSent::of(&p), Some(sent(t, same, "lab")));
    assert!(tf_due(&p, None, 0.1), "the first goes out");
    assert!(
        !tf_due(&p, Some(&sent(t - 0.01, same, "lab")), 0.1),
        "same correction, 10 ms later: not yet"
    );
    assert!(
        !tf_due(&p, Some(&sent(t - 0.049, same, "lab")), 0.1),
        "49 ms of a 100 ms tolerance: not yet"
    );
    assert!(
        !tf_due(
            &p,
            Some(&sent(t - 0.01, (2.0 + 1e-12, 4.0, FRAC_PI_2), "lab")),
            0.1
        ),
        "the rounding of pose ∘ odom⁻¹ is the same correction"
    );
    assert!(
        tf_due(&p, Some(&sent(t - 0.05, same, "lab")), 0.1),
        "half the tolerance since the last: re-dated"
    );
    for (moved, why) in [
        ((2.001, 4.0, FRAC_PI_2), "x moved 1 mm (a new server pose)"),
        ((2.0, 3.99999, FRAC_PI_2), "y moved 10 µm (a blend's step)"),
        (
            (2.0, 4.0, FRAC_PI_2 - 1e-6),
            "θ moved 1 µrad (the blend's end)",
        ),
    ] {
        assert!(
            tf_due(&p, Some(&sent(t - 0.01, moved, "lab")), 0.1),
            "{why}"
        );
    }
    assert!(
        tf_due(&p, Some(&sent(t - 0.01, same, "hall")), 0.1),
        "another map"
    );
    assert!(
        tf_due(&p, Some(&sent(t + 1.0, same, "lab")), 0.1),
        "the odometry went back"
    );
    let mut none = p.clone();
    none.estimate = None;
    assert!(!tf_due(&none, None, 0.1), "nothing before the first pose");
    assert_eq!(TfSent::of(&none), None);
}

fn odometry(theta: f64, var: [f64; 3]) -> Odometry {
    let mut c = [0.0; 36];
    (c[0], c[7], c[35]) = (var[0], var[1], var[2]);
    Odometry {
        header: Header {
            stamp: Time {
                sec: 1_700_000_000,
                nanosec: 500_000_000,
            },
            frame_id: "odom".into(),
        },
        child_frame_id: "base_link".into(),
        pose: PoseWithCovariance {
            pose: Pose {
                position: Point {
                    x: 1.5,
                    y: -0.5,
                    z: 0.0,
                },
                orientation: yaw_quaternion(theta),
            },
            covariance: Covariance6(c),
        },
        twist: TwistWithCovariance::default(),
    }
}

#[test]
fn odometry_messages_become_samples_or_say_what_is_wrong() {
    let s = odom_sample(&odometry(-2.0, [0.001, 0.002, 0.0003])).unwrap();
    assert_eq!(s.t_s, 1_700_000_000.5);
    assert_eq!((s.pose[0], s.pose[1]), (1.5, -0.5));
    assert!((s.pose[2] + 2.0).abs() < 1e-12);
    assert_eq!(s.var, [0.001, 0.002, 0.0003]);
    assert!(
        odom_sample(&odometry(0.0, [-1.0, 0.0, 0.0]))
            .unwrap_err()
            .contains("variance")
    );
    let mut m = odometry(0.0, [0.0; 3]);
    m.pose.pose.orientation = Quaternion {
        x: 0.0,
        y: 0.0,
        z: 0.0,
        w: 0.0,
    };
    assert!(odom_sample(&m).unwrap_err().contains("orientation"));
    let mut m = odometry(0.0, [0.0; 3]);
    m.pose.pose.position.x = f64::NAN;
    assert!(odom_sample(&m).is_err());
}

#[test]
fn rviz_initial_poses_become_operator_poses_in_the_map_frame_only() {
    // RViz's "2D Pose Estimate": x, y variances 0.25, yaw 0.06853891945200942.
    let mut m = PoseWithCovarianceStamped {
        header: Header {
            stamp: Time::default(),
            frame_id: "map".into(),
        },
        pose: PoseWithCovariance {
            pose: ros_pose(Pose2::new(2.5, 1.0, -FRAC_PI_2)),
            covariance: Covariance6::default(),
        },
    };
    (
        m.pose.covariance.0[0],
        m.pose.covariance.0[7],
        m.pose.covariance.0[35],
    ) = (0.25, 0.25, 0.068_538_919_452_009_42);
    let p = operator_pose(&m, "map").unwrap();
    assert_eq!((p.x, p.y), (2.5, 1.0));
    assert!((p.theta + FRAC_PI_2).abs() < 1e-15);
    assert_eq!(
        p.covariance,
        Some([
            0.25,
            0.0,
            0.0,
            0.0,
            0.25,
            0.0,
            0.0,
            0.0,
            0.068_538_919_452_009_42
        ])
    );
    let json = serde_json::to_value(&p).unwrap();
    assert_eq!(json["covariance"][8], 0.068_538_919_452_009_42);

    m.pose.covariance = Covariance6::default();
    m.header.frame_id = "/map".into();
    let p = operator_pose(&m, "map").unwrap();
    assert_eq!(p.covariance, None, "all zero: the server's defaults");
    assert!(
        serde_json::to_value(&p)
            .unwrap()
            .get("covariance")
            .is_none()
    );
    m.header.frame_id = "odom".into();
    assert!(
        operator_pose(&m, "map")
            .unwrap_err()
            .contains("pose_out.map_frame")
    );
}

#[test]
fn an_imus_orientation_gives_its_roll_and_pitch() {
    // R = Rz(1.0) Ry(0.1) Rx(0.05), scaled by 2 (any norm is a rotation).
    let q = nalgebra::UnitQuaternion::from_euler_angles(0.05, 0.1, 1.0);
    let mut m = Imu {
        header: Header {
            stamp: Time {
                sec: 1_700_000_000,
                nanosec: 500_000_000,
            },
            frame_id: "imu_link".into(),
        },
        orientation: Quaternion {
            x: 2.0 * q.i,
            y: 2.0 * q.j,
            z: 2.0 * q.k,
            w: 2.0 * q.w,
        },
        ..Imu::default()
    };
    let s = imu_sample(&m).unwrap();
    assert_eq!(s.t_s, 1_700_000_000.5);
    assert!(
        (s.roll_rad - 0.05).abs() < 1e-12 && (s.pitch_rad - 0.1).abs() < 1e-12,
        "{s:?}"
    );
    m.orientation_covariance[0] = -1.0;
    assert!(imu_sample(&m).unwrap_err().contains("no orientation"));
    m.orientation_covariance[0] = 0.0;
    m.orientation = Quaternion {
        x: 0.0,
        y: 0.0,
        z: 0.0,
        w: 0.0,
    };
    assert!(imu_sample(&m).unwrap_err().contains("not a rotation"));
    let tipped = nalgebra::UnitQuaternion::from_euler_angles(0.6, 0.0, 0.0);
    m.orientation = Quaternion {
        x: tipped.i,
        y: tipped.j,
        z: tipped.k,
        w: tipped.w,
    };
    assert!(imu_sample(&m).unwrap_err().contains("0.5 rad"));
}
