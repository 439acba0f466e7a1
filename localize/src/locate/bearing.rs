//! Intersection of a bearing with a horizontal ceiling plane, with its propagated covariance.
//!
//! A bearing `u` (unit, base frame) leaves the camera's optical centre `c`. Its intersection with the
//! plane z = h is `p = c + t·u` with `t = (h − c_z) / u_z`, so the horizontal position is
//!
//! ```text
//! p_xy = c_xy + d · (u_x/u_z, u_y/u_z),   d = h − c_z  (plane height above the camera, m)
//! ```
//!
//! Jacobian with respect to the direction, J = ∂p_xy/∂u = (d/u_z) · [[1, 0, −u_x/u_z], [0, 1, −u_y/u_z]].
//! The bearing is perturbed in its tangent plane with 1-σ = σ per axis: Σ_u = σ² (I − u uᵀ). Since
//! J u = 0 (scaling u does not move the intersection), J Σ_u Jᵀ = σ² J Jᵀ, which gives
//!
//! ```text
//! Σ_xy = σ² d² / u_z² · [[1 + a², a·b], [a·b, 1 + b²]],   a = u_x/u_z, b = u_y/u_z.
//! ```
//!
//! The base frame's z axis is the map's (the robot drives on a level floor), so a ceiling height in the
//! map frame is the same height in the base frame.

use nalgebra::{Matrix2, Matrix2x3, Vector2, Vector3};
use thiserror::Error;

/// Limits applied when turning a bearing into a ceiling point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BearingParams {
    /// Smallest accepted z component of the unit bearing (sine of the elevation above the horizon).
    /// Default 0.1 (≈ 5.7°): flatter bearings hit the ceiling too far away to be useful.
    pub min_up_z: f64,
    /// Smallest accepted height of the plane above the camera's optical centre, metres. Default 0.10.
    pub min_plane_above_camera_m: f64,
    /// Floor applied to a detection's σ, radians, so weights stay finite. Default 1e-4 (0.1 mrad).
    pub min_sigma_rad: f64,
    /// Largest accepted σ, radians; a larger one marks a useless detection. Default 0.1.
    pub max_sigma_rad: f64,
    /// Largest accepted |‖u‖ − 1| before the bearing is refused as not a unit vector. Default 1e-3.
    pub unit_tolerance: f64,
}

impl Default for BearingParams {
    fn default() -> Self {
        Self {
            min_up_z: 0.1,
            min_plane_above_camera_m: 0.10,
            min_sigma_rad: 1e-4,
            max_sigma_rad: 0.1,
            unit_tolerance: 1e-3,
        }
    }
}

/// Why a bearing or a plane was refused.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum BearingError {
    /// The bearing, σ or camera offset holds NaN or an infinity.
    #[error("bearing, sigma_rad or camera_offset is not finite")]
    NonFinite,
    /// The bearing is not a unit vector.
    #[error("bearing norm {norm} is not 1")]
    NotUnit {
        /// The norm that was given.
        norm: f64,
    },
    /// The bearing points down, horizontally or too flat to meet the ceiling usefully.
    #[error("bearing z component {z} is below the minimum {min}")]
    NotUpward {
        /// The bearing's z component after normalisation.
        z: f64,
        /// The configured minimum (`BearingParams::min_up_z`).
        min: f64,
    },
    /// σ is not positive or larger than allowed.
    #[error("sigma_rad {sigma} is outside (0, {max}]")]
    BadSigma {
        /// The σ that was given, radians.
        sigma: f64,
        /// The configured maximum, radians.
        max: f64,
    },
    /// The plane is below, at or too close above the camera.
    #[error(
        "plane at z = {plane_z} m is not at least {min} m above the camera at z = {camera_z} m"
    )]
    PlaneNotAboveCamera {
        /// Height of the requested plane, metres.
        plane_z: f64,
        /// Height of the camera's optical centre, metres.
        camera_z: f64,
        /// The configured minimum clearance, metres.
        min: f64,
    },
}

/// A horizontal point on a ceiling plane, in the robot base frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanePoint {
    /// Horizontal position (x forward, y left) in the base frame, metres.
    pub xy: Vector2<f64>,
    /// 2×2 covariance of `xy`, m².
    pub cov: Matrix2<f64>,
}

/// A validated bearing from a known camera position, ready to be intersected with any ceiling height.
///
/// Intersection is linear in the height, so one `Ray` serves every candidate height cheaply.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ray {
    camera: Vector3<f64>,
    /// (u_x/u_z, u_y/u_z): horizontal displacement per metre of height above the camera.
    slope: Vector2<f64>,
    /// Covariance of the intersection per m² of height above the camera.
    cov_per_m2: Matrix2<f64>,
}

impl Ray {
    /// Validates a bearing (unit, base frame), its 1-σ angular uncertainty (radians, floored to
    /// `min_sigma_rad`) and the camera's optical centre (base frame, metres).
    pub fn new(
        bearing: &Vector3<f64>,
        sigma_rad: f64,
        camera_offset: &Vector3<f64>,
        params: &BearingParams,
    ) -> Result<Self, BearingError> {
        let finite = bearing
            .iter()
            .chain(camera_offset.iter())
            .all(|v| v.is_finite());
        if !finite || !sigma_rad.is_finite() {
            return Err(BearingError::NonFinite);
        }
        let norm = bearing.norm();
        if (norm - 1.0).abs() > params.unit_tolerance {
            return Err(BearingError::NotUnit { norm });
        }
        if sigma_rad <= 0.0 || sigma_rad > params.max_sigma_rad {
            return Err(BearingError::BadSigma {
                sigma: sigma_rad,
                max: params.max_sigma_rad,
            });
        }
        let u = bearing / norm;
        if u.z < params.min_up_z {
            return Err(BearingError::NotUpward {
                z: u.z,
                min: params.min_up_z,
            });
        }
        let sigma = sigma_rad.max(params.min_sigma_rad);
        let (a, b) = (u.x / u.z, u.y / u.z);
        // Σ_xy / d² = σ² / u_z² · [[1 + a², ab], [ab, 1 + b²]] (module docs).
        let k = sigma * sigma / (u.z * u.z);
        let cov_per_m2 = Matrix2::new(1.0 + a * a, a * b, a * b, 1.0 + b * b) * k;
        Ok(Self {
            camera: *camera_offset,
            slope: Vector2::new(a, b),
            cov_per_m2,
        })
    }

    /// Height of the camera's optical centre above the floor, metres.
    pub fn camera_z(&self) -> f64 {
        self.camera.z
    }

    /// The camera's optical centre in the base frame, metres.
    pub fn camera(&self) -> &Vector3<f64> {
        &self.camera
    }

    /// Intersects the ray with the horizontal plane z = `plane_z` (metres above the floor). Refuses a
    /// plane less than `min_plane_above_camera_m` above the camera.
    pub fn at_height(
        &self,
        plane_z: f64,
        params: &BearingParams,
    ) -> Result<PlanePoint, BearingError> {
        let d = plane_z - self.camera.z;
        if d.is_nan() || d < params.min_plane_above_camera_m {
            return Err(BearingError::PlaneNotAboveCamera {
                plane_z,
                camera_z: self.camera.z,
                min: params.min_plane_above_camera_m,
            });
        }
        Ok(PlanePoint {
            xy: self.camera.xy() + self.slope * d,
            cov: self.cov_per_m2 * (d * d),
        })
    }
}

/// Intersects one bearing (unit, base frame) from the camera at `camera_offset` (base frame, m) with the
/// plane z = `plane_z` (m), with the covariance propagated from `sigma_rad` (radians, 1-σ).
#[cfg(test)]
pub(crate) fn intersect_horizontal(
    bearing: &Vector3<f64>,
    sigma_rad: f64,
    camera_offset: &Vector3<f64>,
    plane_z: f64,
    params: &BearingParams,
) -> Result<PlanePoint, BearingError> {
    Ray::new(bearing, sigma_rad, camera_offset, params)?.at_height(plane_z, params)
}

/// Analytic Jacobian ∂p_xy/∂u of the intersection point with respect to the (unnormalised) bearing
/// direction, for a plane `height_above_camera_m` above the camera. Units: metres per unit of u.
pub(crate) fn intersection_jacobian(
    bearing: &Vector3<f64>,
    height_above_camera_m: f64,
) -> Matrix2x3<f64> {
    let (ux, uy, uz) = (bearing.x, bearing.y, bearing.z);
    let s = height_above_camera_m / uz;
    Matrix2x3::new(s, 0.0, -s * ux / uz, 0.0, s, -s * uy / uz)
}
