//! The simulated IR world: FIFO, cone, jitter, misses, determinism, input checks.

use crate::trigger::ir_world::{IrLandmark, IrWorld, IrWorldConfig, JITTER_CLAMP_SIGMAS};
use crate::trigger::{Trigger, TriggerError, TriggerRequest};

const CEILING_M: f64 = 3.0;

fn one_landmark(config: IrWorldConfig, seed: u64) -> IrWorld {
    let landmark = IrLandmark {
        code: 7,
        position_m: [0.0, 0.0, CEILING_M],
    };
    IrWorld::new(vec![landmark], config, seed).unwrap()
}

fn exact() -> IrWorldConfig {
    IrWorldConfig {
        jitter_s: 0.0,
        miss_probability: 0.0,
        ..IrWorldConfig::default()
    }
}

fn request(robot_code: u16, at: f64) -> TriggerRequest {
    TriggerRequest {
        robot_code,
        exposure_s: 1e-3,
        at,
    }
}

#[test]
fn fifo_serves_the_second_robot_after_the_first() {
    let world = one_landmark(exact(), 1);
    let (mut a, mut b) = (world.trigger(), world.trigger());
    let config = IrWorldConfig::default();
    let first = a.fire_from(request(1, 10.0), [0.2, 0.0, 0.3]).unwrap();
    let second = b.fire_from(request(2, 10.0001), [-0.2, 0.1, 0.3]).unwrap();
    let (fa, fb) = (first.answers[0], second.answers[0]);
    assert!((fa.flash_start_s - (10.0 + config.ir_latency_s)).abs() < 1e-12);
    assert!((fa.flash_end_s - fa.flash_start_s - config.flash_s).abs() < 1e-12);
    assert!(
        (fb.flash_start_s - (fa.flash_end_s + config.turnaround_s)).abs() < 1e-12,
        "{fb:?}"
    );
    // Each robot's exposure lies inside its own window and outside the other's.
    assert!((first.shutter_time_s - (fa.flash_start_s + config.shutter_delay_s)).abs() < 1e-12);
    assert!((second.shutter_time_s - (fb.flash_start_s + config.shutter_delay_s)).abs() < 1e-12);
    assert!((fa.lit_overlap_s(first.shutter_time_s, 1e-3) - 1e-3).abs() < 1e-12);
    assert_eq!(fa.lit_overlap_s(second.shutter_time_s, 1e-3), 0.0);
    // A third request after both windows are over is served at once again.
    let third = a.fire_from(request(1, 10.1), [0.2, 0.0, 0.3]).unwrap();
    assert!((third.answers[0].flash_start_s - (10.1 + config.ir_latency_s)).abs() < 1e-12);
}

#[test]
fn fifo_with_jitter_never_overlaps_windows() {
    let world = one_landmark(
        IrWorldConfig {
            miss_probability: 0.0,
            ..IrWorldConfig::default()
        },
        42,
    );
    let mut robots: Vec<_> = (0..3).map(|_| world.trigger()).collect();
    let mut windows = Vec::new();
    for round in 0..50 {
        for (i, robot) in robots.iter_mut().enumerate() {
            let at = f64::from(round) / 30.0 + i as f64 * 1e-5;
            let outcome = robot
                .fire_from(request(i as u16, at), [0.0, 0.0, 0.3])
                .unwrap();
            windows.push(outcome.answers[0]);
        }
    }
    for pair in windows.windows(2) {
        assert!(pair[1].flash_start_s >= pair[0].flash_end_s, "{pair:?}");
    }
}

#[test]
fn full_queue_and_late_answers_are_not_reported() {
    let config = IrWorldConfig {
        queue_capacity: 2,
        ..exact()
    };
    let world = one_landmark(config, 3);
    let mut robot = world.trigger();
    let outcomes: Vec<_> = (0..3)
        .map(|i| robot.fire_from(request(i, 5.0), [0.0; 3]).unwrap())
        .collect();
    assert!(outcomes[0].lit && outcomes[1].lit);
    assert!(!outcomes[2].lit, "third robot finds the queue full");
    assert!(
        (outcomes[2].shutter_time_s - (5.0 + IrWorldConfig::default().answer_timeout_s)).abs()
            < 1e-12
    );
    assert_eq!(world.stats().queue_full, 1);

    let slow = IrWorldConfig {
        answer_timeout_s: 1e-3,
        ..exact()
    };
    let world = one_landmark(slow, 3);
    let mut robot = world.trigger();
    assert!(robot.fire_from(request(1, 0.0), [0.0; 3]).unwrap().lit);
    assert!(
        !robot.fire_from(request(2, 0.0), [0.0; 3]).unwrap().lit,
        "window starts after 2.5 ms > 1 ms"
    );
    assert_eq!(world.stats().late, 1);
}

#[test]
fn cone_covers_inside_and_excludes_outside() {
    let config = IrWorldConfig {
        max_range_m: 4.0,
        ..exact()
    };
    let world = one_landmark(config, 0);
    let below = [0.0, 0.0, 0.0];
    // Floor radius of a 40° cone from 3 m: 3·tan 40° = 2.517 m.
    let inside_edge = [2.45, 0.0, 0.0];
    let outside_edge = [0.0, 2.6, 0.0];
    let above = [0.0, 0.0, 3.5];
    assert_eq!(world.landmarks_in_range(below), vec![7]);
    assert_eq!(world.landmarks_in_range(inside_edge), vec![7]);
    assert!(world.landmarks_in_range(outside_edge).is_empty());
    assert!(world.landmarks_in_range(above).is_empty());
    let far = one_landmark(
        IrWorldConfig {
            max_range_m: 2.5,
            ..exact()
        },
        0,
    );
    assert!(
        far.landmarks_in_range(below).is_empty(),
        "3 m below, range 2.5 m"
    );
    assert_eq!(far.landmarks_in_range([0.0, 0.0, 0.6]), vec![7]);
    let mut robot = world.trigger();
    assert!(robot.fire_from(request(1, 0.0), inside_edge).unwrap().lit);
    let dark = robot.fire_from(request(1, 1.0), outside_edge).unwrap();
    assert!(!dark.lit && dark.answers.is_empty());
}

#[test]
fn jitter_stays_within_bounds_and_has_the_configured_spread() {
    let config = IrWorldConfig {
        miss_probability: 0.0,
        ..IrWorldConfig::default()
    };
    let world = one_landmark(config.clone(), 2024);
    let mut robot = world.trigger();
    let bound = JITTER_CLAMP_SIGMAS * config.jitter_s + 1e-12;
    let (mut sum, mut sum_sq, n) = (0.0, 0.0, 4000);
    for i in 0..n {
        let at = f64::from(i) * 0.01;
        let outcome = robot.fire_from(request(1, at), [0.0; 3]).unwrap();
        let latency = outcome.answers[0].flash_start_s - at - config.ir_latency_s;
        let delay =
            outcome.shutter_time_s - outcome.answers[0].flash_start_s - config.shutter_delay_s;
        assert!(
            latency.abs() <= bound && delay.abs() <= bound,
            "{latency} {delay}"
        );
        // Even at the bounds the 1 ms exposure stays inside the 2 ms flash.
        assert!(
            (outcome.answers[0].lit_overlap_s(outcome.shutter_time_s, 1e-3) - 1e-3).abs() < 1e-9
        );
        sum += latency;
        sum_sq += latency * latency;
    }
    let mean = sum / f64::from(n);
    let sigma = (sum_sq / f64::from(n) - mean * mean).sqrt();
    assert!(mean.abs() < 5e-6, "mean {mean}");
    assert!(
        (sigma - config.jitter_s).abs() < 0.1 * config.jitter_s,
        "sigma {sigma}"
    );
}

#[test]
fn missed_answers_follow_the_configured_rate() {
    let config = IrWorldConfig {
        miss_probability: 0.05,
        ..IrWorldConfig::default()
    };
    let world = one_landmark(config, 7);
    let mut robot = world.trigger();
    let n = 10_000;
    let lit = (0..n)
        .filter(|&i| {
            robot
                .fire_from(request(1, f64::from(i) * 0.01), [0.0; 3])
                .unwrap()
                .lit
        })
        .count();
    let missed = n as usize - lit;
    // Binomial(10 000, 0.05): mean 500, σ ≈ 21.8; ±5σ.
    assert!((391..=609).contains(&missed), "missed {missed}");
    assert_eq!(world.stats().missed as usize, missed);
}

#[test]
fn same_seed_same_run_and_other_seed_differs() {
    let run = |seed| {
        let world = one_landmark(IrWorldConfig::default(), seed);
        let mut robot = world.trigger();
        (0..200)
            .map(|i| {
                robot
                    .fire_from(request(1, f64::from(i) * 0.01), [0.1; 3])
                    .unwrap()
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(run(11), run(11));
    assert_ne!(run(11), run(12));
}

#[tokio::test]
async fn trait_fire_uses_the_set_position_and_checks_input() {
    let world = one_landmark(exact(), 5);
    let mut robot = world.trigger();
    robot.set_position([5.0, 5.0, 0.0]);
    assert!(!robot.fire(request(1, 0.0)).await.unwrap().lit);
    robot.set_position([0.0, 0.0, 0.0]);
    assert!(robot.fire(request(1, 1.0)).await.unwrap().lit);
    let bad = TriggerRequest {
        exposure_s: 0.5,
        ..request(1, 2.0)
    };
    assert!(matches!(
        robot.fire(bad).await,
        Err(TriggerError::InvalidRequest {
            field: "exposure_s",
            ..
        })
    ));
    let nan = TriggerRequest {
        at: f64::NAN,
        ..request(1, 2.0)
    };
    assert!(matches!(
        robot.fire(nan).await,
        Err(TriggerError::InvalidRequest { field: "at", .. })
    ));
    let err = robot
        .fire_from(request(1, 3.0), [f64::INFINITY, 0.0, 0.0])
        .unwrap_err();
    assert!(err.to_string().contains("position_m"), "{err}");
}

#[test]
fn world_rejects_bad_configuration_naming_the_field() {
    let lm = |code| IrLandmark {
        code,
        position_m: [0.0, 0.0, 3.0],
    };
    let err = IrWorld::new(vec![lm(1), lm(1)], IrWorldConfig::default(), 0).unwrap_err();
    assert!(err.to_string().contains("appears twice"), "{err}");
    let bad = IrWorldConfig {
        miss_probability: 1.5,
        ..IrWorldConfig::default()
    };
    assert!(matches!(
        IrWorld::new(vec![], bad, 0),
        Err(TriggerError::InvalidRequest {
            field: "miss_probability",
            ..
        })
    ));
    let bad = IrWorldConfig {
        flash_s: -1.0,
        ..IrWorldConfig::default()
    };
    assert!(matches!(
        IrWorld::new(vec![], bad, 0),
        Err(TriggerError::InvalidRequest {
            field: "flash_s",
            ..
        })
    ));
    let bad = IrWorldConfig {
        cone_half_angle_rad: 2.0,
        ..IrWorldConfig::default()
    };
    assert!(matches!(
        IrWorld::new(vec![], bad, 0),
        Err(TriggerError::InvalidRequest {
            field: "cone_half_angle_rad",
            ..
        })
    ));
}
