//! A fix under calibration error: bearings made by a camera whose focal length, principal point
//! and mount tilt differ from what the robot believes, swept over the lens model, the mount's yaw
//! and pitch and the ceiling height (fixed seed). The fix's error must stay within the covariance
//! the server gives it ([`FixErrors::single`]) when the robot declares the size of its calibration
//! residual: the calibration error is the largest error source the solver does not see, so a
//! covariance that forgets part of it shows here first.

use asterism_model::CameraMount;
use nalgebra::{Matrix2, Rotation3, Vector2, Vector3};
use proptest::prelude::*;
use proptest::test_runner::RngSeed;

use crate::filter::{FixErrors, off_axis_shape};
use crate::locate::bearing::{BearingParams, Ray};
use crate::locate::solver::{Correspondence, SolverParams, solve};

/// Centroid noise of a detection, rad (the solver's own weight; no noise is added).
const CENTROID_SIGMA_RAD: f64 = 0.0005;
/// χ² with 2 degrees of freedom at 99.7 % (3 σ).
const CHI2_2DOF_3SIGMA: f64 = 11.83;

/// A lens: how far from the principal point (px) a ray `alpha` rad off the optical axis lands.
#[derive(Debug, Clone, Copy)]
enum Lens {
    /// `r = f tan α`.
    Pinhole,
    /// `r = f α`.
    Equidistant,
}

impl Lens {
    fn radius(self, f: f64, alpha: f64) -> f64 {
        match self {
            Self::Pinhole => f * alpha.tan(),
            Self::Equidistant => f * alpha,
        }
    }

    fn angle(self, f: f64, r: f64) -> f64 {
        match self {
            Self::Pinhole => (r / f).atan(),
            Self::Equidistant => r / f,
        }
    }
}

/// One case of the sweep: the camera as it is and as it is believed.
#[derive(Debug, Clone, Copy)]
struct Case {
    lens: Lens,
    /// Believed focal length, px.
    f_px: f64,
    /// Believed focal length over the true one, minus one.
    focal_error: f64,
    /// Believed principal point minus the true one, px.
    pp_error_px: Vector2<f64>,
    /// The true mount's roll and pitch minus the believed ones, rad.
    tilt_error: Vector2<f64>,
    /// The believed mount.
    mount: CameraMount,
    /// LEDs' height above the floor, m.
    ceiling_m: f64,
}

impl Case {
    /// How far off the optical axis the sweep puts landmarks, rad: 40° for the pinhole, 60° for
    /// the wide lens.
    fn reach_rad(&self) -> f64 {
        match self.lens {
            Lens::Pinhole => 40f64.to_radians(),
            Lens::Equidistant => 60f64.to_radians(),
        }
    }

    /// The bearing (base frame) the robot computes for a base-frame point `p`.
    fn believed_bearing(&self, p: &Vector3<f64>) -> Vector3<f64> {
        let truth = CameraMount {
            roll_rad: self.mount.roll_rad + self.tilt_error.x,
            pitch_rad: self.mount.pitch_rad + self.tilt_error.y,
            ..self.mount
        };
        let v = truth.camera_to_base().inverse() * (p - self.mount.offset_m).normalize();
        let f_true = self.f_px / (1.0 + self.focal_error);
        // the pixel offset from the true principal point, then from the believed one
        let alpha = v.z.clamp(-1.0, 1.0).acos();
        let phi = v.y.atan2(v.x);
        let r = self.lens.radius(f_true, alpha);
        let q = Vector2::new(r * phi.cos(), r * phi.sin()) - self.pp_error_px;
        let alpha_b = self.lens.angle(self.f_px, q.norm());
        let phi_b = q.y.atan2(q.x);
        let ray = Vector3::new(
            alpha_b.sin() * phi_b.cos(),
            alpha_b.sin() * phi_b.sin(),
            alpha_b.cos(),
        );
        self.mount.bearing(&ray)
    }

    /// The σ the robot declares for its calibration residual: the root sum of squares of the
    /// tilt, the principal point's angle and the largest bearing error the focal error makes in
    /// the field (`δf sin α cos α ≤ δf / 2` for a pinhole, `δf α` for an equidistant lens, up to
    /// [`Case::reach_rad`]), floored at 0.5 mrad.
    fn declared_sigma_rad(&self) -> f64 {
        let pp = self.pp_error_px.norm() / self.f_px;
        let focal = match self.lens {
            Lens::Pinhole => self.focal_error / 2.0,
            Lens::Equidistant => self.focal_error * self.reach_rad(),
        };
        (self.tilt_error.norm_squared() + pp * pp + focal * focal)
            .sqrt()
            .max(0.0005)
    }
}

/// The case's fix of a robot at `pose` (x, y, θ) from a four-LED landmark centred `centre` (base
/// frame, m, horizontal), against the truth: the position error and its predicted covariance.
fn fix_error(
    case: &Case,
    pose: &Vector3<f64>,
    centre: &Vector2<f64>,
) -> (Vector2<f64>, Matrix2<f64>) {
    let params = BearingParams::default();
    let rot = Rotation3::from_axis_angle(&Vector3::z_axis(), pose.z);
    let mut bearings = Vec::new();
    let points: Vec<Correspondence> = [(0.15, 0.0), (0.0, 0.1), (-0.15, 0.0), (0.0, -0.2)]
        .iter()
        .map(|&(dx, dy)| {
            let base = Vector3::new(centre.x + dx, centre.y + dy, case.ceiling_m);
            let map = rot * base + Vector3::new(pose.x, pose.y, 0.0);
            bearings.push(case.believed_bearing(&base));
            let ray = Ray::new(
                &bearings[bearings.len() - 1],
                CENTROID_SIGMA_RAD,
                &case.mount.offset_m,
                &params,
            )
            .expect("an upward bearing");
            let p = ray.at_height(case.ceiling_m, &params).expect("above");
            Correspondence {
                map_xy: map.xy(),
                base_xy: p.xy,
                cov: p.cov,
            }
        })
        .collect();
    let fix = solve(&points, &SolverParams::default()).expect("a fix");
    let errors = FixErrors {
        common_sigma_rad: case.declared_sigma_rad(),
        survey_sigma_m: 0.0,
        correlated_fixes: 1.0,
        considered: false,
        rocking_sigma_rad: 0.0,
        rocking_fixes: 1.0,
    };
    let d = case.ceiling_m - case.mount.offset_m.z;
    let cov = errors.single(
        &fix.cov,
        d,
        points.len(),
        &off_axis_shape(bearings.iter().copied(), fix.pose.z),
    );
    (
        fix.pose.xy() - pose.xy(),
        cov.fixed_view::<2, 2>(0, 0).into_owned(),
    )
}

/// A case from the sweep's ranges: a lab's or a roof's ceiling, either lens, any mount yaw, up to
/// 3° of pitch, up to 0.4 % focal error, 1 px principal point and 2 mrad tilt per axis.
fn case() -> impl Strategy<Value = Case> {
    (
        any::<bool>(),
        -0.004..0.004f64,
        (-1.0..1.0f64, -1.0..1.0f64),
        (-0.002..0.002f64, -0.002..0.002f64),
        (-std::f64::consts::PI..std::f64::consts::PI, 0.0..0.05f64),
        2.5..6.0f64,
    )
        .prop_map(
            |(fisheye, focal_error, pp, tilt, (yaw, pitch), ceiling_m)| Case {
                lens: if fisheye {
                    Lens::Equidistant
                } else {
                    Lens::Pinhole
                },
                f_px: if fisheye { 240.0 } else { 400.0 },
                focal_error,
                pp_error_px: Vector2::new(pp.0, pp.1),
                tilt_error: Vector2::new(tilt.0, tilt.1),
                mount: CameraMount {
                    offset_m: Vector3::new(0.1, -0.05, 0.3),
                    yaw_rad: yaw,
                    pitch_rad: pitch,
                    roll_rad: 0.0,
                },
                ceiling_m,
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 512,
        rng_seed: RngSeed::Fixed(0xca1_b007),
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn a_fix_under_calibration_error_stays_within_its_covariance(
        case in case(),
        pose in (-20.0..20.0f64, -20.0..20.0f64, -3.1..3.1f64),
        (off_axis, azimuth) in (0.0..1.0f64, -3.1..3.1f64),
    ) {
        // the landmark up to 40° (pinhole) or 60° (fisheye) off the vertical
        let d = case.ceiling_m - case.mount.offset_m.z;
        let rho = d * (off_axis * case.reach_rad()).tan();
        let centre = Vector2::new(rho * azimuth.cos(), rho * azimuth.sin());
        let pose = Vector3::new(pose.0, pose.1, pose.2);
        let (e, cov) = fix_error(&case, &pose, &centre);
        let m2 = e.dot(&(cov.try_inverse().expect("positive definite") * e));
        prop_assert!(
            m2 <= CHI2_2DOF_3SIGMA,
            "error {:.4} m at {rho:.2} m off the camera, σ {:.4} m: d² = {m2:.1} ({case:?})",
            e.norm(),
            (cov.trace() / 2.0).sqrt()
        );
    }
}

#[test]
fn a_perfect_camera_gives_the_exact_pose() {
    let case = Case {
        lens: Lens::Equidistant,
        f_px: 240.0,
        focal_error: 0.0,
        pp_error_px: Vector2::zeros(),
        tilt_error: Vector2::zeros(),
        mount: CameraMount {
            offset_m: Vector3::new(0.1, -0.05, 0.3),
            yaw_rad: 1.2,
            pitch_rad: 0.04,
            roll_rad: 0.0,
        },
        ceiling_m: 5.5,
    };
    let (e, _) = fix_error(
        &case,
        &Vector3::new(3.0, -2.0, 0.7),
        &Vector2::new(2.0, 1.0),
    );
    assert!(e.norm() < 1e-9, "{e}");
}

#[test]
fn a_tilt_error_moves_the_fix_by_the_height_times_the_tilt() {
    // Straight under the landmark, a 2 mrad pitch error 2.2 m below the LEDs moves every point,
    // and so the fix, by 2.2 m · 2 mrad = 4.4 mm.
    let case = Case {
        lens: Lens::Pinhole,
        f_px: 400.0,
        focal_error: 0.0,
        pp_error_px: Vector2::zeros(),
        tilt_error: Vector2::new(0.0, 0.002),
        mount: CameraMount::at(Vector3::new(0.0, 0.0, 0.3)),
        ceiling_m: 2.5,
    };
    let (e, _) = fix_error(&case, &Vector3::new(0.0, 0.0, 0.0), &Vector2::zeros());
    assert!((e.norm() - 2.2 * 0.002).abs() < 2e-4, "{e}");
}
