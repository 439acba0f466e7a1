//! The wheel odometry error model: exact without errors, a wheel-radius mismatch as computed by
//! hand, the covariance against the spread of slip noise, and the systematic allowance.

use crate::sim::odometry::WheelOdometry;
use crate::sim::robot::RobotSim;
use crate::sim::scenario::{Odometry, OdometryAllowance, Robot};
use crate::sim::scenarios;
use crate::sim::test_support::{drive, example};
use crate::sim::world::{SimOptions, Simulation};
use asterism_model::Pose2;
use nalgebra::Matrix3;

fn perfect() -> Odometry {
    Odometry {
        ticks_per_rev: 0,
        slip_sigma_m_per_sqrt_m: 0.0,
        ..Odometry::default()
    }
}

#[test]
fn odometry_without_errors_equals_truth() {
    let mut s = example(scenarios::ABCBA);
    s.odometry = perfect();
    let start = Pose2::new(s.robot.start[0], s.robot.start[1], s.robot.start[2]);
    let mut sim = Simulation::from_scenario(
        &s,
        SimOptions {
            render: false,
            ..SimOptions::default()
        },
    )
    .expect("valid camera");
    let mut frames = 0;
    while let Some(f) = sim.step().expect("step") {
        let truth = f.truth.relative_to(&start);
        let o = f.odometry.pose;
        let err = (o.x - truth.x).hypot(o.y - truth.y) + (o.theta - truth.theta).abs();
        assert!(
            err < 1e-9,
            "frame {}: odometry {o:?} truth {truth:?}",
            f.index
        );
        frames += 1;
    }
    assert!(frames > 1000, "{frames} frames");
}

#[test]
fn right_wheel_radius_mismatch_drifts_as_hand_computed() {
    // Right wheel 1 % larger than nominal, straight 4 m drive: the right encoder sees s_R = d/(1+e),
    // the left s_L = d, so the odometry turns clockwise along an arc of constant curvature:
    // θ = (s_R − s_L)/b = −e·d/((1+e)·b), mean length s = d·(1 + 1/(1+e))/2, κ = θ/s,
    // x = sin θ/κ, y = (1 − cos θ)/κ (negative: drifts right).
    let (e, d, b) = (0.01, 4.0, 0.5);
    let cfg = Robot {
        waypoints: vec![[d, 0.0]],
        track_m: b,
        goal_tolerance_m: 1e-4,
        ..Robot::default()
    };
    let errors = Odometry {
        right_radius_error: e,
        ..perfect()
    };
    let mut robot = RobotSim::new(&cfg);
    let mut odo = WheelOdometry::new(&cfg, &errors, 1);
    drive(&mut robot, Some(&mut odo), 60.0);
    assert!((robot.pose().x - d).abs() < 1e-9);
    let theta = -e * d / ((1.0 + e) * b);
    let s = d * (1.0 + 1.0 / (1.0 + e)) / 2.0;
    let kappa = theta / s;
    let (x, y) = (theta.sin() / kappa, (1.0 - theta.cos()) / kappa);
    let got = odo.reading().pose;
    assert!(
        (got.theta - theta).abs() < 1e-9,
        "θ {} vs {theta}",
        got.theta
    );
    assert!(
        (got.x - x).abs() < 1e-9 && (got.y - y).abs() < 1e-9,
        "{got:?} vs ({x}, {y})"
    );
    assert!(y < -0.15 && y > -0.17, "about −16 cm: {y}");
}

#[test]
fn odometry_covariance_matches_the_spread_of_slip_noise() {
    // 2 m straight, a 90° turn, 1 m straight; 300 seeds. Allowance off: the covariance is the slip's.
    let cfg = Robot {
        waypoints: vec![[2.0, 0.0], [2.0, 1.0]],
        step_s: 0.005,
        ..Robot::default()
    };
    let errors = Odometry {
        slip_sigma_m_per_sqrt_m: 0.01,
        allowance: OdometryAllowance {
            radius_sigma: 0.0,
            track_sigma: 0.0,
            yaw_bias_sigma_rad_per_m: 0.0,
        },
        ..perfect()
    };
    let n = 300;
    let mut finals = Vec::new();
    let mut predicted = Matrix3::zeros();
    for seed in 0..n {
        let mut robot = RobotSim::new(&cfg);
        let mut odo = WheelOdometry::new(&cfg, &errors, seed);
        drive(&mut robot, Some(&mut odo), 60.0);
        let r = odo.reading();
        finals.push(nalgebra::Vector3::new(
            r.pose.x - 2.0,
            r.pose.y - 1.0,
            r.pose.theta - std::f64::consts::FRAC_PI_2,
        ));
        predicted += r.covariance / n as f64;
    }
    let mean = finals.iter().sum::<nalgebra::Vector3<f64>>() / n as f64;
    let sample = finals
        .iter()
        .map(|v| (v - mean) * (v - mean).transpose())
        .sum::<Matrix3<f64>>()
        / (n - 1) as f64;
    for i in 0..3 {
        let ratio = sample[(i, i)] / predicted[(i, i)];
        // 300 samples: the variance's relative standard error is √(2/299) ≈ 8 %
        assert!(
            ratio > 0.75 && ratio < 1.3,
            "axis {i}: sample {} vs predicted {}",
            sample[(i, i)],
            predicted[(i, i)]
        );
    }
}

#[test]
fn systematic_allowance_grows_linearly_with_distance() {
    let errors = Odometry {
        allowance: OdometryAllowance {
            radius_sigma: 0.002,
            track_sigma: 0.0,
            yaw_bias_sigma_rad_per_m: 0.0,
        },
        ..perfect()
    };
    let sd_theta = |d: f64| {
        let cfg = Robot {
            waypoints: vec![[d, 0.0]],
            ..Robot::default()
        };
        let mut robot = RobotSim::new(&cfg);
        let mut odo = WheelOdometry::new(&cfg, &errors, 1);
        drive(&mut robot, Some(&mut odo), 100.0);
        odo.reading().covariance[(2, 2)].sqrt()
    };
    // θ error from a radius error e on one wheel is e·d/b: σθ = √2·σ_r·d/b for two independent wheels
    let (a, b) = (sd_theta(2.0), sd_theta(8.0));
    let expect = 2f64.sqrt() * 0.002 * 8.0 / Robot::default().track_m;
    assert!((b / a - 4.0).abs() < 1e-6, "{a} {b}");
    assert!((b - expect).abs() < 1e-9 + 1e-6 * expect, "{b} vs {expect}");
}
