//! Tests of the transport-boundary checks and conversions.
use super::*;

fn obs() -> pb::Observation {
    pb::Observation {
        seq: 3,
        capture_time: Some(prost_types::Timestamp {
            seconds: 1_800_000_000,
            nanos: 5,
        }),
        wheel_odometry: Some(pb::Odometry {
            x: 1.0,
            y: 2.0,
            theta: 0.5,
            covariance: vec![1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-3],
        }),
        visual_odometry: None,
        visual_odometry_stats: None,
        words: None,
        leds: vec![pb::LedDetection {
            bearing_x: 0.0,
            bearing_y: 0.6,
            bearing_z: 0.8,
            colour: "red".into(),
            area_px: 30.0,
            sigma: 1e-3,
        }],
    }
}

const LIMITS: ObservationLimits = ObservationLimits {
    max_leds: 64,
    latest_capture_ns: i64::MAX,
    ahead_rule: AHEAD_OF_SERVER,
};

fn field(o: &pb::Observation) -> String {
    observation(o, &LIMITS).expect_err("refused").field
}

#[test]
fn a_valid_observation_converts_exactly() {
    let o = observation(&obs(), &LIMITS).unwrap();
    assert_eq!(o.seq, 3);
    assert_eq!(o.capture_ns, 1_800_000_000_000_000_005);
    assert_eq!(
        (o.odometry.x, o.odometry.y, o.odometry.theta),
        (1.0, 2.0, 0.5)
    );
    assert_eq!(o.odometry.cov[(2, 2)], 1e-3);
    assert_eq!(o.leds[0].bearing, Vector3::new(0.0, 0.6, 0.8));
    assert_eq!(o.leds[0].colour, "red");
}

#[test]
fn odometry_sources_are_chosen_and_named() {
    let mut o = obs();
    let wheels = o.wheel_odometry.clone().unwrap();
    // Wheels alone
    let w = observation(&o, &LIMITS).unwrap();
    assert_eq!((w.source, w.visual.is_none()), (OdomSource::Wheels, true));
    // Both: the wheels predict, the visual reading rides beside them
    o.visual_odometry = Some(pb::Odometry {
        x: 7.0,
        ..wheels.clone()
    });
    let b = observation(&o, &LIMITS).unwrap();
    assert_eq!((b.source, b.odometry.x), (OdomSource::Wheels, 1.0));
    assert_eq!(b.visual.unwrap().x, 7.0);
    // Visual alone predicts
    o.wheel_odometry = None;
    let v = observation(&o, &LIMITS).unwrap();
    assert_eq!((v.source, v.odometry.x), (OdomSource::Visual, 7.0));
    assert!(v.visual.is_none());
    o.visual_odometry.as_mut().unwrap().y = f64::NAN;
    assert_eq!(field(&o), "visual_odometry.y");
    o.visual_odometry.as_mut().unwrap().y = 0.0;
    o.visual_odometry.as_mut().unwrap().covariance.pop();
    assert_eq!(field(&o), "visual_odometry.covariance");
    o.visual_odometry = None;
    assert_eq!(field(&o), "wheel_odometry");
}

#[test]
fn nearly_unit_bearings_are_normalized() {
    let mut o = obs();
    o.leds[0].bearing_z = 0.8005;
    let b = observation(&o, &LIMITS).unwrap().leds[0].bearing;
    assert!((b.norm() - 1.0).abs() < 1e-15);
}

#[test]
fn each_rule_names_its_field() {
    let mut o = obs();
    o.seq = 0;
    assert_eq!(field(&o), "seq");
    let mut o = obs();
    o.capture_time.as_mut().unwrap().nanos = 1_000_000_000;
    assert_eq!(field(&o), "capture_time");
    let mut o = obs();
    o.wheel_odometry.as_mut().unwrap().theta = f64::NEG_INFINITY;
    assert_eq!(field(&o), "wheel_odometry.theta");
    let mut o = obs();
    o.wheel_odometry.as_mut().unwrap().covariance.pop();
    assert_eq!(field(&o), "wheel_odometry.covariance");
    let mut o = obs();
    o.wheel_odometry.as_mut().unwrap().covariance[0] = -1.0;
    assert_eq!(field(&o), "wheel_odometry.covariance");
    let mut o = obs();
    o.leds[0].bearing_z = -0.8;
    assert_eq!(field(&o), "leds[0].bearing_z");
    let mut o = obs();
    o.leds[0].bearing_y = 0.0;
    o.leds[0].bearing_z = 0.0;
    assert_eq!(field(&o), "leds[0].bearing");
    let mut o = obs();
    o.leds[0].area_px = f32::NAN;
    assert_eq!(field(&o), "leds[0].area_px");
    let mut o = obs();
    o.leds[0].sigma = 0.0;
    assert_eq!(field(&o), "leds[0].sigma");
    let mut o = obs();
    o.leds[0].colour.clear();
    assert_eq!(field(&o), "leds[0].colour");
    let o = obs();
    let few = ObservationLimits {
        max_leds: 0,
        ..LIMITS
    };
    assert_eq!(observation(&o, &few).unwrap_err().field, "leds");
    let early = ObservationLimits {
        latest_capture_ns: 1_700_000_000_000_000_000,
        ..LIMITS
    };
    assert_eq!(observation(&o, &early).unwrap_err().field, "capture_time");
    let mut o = obs();
    o.wheel_odometry.as_mut().unwrap().covariance =
        vec![1.0, 2.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    assert_eq!(field(&o), "wheel_odometry.covariance", "indefinite");
}

#[test]
fn declared_bearing_errors_are_checked() {
    let mut hello = pb::Hello::default();
    let (d, rate) = bearing_errors(&hello).unwrap();
    assert_eq!(
        (d, rate),
        (
            asterism_localize::filter::DeclaredErrors::default(),
            DEFAULT_FRAME_RATE_HZ
        )
    );
    hello.camera = Some(pb::CameraSummary {
        frame_rate_hz: 15.0,
        ..Default::default()
    });
    hello.bearing_errors = Some(pb::BearingErrors {
        calibration_sigma_rad: 0.001,
        rocking_sigma_rad: 0.02,
        rocking_time_constant_s: 0.5,
    });
    let (d, rate) = bearing_errors(&hello).unwrap();
    assert_eq!(
        (d.rocking_sigma_rad, d.rocking_time_constant_s, rate),
        (0.02, 0.5, 15.0)
    );
    let field = |e: pb::BearingErrors| {
        let h = pb::Hello {
            bearing_errors: Some(e),
            ..Default::default()
        };
        bearing_errors(&h).unwrap_err().field
    };
    let e = pb::BearingErrors::default();
    let bad = [
        (
            pb::BearingErrors {
                calibration_sigma_rad: -0.1,
                ..e
            },
            "bearing_errors.calibration_sigma_rad",
        ),
        (
            pb::BearingErrors {
                rocking_sigma_rad: 0.3,
                ..e
            },
            "bearing_errors.rocking_sigma_rad",
        ),
        (
            pb::BearingErrors {
                rocking_sigma_rad: f64::NAN,
                ..e
            },
            "bearing_errors.rocking_sigma_rad",
        ),
        (
            pb::BearingErrors {
                rocking_time_constant_s: 61.0,
                ..e
            },
            "bearing_errors.rocking_time_constant_s",
        ),
    ];
    for (e, name) in bad {
        assert_eq!(field(e), name);
    }
}

#[test]
fn mounting_is_checked() {
    let mut hello = pb::Hello::default();
    assert_eq!(mount(&hello).unwrap().offset_m, Vector3::zeros());
    hello.mounting = Some(pb::Mounting {
        camera_z: f64::NAN,
        ..Default::default()
    });
    assert_eq!(mount(&hello).unwrap_err().field, "mounting.camera_z");
    hello.mounting = Some(pb::Mounting {
        camera_z: -1.0,
        ..Default::default()
    });
    assert_eq!(mount(&hello).unwrap_err().field, "mounting");
    hello.mounting = Some(pb::Mounting {
        pitch: f64::INFINITY,
        ..Default::default()
    });
    assert_eq!(mount(&hello).unwrap_err().field, "mounting.pitch");
    hello.mounting = Some(pb::Mounting {
        camera_z: 0.9,
        roll: 0.02,
        ..Default::default()
    });
    let m = mount(&hello).unwrap();
    assert_eq!((m.offset_m.z, m.roll_rad, m.yaw_rad), (0.9, 0.02, 0.0));
}

/// Fuzz properties of the edge link's boundary: bytes off the wire decoded by the real tonic
/// server (prost underneath) as `EdgeMessage`s, and structured garbage observations and hellos
/// through the validation. Fixed-seed runners (ChaCha, constant seed, no failure files), 2000
/// cases each.
mod fuzz;

#[test]
fn a_hellos_motion_limits_are_checked_and_zero_keeps_the_default() {
    let hello = |max_speed_m_s: f64, max_turn_rate_rad_s: f64| pb::Hello {
        motion_limits: Some(pb::MotionLimits {
            max_speed_m_s,
            max_turn_rate_rad_s,
        }),
        ..Default::default()
    };
    let l = motion_limits(&hello(8.0, 0.0)).unwrap();
    assert_eq!((l.max_speed_m_s, l.max_turn_rate_rad_s), (Some(8.0), None));
    let none = motion_limits(&pb::Hello::default()).unwrap();
    assert_eq!(none, crate::fleet::MotionLimits::default());
    let e = motion_limits(&hello(-1.0, 0.0)).unwrap_err();
    assert_eq!(e.field, "motion_limits.max_speed_m_s");
    let e = motion_limits(&hello(1.0, f64::NAN)).unwrap_err();
    assert_eq!(e.field, "motion_limits.max_turn_rate_rad_s");
}

#[test]
fn the_ir_reach_is_checked_and_a_zero_field_leaves_it_unknown() {
    let hello = |range_m: f64, cone_half_angle_rad: f64| pb::Hello {
        ir_reach: Some(pb::IrReach {
            range_m,
            cone_half_angle_rad,
        }),
        ..Default::default()
    };
    let r = ir_reach(&hello(6.0, 1.0)).unwrap().unwrap();
    assert_eq!((r.range_m, r.cone_half_angle_rad), (6.0, 1.0));
    assert_eq!(ir_reach(&pb::Hello::default()).unwrap(), None);
    assert_eq!(ir_reach(&hello(0.0, 1.0)).unwrap(), None);
    assert_eq!(ir_reach(&hello(6.0, 0.0)).unwrap(), None);
    let e = ir_reach(&hello(101.0, 1.0)).unwrap_err();
    assert_eq!(e.field, "ir_reach.range_m");
    let e = ir_reach(&hello(6.0, 1.6)).unwrap_err();
    assert_eq!(e.field, "ir_reach.cone_half_angle_rad");
    let e = ir_reach(&hello(f64::NAN, 1.0)).unwrap_err();
    assert_eq!(e.field, "ir_reach.range_m");
}
