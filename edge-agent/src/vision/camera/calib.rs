//! Camera intrinsics and distortion ([`CameraModel`]), read from ROS `camera_calibration` YAML or
//! OpenCV FileStorage YAML, implementing [`Projection`].
//!
//! Pixels: origin at the top-left pixel's centre, x right, y down — the convention of ROS and OpenCV
//! camera matrices, so `cx, cy` are used as given.

use nalgebra::{Matrix3, Vector2, Vector3};
use thiserror::Error;

pub use super::distortion::Distortion;
use super::projection::Projection;

/// Why a calibration could not be read; every variant names the key or file concerned.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum CalibError {
    /// The calibration file could not be read.
    #[error("cannot read calibration file {path}: {reason}")]
    Io {
        /// The file path.
        path: String,
        /// The operating system's reason.
        reason: String,
    },
    /// The text is not YAML.
    #[error("calibration is not valid YAML: {0}")]
    Yaml(String),
    /// A required key is absent.
    #[error("calibration key `{key}` is missing")]
    Missing {
        /// The key (the canonical ROS spelling).
        key: &'static str,
    },
    /// A key is present but its value is unusable.
    #[error("calibration key `{key}` is invalid: {reason}")]
    Invalid {
        /// The key (the canonical ROS spelling).
        key: &'static str,
        /// The rule the value broke.
        reason: String,
    },
}

/// A calibrated camera: image size, intrinsic matrix K and lens distortion.
///
/// Fields are private so that the valid field of the distortion, computed once at construction,
/// cannot go stale; read them with the accessors.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraModel {
    width: u32,
    height: u32,
    k: Matrix3<f64>,
    k_inv: Matrix3<f64>,
    model: Distortion,
    /// See [`Distortion::field_limit`].
    field_limit: f64,
}

impl CameraModel {
    /// A camera from its image size (pixels), intrinsic matrix K (pixels; `[fx s cx; 0 fy cy; 0 0 1]`)
    /// and distortion. Checks that the size is non-zero, K is upper triangular with positive finite
    /// focal lengths and `K[2][2] = 1`, and the coefficients are finite.
    pub fn new(
        width: u32,
        height: u32,
        k: Matrix3<f64>,
        model: Distortion,
    ) -> Result<Self, CalibError> {
        if width == 0 {
            return Err(invalid("image_width", "must be positive"));
        }
        if height == 0 {
            return Err(invalid("image_height", "must be positive"));
        }
        let lower_zero = k[(1, 0)] == 0.0 && k[(2, 0)] == 0.0 && k[(2, 1)] == 0.0;
        if !k.iter().all(|v| v.is_finite()) || !lower_zero || (k[(2, 2)] - 1.0).abs() > 1e-9 {
            return Err(invalid(
                "camera_matrix",
                "must be finite and of the form [fx s cx; 0 fy cy; 0 0 1]",
            ));
        }
        if k[(0, 0)] <= 0.0 || k[(1, 1)] <= 0.0 {
            return Err(invalid("camera_matrix", "fx and fy must be positive"));
        }
        if !model.is_finite() {
            return Err(invalid("distortion_coefficients", "must be finite"));
        }
        let k_inv = k
            .try_inverse()
            .filter(|inv| inv.iter().all(|v| v.is_finite()))
            .ok_or_else(|| {
                invalid(
                    "camera_matrix",
                    "is singular or too large to invert in floating point",
                )
            })?;
        let field_limit = model.field_limit();
        Ok(Self {
            width,
            height,
            k,
            k_inv,
            model,
            field_limit,
        })
    }

    /// An undistorted pinhole camera; focal lengths and principal point in pixels.
    pub fn pinhole(
        width: u32,
        height: u32,
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
    ) -> Result<Self, CalibError> {
        Self::new(width, height, intrinsics(fx, fy, cx, cy), Distortion::NONE)
    }

    /// An equidistant (fisheye) camera; focal lengths and principal point in pixels, `k = [k1..k4]`.
    pub fn from_equidistant(
        width: u32,
        height: u32,
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        k: [f64; 4],
    ) -> Result<Self, CalibError> {
        let model = Distortion::Equidistant {
            k1: k[0],
            k2: k[1],
            k3: k[2],
            k4: k[3],
        };
        Self::new(width, height, intrinsics(fx, fy, cx, cy), model)
    }

    /// A plumb_bob camera; focal lengths and principal point in pixels, `d = [k1, k2, p1, p2, k3]`
    /// (OpenCV's order).
    pub fn from_plumb_bob(
        width: u32,
        height: u32,
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        d: [f64; 5],
    ) -> Result<Self, CalibError> {
        let model = Distortion::PlumbBob {
            k1: d[0],
            k2: d[1],
            p1: d[2],
            p2: d[3],
            k3: d[4],
        };
        Self::new(width, height, intrinsics(fx, fy, cx, cy), model)
    }

    /// Image width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Image height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Intrinsic matrix K in pixels.
    pub fn k(&self) -> &Matrix3<f64> {
        &self.k
    }

    /// The distortion model and its coefficients.
    pub fn model(&self) -> &Distortion {
        &self.model
    }

    /// Limit of the valid field (see [`Distortion::field_limit`]).
    pub fn field_limit(&self) -> f64 {
        self.field_limit
    }
}

impl Projection for CameraModel {
    fn project(&self, ray: &Vector3<f64>) -> Option<Vector2<f64>> {
        let pd = self.model.distort(ray, self.field_limit)?;
        let px = self.k * Vector3::new(pd.x, pd.y, 1.0);
        Some(Vector2::new(px.x, px.y))
    }

    fn unproject(&self, pixel: &Vector2<f64>) -> Option<Vector3<f64>> {
        let n = self.k_inv * Vector3::new(pixel.x, pixel.y, 1.0);
        self.model
            .undistort(&Vector2::new(n.x, n.y), self.field_limit)
    }

    fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }
}

fn intrinsics(fx: f64, fy: f64, cx: f64, cy: f64) -> Matrix3<f64> {
    Matrix3::new(fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0)
}

pub(super) fn invalid(key: &'static str, reason: impl Into<String>) -> CalibError {
    CalibError::Invalid {
        key,
        reason: reason.into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;
    use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

    fn runner() -> TestRunner {
        let seed = [7u8; 32];
        TestRunner::new_with_rng(
            Config::with_cases(512),
            TestRng::from_seed(RngAlgorithm::ChaCha, &seed),
        )
    }

    fn check_round_trip(cam: &CameraModel, u: f64, v: f64) -> Result<(), TestCaseError> {
        let px = Vector2::new(u, v);
        let ray = cam
            .unproject(&px)
            .ok_or_else(|| TestCaseError::fail("unproject failed"))?;
        prop_assert!((ray.norm() - 1.0).abs() < 1e-12);
        let back = cam
            .project(&(ray * 3.7))
            .ok_or_else(|| TestCaseError::fail("project"))?;
        prop_assert!((back - px).norm() < 1e-6, "{px} -> {back}");
        Ok(())
    }

    #[test]
    fn plumb_bob_round_trip_over_the_image() {
        // Typical barrel lens of a 640×480 webcam.
        let cam = CameraModel::from_plumb_bob(
            640,
            480,
            520.0,
            518.0,
            321.3,
            242.1,
            [-0.28, 0.09, 0.0012, -0.0007, -0.012],
        )
        .unwrap();
        runner()
            .run(&(0.0..640.0f64, 0.0..480.0f64), |(u, v)| {
                check_round_trip(&cam, u, v)
            })
            .unwrap();
    }

    #[test]
    fn equidistant_round_trip_over_the_image() {
        let cam = CameraModel::from_equidistant(
            640,
            480,
            765.0 / 4.05,
            765.0 / 4.05,
            1280.0 / 4.05,
            920.0 / 4.05,
            [0.015, -0.002, 0.0004, -0.00003],
        )
        .unwrap();
        runner()
            .run(&(0.0..640.0f64, 0.0..480.0f64), |(u, v)| {
                check_round_trip(&cam, u, v)
            })
            .unwrap();
    }

    #[test]
    fn pinhole_projects_by_hand() {
        let cam = CameraModel::pinhole(640, 480, 500.0, 400.0, 320.0, 240.0).unwrap();
        let px = cam.project(&Vector3::new(0.2, -0.1, 2.0)).unwrap();
        assert_relative_eq!(px, Vector2::new(370.0, 220.0), epsilon = 1e-12);
        assert!(cam.project(&Vector3::new(0.0, 0.0, -1.0)).is_none());
    }

    #[test]
    fn equidistant_sees_past_ninety_degrees_but_not_behind() {
        let cam =
            CameraModel::from_equidistant(640, 480, 190.0, 190.0, 320.0, 240.0, [0.0; 4]).unwrap();
        // 100° off axis: θd = 1.745 rad → 331.6 px from the centre.
        let t = 100f64.to_radians();
        let px = cam.project(&Vector3::new(t.sin(), 0.0, t.cos())).unwrap();
        assert_relative_eq!(px.x, 320.0 + 190.0 * t, epsilon = 1e-9);
        assert!(cam.project(&Vector3::new(0.0, 0.0, -1.0)).is_none());
    }

    #[test]
    fn strong_barrel_field_is_limited() {
        // 1 + 3k1 r² = 0 at r = 1/sqrt(0.9): beyond it the model folds back.
        let cam = CameraModel::from_plumb_bob(
            640,
            480,
            300.0,
            300.0,
            320.0,
            240.0,
            [-0.3, 0.0, 0.0, 0.0, 0.0],
        )
        .unwrap();
        assert_relative_eq!(cam.field_limit(), (1.0f64 / 0.9).sqrt(), epsilon = 1e-6);
        assert!(cam.project(&Vector3::new(1.2, 0.0, 1.0)).is_none());
        assert!(cam.project(&Vector3::new(0.9, 0.0, 1.0)).is_some());
    }

    #[test]
    fn bad_intrinsics_name_the_key() {
        let err = CameraModel::pinhole(640, 480, -1.0, 400.0, 320.0, 240.0).unwrap_err();
        assert!(matches!(
            err,
            CalibError::Invalid {
                key: "camera_matrix",
                ..
            }
        ));
        let err = CameraModel::pinhole(0, 480, 1.0, 400.0, 320.0, 240.0).unwrap_err();
        assert!(matches!(
            err,
            CalibError::Invalid {
                key: "image_width",
                ..
            }
        ));
    }
}
