//! Path following: the paper's A-B-C-B-A route in turn-then-drive mode, and smooth steering.

use crate::sim::robot::{Phase, RobotSim};
use crate::sim::scenario::{Robot, SteeringMode};
use crate::sim::scenarios;
use crate::sim::test_support::{drive, example};

#[test]
fn robot_drives_a_b_c_b_a_and_returns_to_a() {
    let s = example(scenarios::ABCBA);
    let mut robot = RobotSim::new(&s.robot);
    let poses = drive(&mut robot, None, 200.0);
    assert_eq!(robot.phase(), Phase::Finished);
    assert_eq!(robot.next_waypoint(), 4);
    // B, C, B, A are visited in this order, each within the goal tolerance
    let mut from = 0;
    for w in &s.robot.waypoints {
        let hit = poses[from..]
            .iter()
            .position(|p| (p.x - w[0]).hypot(p.y - w[1]) < s.robot.goal_tolerance_m)
            .expect("waypoint visited");
        from += hit;
    }
    let end = robot.pose();
    assert!(
        (end.x - 1.0).hypot(end.y - 1.0) < 0.01,
        "ends at A: {end:?}"
    );
    // the legs are straight: turn-then-drive never leaves the A-B, B-C lines by more than 1 mm
    let off = poses
        .iter()
        .map(|p| (p.y - 1.0).abs().min((p.x - 5.0).abs()))
        .fold(0.0, f64::max);
    assert!(off < 1e-3, "left the path by {off} m");
    // 16 m at 0.5 m/s plus turns and four 3 s pauses
    assert!(
        robot.time_s() > 32.0 + 12.0 && robot.time_s() < 70.0,
        "{}",
        robot.time_s()
    );
}

#[test]
fn smooth_mode_reaches_the_last_waypoint() {
    let cfg = Robot {
        waypoints: vec![[3.0, 0.0], [3.0, 3.0], [0.0, 3.0]],
        mode: SteeringMode::Smooth,
        ..Robot::default()
    };
    let mut robot = RobotSim::new(&cfg);
    drive(&mut robot, None, 100.0);
    assert_eq!(robot.phase(), Phase::Finished);
    let p = robot.pose();
    assert!(p.x.hypot(p.y - 3.0) < cfg.goal_tolerance_m, "{p:?}");
}

#[test]
fn laps_drive_the_waypoints_again_from_the_last_back_to_the_first() {
    // A square from its corner (0, 0): one lap is 4 m, and each lap ends where the next begins.
    let square = |laps| Robot {
        waypoints: vec![[1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.0, 0.0]],
        laps,
        ..Robot::default()
    };
    let mut one = RobotSim::new(&square(1));
    drive(&mut one, None, 100.0);
    let mut three = RobotSim::new(&square(3));
    let poses = drive(&mut three, None, 100.0);
    assert_eq!(three.phase(), Phase::Finished);
    let corner_visits = poses
        .windows(2)
        .filter(|w| w[0].x.hypot(w[0].y - 1.0) > 1e-6 && w[1].x.hypot(w[1].y - 1.0) <= 1e-6)
        .count();
    assert_eq!(corner_visits, 3, "the corner (0, 1) once a lap");
    // Three laps take three times one lap plus the quarter turn at the start of laps two and three.
    let turns = 2.0 * std::f64::consts::FRAC_PI_2 / square(3).turn_rate_rad_per_s;
    let extra = three.time_s() - 3.0 * one.time_s();
    assert!((extra - turns).abs() < 0.1, "{extra} s beyond three laps");
    // The estimate bounds every lap, and endless laps never end.
    assert!(RobotSim::path_time_estimate(&square(3)) > three.time_s());
    assert!(RobotSim::path_time_estimate(&square(0)).is_infinite());
    let mut endless = RobotSim::new(&square(0));
    drive(&mut endless, None, 60.0);
    assert_ne!(endless.phase(), Phase::Finished);
}
