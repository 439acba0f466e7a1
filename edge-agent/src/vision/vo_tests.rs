//! Tests of the visual odometry: the composition and its covariance by hand, a textureless ceiling,
//! and rendered frames of the optical-flow paper's routes against the simulator's truth.

use nalgebra::{Matrix3, Vector3};

use super::calib::CameraModel;
use super::gray::{GrayView, rgb_to_gray};
use super::vo::{VisualOdometry, VoParams, ceiling_point};
use crate::sim::camera::camera_model;
use crate::sim::scenario::Scenario;
use crate::sim::scenarios;
use crate::sim::world::{SimOptions, Simulation};
use asterism_model::{CameraMount, Pose2};

fn pinhole() -> CameraModel {
    CameraModel::pinhole(640, 480, 400.0, 400.0, 319.5, 239.5).unwrap()
}

#[test]
fn ceiling_points_by_hand() {
    // Nominal upward mount: image up is forward, image right is left (mirror of a top view).
    let m = CameraMount::default();
    let c = pinhole();
    let centre = ceiling_point(&c, &m, [319.5, 239.5], 2.5).unwrap();
    assert!(
        centre[0].abs() < 1e-12 && centre[1].abs() < 1e-12,
        "{centre:?}"
    );
    // 40 px above the centre: 40/400 · 2.5 m = 0.25 m forward.
    let fwd = ceiling_point(&c, &m, [319.5, 199.5], 2.5).unwrap();
    assert!(
        (fwd[0] - 0.25).abs() < 1e-9 && fwd[1].abs() < 1e-9,
        "{fwd:?}"
    );
    // 80 px right of the centre: 0.5 m to the left; the offset adds.
    let m = CameraMount {
        offset_m: Vector3::new(0.1, 0.0, 0.3),
        ..CameraMount::default()
    };
    let left = ceiling_point(&c, &m, [399.5, 239.5], 2.5).unwrap();
    assert!(
        (left[0] - 0.1).abs() < 1e-9 && (left[1] - 0.5).abs() < 1e-9,
        "{left:?}"
    );
}

#[test]
fn params_are_checked_by_field() {
    let bad = [
        VoParams {
            ceiling_height_m: 0.0,
            ..VoParams::default()
        },
        VoParams {
            redetect_below: 400,
            ..VoParams::default()
        },
        VoParams {
            min_inliers: 2,
            ..VoParams::default()
        },
    ];
    let fields = ["ceiling_height_m", "redetect_below", "min_inliers"];
    for (p, f) in bad.iter().zip(fields) {
        assert!(p.validate().unwrap_err().to_string().contains(f), "{f}");
    }
    VoParams::default().validate().unwrap();
}

#[test]
fn a_textureless_ceiling_degrades_with_a_wide_covariance() {
    let mut vo =
        VisualOdometry::new(pinhole(), CameraMount::default(), VoParams::default()).unwrap();
    let flat = vec![90u8; 640 * 480];
    let view = GrayView {
        data: &flat,
        width: 640,
        height: 480,
    };
    let first = vo.step(&view, 0.0).unwrap();
    assert!(!first.degraded, "the first frame only detects");
    for k in 1..=30 {
        let s = vo.step(&view, k as f64 / 30.0).unwrap();
        assert!(s.degraded && s.reason == Some("too few tracks"), "{s:?}");
    }
    // One second at up to 1.5 m/s: σ of at least 30 steps × 5 cm / √… — never confident.
    let p = vo.pose();
    assert_eq!(p.pose, Pose2::default(), "no motion was ever measured");
    assert!(p.cov[(0, 0)].sqrt() > 0.2, "{}", p.cov);
    assert!(p.cov[(2, 2)].sqrt() > 0.3, "{}", p.cov);
    // A wrong-sized frame is refused, naming the buffer.
    let err = vo
        .step(
            &GrayView {
                data: &flat[..100],
                width: 10,
                height: 10,
            },
            2.0,
        )
        .unwrap_err();
    assert!(err.to_string().contains("gray"), "{err}");
}

#[test]
fn landmark_heights_are_used_while_fresh() {
    let mut vo =
        VisualOdometry::new(pinhole(), CameraMount::default(), VoParams::default()).unwrap();
    assert_eq!(vo.ceiling_height(0.0), 2.5);
    vo.set_ceiling_height(2.62, 1.0);
    vo.set_ceiling_height(-1.0, 2.0);
    assert_eq!(vo.ceiling_height(5.0), 2.62);
    assert_eq!(vo.ceiling_height(11.5), 2.5, "stale after 10 s");
}

/// Runs the visual odometry over `frames` rendered frames of `scenario` and returns (VO increment
/// from the first frame in its frame, truth increment in the first robot frame, distance travelled,
/// degraded steps).
fn run_route(text: &str, frames: usize) -> (Vector3<f64>, Vector3<f64>, f64, usize, Matrix3<f64>) {
    let s = Scenario::parse(text, std::path::Path::new(".")).unwrap();
    let mut sim = Simulation::from_scenario(
        &s,
        SimOptions {
            render: true,
            shared_ir: None,
        },
    )
    .unwrap();
    let believed = s.camera.believed();
    let m = &believed.mount;
    let mounting = m.camera_mount();
    let params = VoParams {
        ceiling_height_m: s.ceiling.default_height_m - m.offset_m[2],
        ..VoParams::default()
    };
    let mut vo = VisualOdometry::new(camera_model(&believed).unwrap(), mounting, params).unwrap();
    let (mut gray, mut first, mut last, mut dist, mut degraded) = (Vec::new(), None, None, 0.0, 0);
    for _ in 0..frames {
        let step = sim.step().unwrap().expect("route long enough");
        let f = sim.frame();
        rgb_to_gray(&f.data, &mut gray);
        let view = GrayView {
            data: &gray,
            width: f.width as usize,
            height: f.height as usize,
        };
        degraded += usize::from(vo.step(&view, step.time_s).unwrap().degraded);
        let t = step.truth;
        if let Some((x, y, _)) = last {
            dist += f64::hypot(t.x - x, t.y - y);
        }
        first.get_or_insert((t.x, t.y, t.theta));
        last = Some((t.x, t.y, t.theta));
    }
    let (f, l) = (first.unwrap(), last.unwrap());
    let (s0, c0) = f.2.sin_cos();
    let (dx, dy) = (l.0 - f.0, l.1 - f.1);
    let truth = Vector3::new(c0 * dx + s0 * dy, -s0 * dx + c0 * dy, l.2 - f.2);
    let p = vo.pose();
    (p.pose.to_vector(), truth, dist, degraded, p.cov)
}

#[test]
fn the_laboratory_route_is_tracked_within_two_percent() {
    // 240 frames: 3.2 m straight along the laboratory route.
    let (vo, truth, dist, degraded, cov) = run_route(scenarios::VO_LAB, 240);
    let err = (vo.xy() - truth.xy()).norm();
    assert!(dist > 2.5, "{dist}");
    assert!(
        err < 0.02 * dist,
        "VO {vo} against truth {truth}: {err} m over {dist} m"
    );
    assert!((vo.z - truth.z).abs() < 0.01, "heading {vo} vs {truth}");
    assert!(degraded <= 2, "{degraded} degraded steps");
    // The reported uncertainty covers the error (3σ).
    let sigma = (cov[(0, 0)] + cov[(1, 1)]).sqrt();
    assert!(
        err < 3.0 * sigma + 0.005,
        "error {err} m, σ {sigma} m; VO {vo}, truth {truth}"
    );
}
