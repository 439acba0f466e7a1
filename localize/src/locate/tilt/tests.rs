use nalgebra::{Matrix2, Rotation3, Vector2, Vector3};

use super::*;
use crate::locate::solver::{Correspondence, SolverParams, rigid_fit};

/// Three-LED landmarks on a 1.2 m grid at 2.8 m, as in the static lab.
fn leds() -> Vec<Vector3<f64>> {
    let mut out = Vec::new();
    for i in 0..5 {
        for j in 0..5 {
            let (x, y) = (0.6 + 1.2 * f64::from(i), 0.6 + 1.2 * f64::from(j));
            out.push(Vector3::new(x, y, 2.8));
            out.push(Vector3::new(x + 0.2, y, 2.8));
            out.push(Vector3::new(x, y + 0.12, 2.8));
        }
    }
    out
}

pub(super) const CAMERA: Vector3<f64> = Vector3::new(0.1, 0.0, 0.9);

/// What a camera tilted by `tilt` (about base x, then y) sees from `pose`: the LEDs within 50° of
/// its vertical, as (mapped position, measured bearing).
pub(super) fn frame(pose: &Vector3<f64>, tilt: &Vector2<f64>) -> Vec<(Vector3<f64>, Vector3<f64>)> {
    let turn = Rotation3::from_euler_angles(0.0, 0.0, pose.z);
    let tilted = Rotation3::from_euler_angles(tilt.x, tilt.y, 0.0);
    leds()
        .into_iter()
        .filter_map(|m| {
            let v = turn.inverse() * (m - Vector3::new(pose.x, pose.y, 0.0)) - CAMERA;
            let u = v.normalize();
            (u.z > 50f64.to_radians().cos()).then(|| (m, tilted.inverse() * u))
        })
        .collect()
}

/// The fix the localizer would make from the bearings corrected by `applied`.
pub(super) fn fix(seen: &[(Vector3<f64>, Vector3<f64>)], applied: &Vector2<f64>) -> Vector3<f64> {
    let points: Vec<Correspondence> = seen
        .iter()
        .map(|(m, u)| {
            let u = corrected(u, applied);
            let d = m.z - CAMERA.z;
            Correspondence {
                map_xy: m.xy(),
                base_xy: CAMERA.xy() + u.xy() * (d / u.z),
                cov: Matrix2::identity() * 1e-6,
            }
        })
        .collect();
    rigid_fit(&points, &SolverParams::default()).unwrap().pose
}

fn samples(seen: &[(Vector3<f64>, Vector3<f64>)], applied: &Vector2<f64>) -> Vec<TiltSample> {
    seen.iter()
        .map(|(m, u)| TiltSample {
            map: *m,
            bearing: corrected(u, applied),
            sigma_rad: 1e-3,
        })
        .collect()
}

/// Poses along three rows of the lab, heading along the row and back.
pub(super) fn drive() -> Vec<Vector3<f64>> {
    let mut out = Vec::new();
    for (row, y) in [0.9, 3.0, 5.1].into_iter().enumerate() {
        for k in 0..50 {
            let x = 0.5 + 0.1 * f64::from(k);
            let theta = if row % 2 == 0 {
                0.0
            } else {
                std::f64::consts::PI
            };
            out.push(Vector3::new(x, y, theta + 0.3 * (f64::from(k) * 0.7).sin()));
        }
    }
    out
}

/// The estimate after driving [`drive`] twice, each frame's LEDs as `seen` gives them for the
/// pose, the bearings corrected online by the estimate so far.
pub(super) fn learn_while_driving(
    seen: impl Fn(&Vector3<f64>) -> Vec<(Vector3<f64>, Vector3<f64>)>,
    params: &TiltParams,
) -> TiltEstimate {
    let mut cal = TiltCalibration::default();
    let mut applied = Vector2::zeros();
    for pose in drive().iter().chain(drive().iter()) {
        let seen = seen(pose);
        let fixed = fix(&seen, &applied);
        cal.add_frame(&fixed, &CAMERA, &samples(&seen, &applied), &applied, params);
        applied = cal.estimate(params).tilt_rad;
    }
    cal.estimate(params)
}

#[test]
fn a_correction_turns_the_bearing_about_x_then_y() {
    let up = Vector3::z();
    let r = corrected(&up, &Vector2::new(0.1, 0.0));
    assert!((r - Vector3::new(0.0, -(0.1f64).sin(), (0.1f64).cos())).norm() < 1e-15);
    let p = corrected(&up, &Vector2::new(0.0, 0.2));
    assert!((p - Vector3::new((0.2f64).sin(), 0.0, (0.2f64).cos())).norm() < 1e-15);
}

#[test]
fn without_frames_the_estimate_is_the_prior() {
    let params = TiltParams::default();
    let e = TiltCalibration::default().estimate(&params);
    assert_eq!(e.tilt_rad, Vector2::zeros());
    assert!((e.cov - Matrix2::identity() * 1e-4).norm() < 1e-18);
    assert_eq!(e.frames, 0);
}

#[test]
fn a_driving_robot_learns_its_cameras_tilt_online() {
    let truth = Vector2::new(1.0e-3, -2.0e-3);
    let params = TiltParams::default();
    let e = learn_while_driving(|pose| frame(pose, &truth), &params);
    assert!(
        (e.tilt_rad - truth).norm() < 2e-5,
        "learned {:?} for {truth:?}",
        e.tilt_rad
    );
    assert!(
        e.cov[(0, 0)].sqrt() < 1e-4 && e.cov[(1, 1)].sqrt() < 1e-4,
        "{:?}",
        e.cov
    );
    // With the tilt corrected the fixes are where the robot is.
    let pose = Vector3::new(2.5, 2.2, 0.4);
    let error = (fix(&frame(&pose, &truth), &e.tilt_rad) - pose).xy().norm();
    let uncorrected = (fix(&frame(&pose, &truth), &Vector2::zeros()) - pose)
        .xy()
        .norm();
    assert!(
        error < 1e-4 && uncorrected > 3e-3,
        "{error} vs {uncorrected}"
    );
}

#[test]
fn a_standing_robot_counts_once_and_rocking_caps_a_frames_worth() {
    let truth = Vector2::new(1.0e-3, -2.0e-3);
    let pose = Vector3::new(3.1, 2.9, 0.2);
    let seen = frame(&pose, &truth);
    let zero = Vector2::zeros();
    let s = samples(&seen, &zero);
    let rocking = TiltParams {
        rocking_sigma_rad: 1.7e-3,
        rocking_frames: 15.0,
        ..TiltParams::default()
    };
    let mut cal = TiltCalibration::default();
    assert!(cal.add_frame(&fix(&seen, &zero), &CAMERA, &s, &zero, &rocking));
    for _ in 0..100 {
        assert!(!cal.add_frame(&fix(&seen, &zero), &CAMERA, &s, &zero, &rocking));
    }
    let e = cal.estimate(&rocking);
    assert_eq!(e.frames, 1);
    // One frame is worth no more than one rocking tilt shared by 15 frames (σ 1.7 mrad · √15),
    // on top of the prior's 10 mrad.
    let least = 1.0 / (1.0 / (1.7e-3f64.powi(2) * 15.0) + 1.0 / 1e-4);
    for i in 0..2 {
        assert!(e.cov[(i, i)] >= 0.999 * least, "{:?} vs {least}", e.cov);
        assert!(
            e.cov[(i, i)] <= 1.05 * least,
            "the frame informs: {:?}",
            e.cov
        );
    }
}

#[test]
fn two_leds_are_needed_and_leds_below_the_camera_are_left_out() {
    let pose = Vector3::new(3.0, 3.0, 0.0);
    let one = [TiltSample {
        map: Vector3::new(3.0, 3.0, 2.8),
        bearing: Vector3::z(),
        sigma_rad: 1e-3,
    }];
    assert!(frame_information(&pose, &CAMERA, &one, 0.002).is_none());
    let low = [
        one[0],
        TiltSample {
            map: Vector3::new(3.2, 3.0, 0.5),
            ..one[0]
        },
    ];
    assert!(frame_information(&pose, &CAMERA, &low, 0.002).is_none());
}

#[test]
fn the_state_round_trips_and_a_damaged_one_is_refused() {
    let truth = Vector2::new(1.0e-3, -2.0e-3);
    let params = TiltParams::default();
    let mut cal = TiltCalibration::default();
    for pose in drive().iter().take(40) {
        let seen = frame(pose, &truth);
        let zero = Vector2::zeros();
        cal.add_frame(
            &fix(&seen, &zero),
            &CAMERA,
            &samples(&seen, &zero),
            &zero,
            &params,
        );
    }
    let back = TiltCalibration::from_state(&cal.state()).expect("a sound state");
    assert_eq!(back, cal);
    let mut bad = cal.state();
    bad.info = [1.0, 2.0, 1.0];
    assert!(
        TiltCalibration::from_state(&bad).is_none(),
        "not positive semi-definite"
    );
    bad.info = [f64::NAN, 0.0, 1.0];
    assert!(TiltCalibration::from_state(&bad).is_none(), "not finite");
}

/// What a camera pitched by `pitch` about base y sees from `pose` when its focal length is
/// believed `focal` too long (a fraction) and it is tilted by `tilt`: each bearing's angle from
/// the optical axis is scaled by 1/(1 + focal) (a pinhole: tan α shrinks), LEDs within 60° of
/// the optical axis.
fn frame_with_focal(
    pose: &Vector3<f64>,
    tilt: &Vector2<f64>,
    pitch: f64,
    focal: f64,
) -> Vec<(Vector3<f64>, Vector3<f64>)> {
    let axis = Rotation3::from_euler_angles(0.0, pitch, 0.0) * Vector3::z();
    frame(pose, tilt)
        .into_iter()
        .filter_map(|(m, u)| {
            let alpha = u.dot(&axis).clamp(-1.0, 1.0).acos();
            if alpha > 60f64.to_radians() {
                return None;
            }
            let side = u - axis * u.dot(&axis);
            if side.norm() < 1e-12 {
                return Some((m, u));
            }
            let believed = (alpha.tan() / (1.0 + focal)).atan();
            let v = axis * believed.cos() + side.normalize() * believed.sin();
            Some((m, v))
        })
        .collect()
}

/// A focal-length error alone — no tilt at all — grows the bearings' error off the axis, and
/// where the LEDs are centred off the camera's vertical part of that is what a tilt's shift does
/// too. Each frame's scale about the camera is eliminated with its pose, so the estimate is not
/// sure of a tilt that is not there (within 2.5 of its own σ; before the scale was eliminated it
/// was sure of one beyond that in every one of these cases).
#[test]
fn a_focal_length_error_alone_teaches_no_tilt() {
    let params = TiltParams::default();
    for (pitch, focal) in [(0.0, 0.004), (0.035, 0.004), (0.035, -0.004)] {
        let e = learn_while_driving(
            |pose| frame_with_focal(pose, &Vector2::zeros(), pitch, focal),
            &params,
        );
        let sigma = e.cov.diagonal().map(f64::sqrt).max();
        let learned = e.tilt_rad.norm();
        assert!(
            learned < 2.5 * sigma,
            "pitch {pitch}, focal {focal}: learned {learned} rad, σ {sigma} rad"
        );
    }
}
