//! The localizer on its own: a landmark fix initializes it, an unknown colour is refused, an
//! operator's pose replaces the estimate, a learned camera tilt is kept with its mount.

use std::f64::consts::FRAC_PI_2;

use asterism_localize::filter::OdomReading;
use asterism_model::Pose2;
use asterism_model::map::{Landmark, Led, MapDocument};
use nalgebra::{Matrix3, Vector3};

use super::*;
use crate::fleet::LedInput;
use crate::fleet::visual::OdomSource;

/// One two-LED landmark 2.8 m up at (1, 1) and (1.2, 1).
fn map() -> MapSnapshot {
    let led = |colour: &str, x: f64| Led {
        colour: colour.into(),
        x,
        y: 1.0,
        z: 2.8,
    };
    let doc = MapDocument {
        id: "lab".into(),
        name: "Lab".into(),
        palette: vec!["red".into(), "green".into()],
        max_led_spread_m: 0.6,
        survey_sigma_m: None,
        landmarks: vec![Landmark {
            id: "scl-1".into(),
            leds: vec![led("red", 1.0), led("green", 1.2)],
        }],
    };
    MapSnapshot::build(&doc, 1).unwrap()
}

/// A robot at (1.1, 1) heading +y with its camera at the base origin sees the red LED 0.1 m to
/// its right and the green one 0.1 m to its left (base frame: x forward, y left).
fn obs(colours: [&str; 2]) -> ObservationInput {
    let bearing = |y: f64| Vector3::new(0.0, y, 2.8).normalize();
    let led = |colour: &str, y: f64| LedInput {
        bearing: bearing(y),
        colour: colour.into(),
        area_px: 40.0,
        sigma_rad: 0.002,
    };
    ObservationInput {
        seq: 1,
        capture_ns: 1_800_000_000_000_000_000,
        odometry: OdomReading {
            x: 0.0,
            y: 0.0,
            theta: 0.0,
            cov: Matrix3::zeros(),
        },
        source: OdomSource::Wheels,
        visual: None,
        words: None,
        place: None,
        leds: vec![led(colours[0], 0.1), led(colours[1], -0.1)],
    }
}

fn localizer() -> Localizer {
    Localizer::new("r1".into(), "lab".into(), &FilterConfig::default(), None)
}

#[test]
fn a_landmark_fix_initializes_the_filter() {
    let (mut l, map) = (localizer(), map());
    assert!(!l.snapshot(0).initialized);
    let o = obs(["green", "red"]);
    l.resolve_colours(&o, &map).unwrap();
    l.apply(&o, None, &map);
    let s = l.snapshot(0);
    assert!(s.initialized);
    assert_eq!(s.landmark_ids, vec!["scl-1".to_string()]);
    assert!(
        (s.pose.x - 1.1).abs() < 0.01 && (s.pose.y - 1.0).abs() < 0.01,
        "{}",
        s.pose
    );
    assert!(
        (s.pose.theta.abs() - FRAC_PI_2).abs() < 0.02,
        "{:?}",
        s.pose
    );
}

#[test]
fn an_unknown_colour_is_refused_by_field() {
    let (mut l, map) = (localizer(), map());
    let e = l
        .resolve_colours(&obs(["green", "blue"]), &map)
        .unwrap_err();
    assert_eq!(
        (e.code, e.field.as_str()),
        (ObsCode::UnknownColour, "leds[1].colour")
    );
}

#[test]
fn an_operator_pose_replaces_the_estimate() {
    let mut l = localizer();
    l.set_pose(Pose2::new(2.0, 3.0, 0.5), Matrix3::identity() * 0.01, 42)
        .unwrap();
    let s = l.snapshot(42);
    assert_eq!(
        (s.pose, s.status),
        (Pose2::new(2.0, 3.0, 0.5), TrackingStatus::DeadReckoning)
    );
    assert_eq!(s.stamp_ns, Some(42));
    let nan = Pose2 {
        x: f64::NAN,
        y: 0.0,
        theta: 0.0,
    };
    assert!(l.set_pose(nan, Matrix3::identity(), 43).is_err());
}

/// A localizer restored from a stored pose whose learned tilt (417 frames) was learned with
/// `mount` (`None`: a state stored before the mount was kept).
fn restored_with_tilt(mount: Option<[f64; 6]>) -> Localizer {
    let stored = StoredPose {
        robot_id: "r1".into(),
        map_id: "lab".into(),
        x: 1.0,
        y: 1.0,
        theta: 0.0,
        covariance: [1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-4],
        stamp_ns: 1_000,
        status: "tracking".into(),
        last_fix_ns: None,
        link: None,
        camera_tilt: Some(tilt::TiltState {
            info: [4.0e6, 0.0, 4.0e6],
            weighted: [4.0e3, -8.0e3],
            frames: 417,
            last_pose: Some([1.0, 1.0, 0.0]),
            mount,
        }),
    };
    let learning = FilterConfig {
        self_calibration: true,
        ..FilterConfig::default()
    };
    Localizer::new("r1".into(), "lab".into(), &learning, Some(&stored))
}

fn frames_after_stream(mut l: Localizer, mount: CameraMount) -> u64 {
    l.set_stream(
        mount,
        &asterism_localize::filter::DeclaredErrors::default(),
        30.0,
        None,
    );
    l.tilt_state().map_or(0, |s| s.frames)
}

#[test]
fn a_learned_tilt_is_kept_with_its_mount_and_forgotten_after_a_remount() {
    let installed = CameraMount {
        offset_m: Vector3::new(0.1, 0.0, 0.4),
        pitch_rad: 0.01,
        ..CameraMount::default()
    };
    let remounted = CameraMount {
        pitch_rad: 0.02,
        ..installed
    };
    let stored = Some([0.1, 0.0, 0.4, 0.0, 0.01, 0.0]);
    // Restarted (or taken over by another server) with the camera as it was: the tilt stays.
    assert_eq!(
        frames_after_stream(restored_with_tilt(stored), installed),
        417
    );
    // Remounted while no server ran it: the stored mount tells, and the tilt is forgotten.
    assert_eq!(
        frames_after_stream(restored_with_tilt(stored), remounted),
        0
    );
    // A state stored without its mount takes the first stream's as its own...
    let mut l = restored_with_tilt(None);
    l.set_stream(
        installed,
        &asterism_localize::filter::DeclaredErrors::default(),
        30.0,
        None,
    );
    let state = l.tilt_state().unwrap();
    assert_eq!((state.frames, state.mount), (417, stored));
    // ...and forgets the tilt when a later stream declares another.
    assert_eq!(frames_after_stream(l, remounted), 0);
}
