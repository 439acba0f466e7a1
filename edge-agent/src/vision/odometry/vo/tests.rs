//! Tests of the visual odometry: the composition and its covariance by hand, a textureless ceiling,
//! rendered frames of the optical-flow paper's routes against the simulator's truth, and the real
//! ceiling frames of `shared/data/cycloid-ceiling` (equidistant lens, camera tilted 22°, light
//! panels on a grid), whose frame-to-frame heading changes agree with the reference tracker's
//! `golden.txt`.

use nalgebra::{Matrix3, Vector3};

use super::{VisualOdometry, VoParams, ceiling_point};
use crate::sim::camera::camera_model;
use crate::sim::scenario::Scenario;
use crate::sim::scenarios;
use crate::sim::world::{SimOptions, Simulation};
use crate::vision::CameraModel;
use crate::vision::gray::{GrayView, rgb_to_gray};
use crate::vision::test_support::shared_data_dir;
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
fn a_sideways_step_composes_with_the_exact_jacobian() {
    let mut vo =
        VisualOdometry::new(pinhole(), CameraMount::default(), VoParams::default()).unwrap();
    let prior = Matrix3::from_diagonal(&Vector3::new(1e-4, 2e-4, 3e-4));
    vo.pose = super::VoPose {
        pose: Pose2::new(1.0, 2.0, 0.7),
        cov: prior,
    };
    let noise = Matrix3::from_diagonal(&Vector3::new(4e-6, 5e-6, 6e-6));
    let step = super::Step {
        delta: Vector3::new(0.05, 0.2, 0.01),
        cov: noise,
    };
    vo.compose(&step);
    // pose ⊕ step = (p + R(θ) δ, θ + δθ); its Jacobians by central differences.
    let compose = |x: Vector3<f64>, d: Vector3<f64>| {
        let (s, c) = x.z.sin_cos();
        Vector3::new(x.x + c * d.x - s * d.y, x.y + s * d.x + c * d.y, x.z + d.z)
    };
    let (x0, d0) = (Vector3::new(1.0, 2.0, 0.7), step.delta);
    let numeric = |by_pose: bool| {
        let mut j = Matrix3::zeros();
        for k in 0..3 {
            let e = Vector3::ith(k, 1e-6);
            let (plus, minus) = if by_pose {
                (compose(x0 + e, d0), compose(x0 - e, d0))
            } else {
                (compose(x0, d0 + e), compose(x0, d0 - e))
            };
            j.set_column(k, &((plus - minus) / 2e-6));
        }
        j
    };
    let (f, g) = (numeric(true), numeric(false));
    let want = f * prior * f.transpose() + g * noise * g.transpose();
    let got = vo.pose().cov;
    assert!((got - want).abs().max() < 1e-12, "{got}\n{want}");
    let p = vo.pose().pose;
    let end = compose(x0, d0);
    assert!((p.x - end.x).abs() < 1e-12 && (p.y - end.y).abs() < 1e-12);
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

// The real frames.

/// Frames of the real sequence.
const FRAMES: usize = 100;

/// The sequence's ceiling above the camera: 8.25 ft, m.
const CEILING_M: f64 = 2.5146;

/// `golden.txt`: one `x y theta` line per frame (x, y in ceiling heights, θ in radians).
fn golden() -> Vec<[f64; 3]> {
    let path = shared_data_dir().join("cycloid-ceiling/golden.txt");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines()
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|t| t.parse().unwrap()).collect();
            [v[0], v[1], v[2]]
        })
        .collect()
}

/// Heading change (rad) and distance (ceiling heights) of the visual odometry from frame to frame
/// (`None` where degraded).
fn vo_steps() -> Vec<Option<(f64, f64)>> {
    let model = CameraModel::from_yaml_file(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/src/vision/camera/testdata/ros_misspelt_equidistant.yaml"
    ))
    .unwrap();
    // README: the optical axis is tilted 22° about the camera's y axis (roll −22°, see mount.rs).
    let mounting = CameraMount {
        roll_rad: -22f64.to_radians(),
        ..CameraMount::default()
    };
    let params = VoParams {
        // The true height (8.25 ft above the camera); distances are divided by it below, to
        // compare with golden.txt's ceiling heights.
        ceiling_height_m: CEILING_M,
        // The lights are the only texture: nothing is masked.
        saturation_dn: 0,
        ..VoParams::default()
    };
    let mut vo = VisualOdometry::new(model, mounting, params).unwrap();
    let mut out = Vec::new();
    let mut last = asterism_model::Pose2::default();
    for i in 0..FRAMES {
        let path = shared_data_dir().join(format!("cycloid-ceiling/frame{i:03}.png"));
        let img = image::open(&path)
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
            .to_luma8();
        let view = GrayView {
            data: img.as_raw(),
            width: img.width() as usize,
            height: img.height() as usize,
        };
        let stats = vo.step(&view, i as f64 / 30.0).unwrap();
        let pose = vo.pose().pose;
        if i > 0 {
            let step = (
                pose.theta - last.theta,
                (pose.x - last.x).hypot(pose.y - last.y) / CEILING_M,
            );
            out.push((!stats.degraded).then_some(step));
        }
        last = pose;
    }
    out
}

#[test]
fn frame_to_frame_rotation_agrees_with_golden() {
    let g = golden();
    assert_eq!(g.len(), FRAMES);
    let steps = vo_steps();
    let mut diffs = Vec::new();
    let (mut turn_vo, mut turn_golden, mut dist_vo, mut dist_golden) = (0.0, 0.0, 0.0, 0.0);
    for (k, s) in steps.iter().enumerate() {
        // golden.txt's θ turns the other way (the source tracker works in image coordinates, y
        // down): its change is the negative of the robot's counter-clockwise turn.
        let reference = -(g[k + 1][2] - g[k][2]);
        if let Some((turn, dist)) = s {
            diffs.push((turn - reference).abs());
            turn_vo += turn;
            turn_golden += reference;
            dist_vo += dist;
            dist_golden += f64::hypot(g[k + 1][0] - g[k][0], g[k + 1][1] - g[k][1]);
        }
    }
    diffs.sort_by(f64::total_cmp);
    let median = diffs[diffs.len() / 2];
    let p90 = diffs[diffs.len() * 9 / 10];
    eprintln!(
        "{} of {} steps; turn {turn_vo:.4} vs {turn_golden:.4} rad; path {dist_vo:.3} vs {dist_golden:.3}; \
         median |Δθ − Δθ_golden| {median:.5} rad, p90 {p90:.5}",
        diffs.len(),
        steps.len()
    );
    // Measured: every step, median 0.0005 rad, p90 0.0016 rad, total within 0.002 rad.
    assert_eq!(diffs.len(), FRAMES - 1, "every step measured");
    assert!(median < 0.002 && p90 < 0.005, "median {median}, p90 {p90}");
    assert!(
        (turn_vo - turn_golden).abs() < 0.01,
        "{turn_vo} vs {turn_golden}"
    );
    // The path lengths (ceiling heights, through the README's lens and tilt) agree within 10 %
    // (measured 3.02 vs 3.20: the reference's own frame-to-frame jitter lengthens its path).
    assert!(
        (dist_vo / dist_golden - 1.0).abs() < 0.1,
        "{dist_vo} vs {dist_golden}"
    );
}
