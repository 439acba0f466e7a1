//! Tests of the paper's three-ROI method (eqs. 5–10, 12–13), hand-checked on a 640×480 image
//! whose centre is (319.5, 239.5).

use super::*;
use crate::vision::odometry::motion::fit_rigid;
use approx::assert_abs_diff_eq;

const SIZE: (u32, u32) = (640, 480);
const CENTRE: Point2 = [319.5, 239.5];

/// Features mirror-symmetric about the vertical centre line x = 319.5: three columns in each side
/// band (left: x < 159.5, right: x ≥ 479.5) and a top-centre block (y < 143.5).
fn features() -> Vec<Point2> {
    let mut pts = vec![];
    for &x in &[40.0, 100.0, 140.0] {
        for &y in &[60.0, 140.0, 240.0, 340.0, 420.0] {
            pts.push([x, y]);
            pts.push([639.0 - x, y]);
        }
    }
    for &x in &[239.5, 319.5, 399.5] {
        for &y in &[30.0, 100.0] {
            pts.push([x, y]);
        }
    }
    pts
}

/// Rotation by `omega` about the image centre followed by a shift `l` (px).
fn moved(pts: &[Point2], omega: f64, l: Point2) -> Vec<Point2> {
    pts.iter()
        .map(|&p| {
            let q = rotate(omega, sub(p, CENTRE));
            [CENTRE[0] + q[0] + l[0], CENTRE[1] + q[1] + l[1]]
        })
        .collect()
}

#[test]
fn layout_assigns_points_to_the_documented_bands() {
    let prev = features();
    let m = three_roi_motion(&prev, &prev, SIZE, &ThreeRoiParams::default()).unwrap();
    assert_eq!(m.centre_px, CENTRE);
    let counts = m.rois.map(|r| (r.roi, r.points));
    assert_eq!(counts, [(Roi::Left, 15), (Roi::Front, 6), (Roi::Right, 15)]);
    // Left centroid: x̄ = (40 + 100 + 140)/3 = 93.33, ȳ = 240 → R = 226.17 px.
    assert_abs_diff_eq!(m.rois[0].centroid_px[0], 280.0 / 3.0, epsilon = 1e-12);
    assert_abs_diff_eq!(m.rois[0].radius_px, 319.5 - 280.0 / 3.0, epsilon = 1e-3);
}

#[test]
fn pure_rotation_about_the_centre_gives_omega_exactly() {
    let prev = features();
    let omega = 0.05;
    let next = moved(&prev, omega, [0.0, 0.0]);
    let m = three_roi_motion(&prev, &next, SIZE, &ThreeRoiParams::default()).unwrap();
    for r in &m.rois {
        assert_abs_diff_eq!(r.omega_rad, omega, epsilon = 1e-12);
        // Eq. 5 is first order: V⊥/R = sin ω for a pure rotation.
        assert_abs_diff_eq!(r.omega_eq5_rad, omega.sin(), epsilon = 1e-12);
    }
    assert_abs_diff_eq!(m.omega_rad, omega, epsilon = 1e-12);
    assert_abs_diff_eq!(m.l_px, 0.0, epsilon = 1e-9);
}

#[test]
fn pure_forward_translation_gives_l_exactly() {
    // 5 px towards the image top (robot forward): side ROIs' spurious rotations cancel, front's is 0.
    let prev = features();
    let next = moved(&prev, 0.0, [0.0, -5.0]);
    let m = three_roi_motion(&prev, &next, SIZE, &ThreeRoiParams::default()).unwrap();
    assert_abs_diff_eq!(m.omega_rad, 0.0, epsilon = 1e-12);
    assert_abs_diff_eq!(m.rois[0].omega_rad, -m.rois[2].omega_rad, epsilon = 1e-12);
    assert_abs_diff_eq!(m.translation_px[0], 0.0, epsilon = 1e-9);
    assert_abs_diff_eq!(m.translation_px[1], -5.0, epsilon = 1e-9);
    assert_abs_diff_eq!(m.l_px, 5.0, epsilon = 1e-9);
}

#[test]
fn sideways_translation_biases_omega_unlike_the_rigid_fit() {
    // The paper's method assumes straight-or-turn motion: a sideways shift leaks into ω through the
    // front ROI, while the least-squares rigid fit recovers the motion exactly.
    let prev = features();
    let next = moved(&prev, 0.02, [6.0, 0.0]);
    let m = three_roi_motion(&prev, &next, SIZE, &ThreeRoiParams::default()).unwrap();
    assert!((m.omega_rad - 0.02).abs() > 1e-3, "ω = {}", m.omega_rad);
    let fit = fit_rigid(&prev, &next, None).unwrap();
    assert_abs_diff_eq!(fit.rotation_rad, 0.02, epsilon = 1e-12);
}

#[test]
fn roi_without_enough_points_is_an_error() {
    let prev: Vec<Point2> = features().into_iter().filter(|p| p[1] > 150.0).collect();
    let err = three_roi_motion(&prev, &prev, SIZE, &ThreeRoiParams::default()).unwrap_err();
    assert_eq!(
        err,
        MotionError::EmptyRoi {
            roi: Roi::Front,
            points: 0,
            need: 3
        }
    );
}

#[test]
fn bad_inputs_are_rejected() {
    let p = ThreeRoiParams::default();
    let a = features();
    assert!(matches!(
        three_roi_motion(&a, &a[1..], SIZE, &p),
        Err(MotionError::LengthMismatch { .. })
    ));
    assert_eq!(
        three_roi_motion(&a, &a, (0, 480), &p),
        Err(MotionError::InvalidParam("image_size"))
    );
    let mut b = a.clone();
    b[3][0] = f64::NAN;
    assert_eq!(
        three_roi_motion(&a, &b, SIZE, &p),
        Err(MotionError::NonFinite { index: 3 })
    );
    let wide = ThreeRoiParams {
        side_fraction: 0.5,
        ..p
    };
    assert_eq!(
        three_roi_motion(&a, &a, SIZE, &wide),
        Err(MotionError::InvalidParam("side_fraction"))
    );
}

#[test]
fn paper_step_extrapolates_over_the_loop_time() {
    // l = 12 px over t_s = 0.04 s → v_p = 300 px/s; t_b = 0.01 s → s = 12 + 3 = 15 px.
    let s = paper_step(12.0, 0.04, 0.01).unwrap();
    assert_abs_diff_eq!(s.speed_per_s, 300.0, epsilon = 1e-9);
    assert_abs_diff_eq!(s.step, 15.0, epsilon = 1e-12);
    assert_eq!(
        paper_step(1.0, 0.0, 0.01),
        Err(MotionError::InvalidParam("t_s_s"))
    );
    assert_eq!(
        paper_step(1.0, 0.1, -1.0),
        Err(MotionError::InvalidParam("t_b_s"))
    );
}
