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
