//! The tilt learned through a real camera mount: a pinhole camera described by its (imperfect)
//! calibration and mount, the bearings made the way the edge makes them (pixel → believed camera
//! ray → believed mount → base frame).

use asterism_model::CameraMount;
use nalgebra::{Vector2, Vector3};

use super::tests::{CAMERA, drive, fix, frame, learn_while_driving as learn_with};
use super::*;

/// A pinhole calibration error: focal length believed `focal` too long (fraction), principal
/// point believed `principal` px off (at f = 400 px), mount believed `tilt` (roll, pitch) rad off.
#[derive(Clone, Copy)]
struct Error {
    focal: f64,
    principal: [f64; 2],
    tilt: [f64; 2],
}

const F_PX: f64 = 400.0;
const K: [f64; 2] = [-0.05, 0.01];
const BOUNDS: bool = true;

fn mount(yaw: f64, pitch: f64, tilt: [f64; 2]) -> CameraMount {
    CameraMount {
        roll_rad: tilt[0],
        pitch_rad: pitch + tilt[1],
        yaw_rad: yaw,
        ..CameraMount::at(CAMERA)
    }
}

/// The base-frame bearing the edge reports for the true base-frame direction `v`.
fn reported(v: &Vector3<f64>, yaw: f64, pitch: f64, e: &Error) -> Option<Vector3<f64>> {
    let truth = mount(yaw, pitch, [0.0, 0.0]).camera_to_base();
    let c = truth.inverse() * v;
    if c.z < 0.2 {
        return None;
    }
    let (xn, yn) = (c.x / c.z, c.y / c.z);
    let g = |r2: f64| 1.0 + K[0] * r2 + K[1] * r2 * r2;
    let s = g(xn * xn + yn * yn);
    let (u, w) = (xn * s * F_PX, yn * s * F_PX);
    if BOUNDS && (u.abs() > 320.0 || w.abs() > 240.0) {
        return None;
    }
    let fb = F_PX * (1.0 + e.focal);
    let (xd, yd) = ((u - e.principal[0]) / fb, (w - e.principal[1]) / fb);
    let (mut x, mut y) = (xd, yd);
    for _ in 0..50 {
        let s = g(x * x + y * y);
        (x, y) = (xd / s, yd / s);
    }
    let ray = Vector3::new(x, y, 1.0);
    Some(mount(yaw, pitch, e.tilt).bearing(&ray))
}

fn seen(pose: &Vector3<f64>, yaw: f64, pitch: f64, e: &Error) -> Vec<(Vector3<f64>, Vector3<f64>)> {
    frame(pose, &Vector2::zeros())
        .into_iter()
        .filter_map(|(m, v)| reported(&v, yaw, pitch, e).map(|b| (m, b)))
        .collect()
}

/// The mean fix error (m) over the drive without and with the correction `tilt`.
fn drive_fix(
    seen: impl Fn(&Vector3<f64>) -> Vec<(Vector3<f64>, Vector3<f64>)>,
    tilt: &Vector2<f64>,
) -> (f64, f64) {
    let poses = drive();
    let mean = |t: &Vector2<f64>| {
        let sum: f64 = poses
            .iter()
            .map(|p| (fix(&seen(p), t) - p).xy().norm())
            .sum();
        sum / poses.len() as f64
    };
    (mean(&Vector2::zeros()), mean(tilt))
}

/// What the robot learns while driving with the camera turned a quarter turn and pitched 2°
/// (as the `turned` mount of the calibration benchmark), and the fix error over the drive (m)
/// without and with that correction.
fn learn_turned(e: &Error) -> (TiltEstimate, f64, f64) {
    let (yaw, pitch) = (std::f64::consts::FRAC_PI_2, 0.035);
    let est = learn_with(|p| seen(p, yaw, pitch, e), &TiltParams::default());
    let (before, after) = drive_fix(|p| seen(p, yaw, pitch, e), &est.tilt_rad);
    (est, before, after)
}

const NONE: Error = Error {
    focal: 0.0,
    principal: [0.0, 0.0],
    tilt: [0.0, 0.0],
};

/// A mount tilt alone: the roll and pitch errors are about the turned mount's axes, so in the
/// base frame the correction is −(the error) turned by the yaw: the rotation from the believed
/// mount to the true one.
#[test]
fn a_turned_mounts_tilt_is_learned_in_the_base_frame_and_removes_the_fix_error() {
    let e = Error {
        tilt: [0.001, -0.001],
        ..NONE
    };
    let (est, before, after) = learn_turned(&e);
    let truth = mount(std::f64::consts::FRAC_PI_2, 0.035, [0.0, 0.0]).camera_to_base();
    let believed = mount(std::f64::consts::FRAC_PI_2, 0.035, e.tilt).camera_to_base();
    let want = (truth * believed.inverse()).scaled_axis().xy();
    // Rz(90°): roll about base y, pitch about base −x.
    assert!(
        (want - Vector2::new(-0.001, -0.001)).norm() < 1e-5,
        "{want:?}"
    );
    assert!(
        (est.tilt_rad - want).norm() < 2e-5,
        "learned {:?}, want {want:?}",
        est.tilt_rad
    );
    assert!(before > 3e-3 && after < 1e-5, "{before} → {after} m");
}

/// A focal-length error alone, under the turned mount: the LEDs a 640 × 480 pinhole sees are
/// centred on its optical axis, 2° off the vertical, where part of a tilt's 1/cos² growth is a
/// scale. Without the frame's scale among what each frame eliminates, a 0.2 % focal error taught
/// a tilt of 1.5 mrad and the corrected fixes were 4.4 times worse; now what it learns stays
/// within a tenth of a mrad and the fixes are no worse.
#[test]
fn a_focal_length_error_under_a_turned_pinhole_teaches_no_tilt() {
    let (est, before, after) = learn_turned(&Error {
        focal: 0.002,
        ..NONE
    });
    assert!(est.tilt_rad.norm() < 1e-4, "learned {:?}", est.tilt_rad);
    assert!(after <= 1.02 * before, "{before} → {after} m");
}

/// Every error of the benchmark's `x1` case together: the correction takes the tilt's part out
/// (the principal point's is mostly a shift, which no tilt removes).
#[test]
fn with_every_calibration_error_the_correction_halves_the_fix_error() {
    let (est, before, after) = learn_turned(&Error {
        focal: 0.002,
        principal: [0.5, -0.4],
        tilt: [0.001, -0.001],
    });
    assert!(
        (est.tilt_rad - Vector2::new(-0.001, -0.001)).norm() < 3e-4,
        "learned {:?}",
        est.tilt_rad
    );
    assert!(after < 0.5 * before, "{before} → {after} m");
}
