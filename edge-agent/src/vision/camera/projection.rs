//! The camera projection trait shared by the vision pipeline and the simulator's renderer.

use nalgebra::{Matrix3x2, Vector2, Vector3};

/// Maps camera-frame rays to pixels and back. Camera frame: x right, y down, z along the optical axis.
/// Pixels: origin at the top-left pixel's centre, x right, y down.
pub trait Projection: Send + Sync {
    /// Pixel of a camera-frame point/ray (any positive scale); None behind the camera or outside the model's valid field.
    fn project(&self, ray: &nalgebra::Vector3<f64>) -> Option<nalgebra::Vector2<f64>>;
    /// Unit camera-frame ray of a pixel (undistorted); None where the model cannot be inverted.
    fn unproject(&self, pixel: &nalgebra::Vector2<f64>) -> Option<nalgebra::Vector3<f64>>;
    /// Image size in pixels (width, height).
    fn size(&self) -> (u32, u32);
}

/// Step, in pixels, of the central differences in [`unproject_jacobian`]: small against a pixel,
/// large against the 1e-12 convergence of the Newton inversions.
const JACOBIAN_STEP_PX: f64 = 1e-3;

/// Local Jacobian ∂ray/∂pixel (radians per pixel, 3×2) of `model.unproject` at `pixel`, by central
/// differences. `None` if any of the four neighbouring pixels cannot be unprojected.
pub fn unproject_jacobian<P: Projection + ?Sized>(
    model: &P,
    pixel: &Vector2<f64>,
) -> Option<Matrix3x2<f64>> {
    let h = JACOBIAN_STEP_PX;
    let du = Vector2::new(h, 0.0);
    let dv = Vector2::new(0.0, h);
    let col = |d: Vector2<f64>| -> Option<Vector3<f64>> {
        let plus = model.unproject(&(pixel + d))?;
        let minus = model.unproject(&(pixel - d))?;
        Some((plus - minus) / (2.0 * h))
    };
    let cu = col(du)?;
    let cv = col(dv)?;
    Some(Matrix3x2::from_columns(&[cu, cv]))
}

/// Angular standard deviation (radians) of the ray of `pixel` when the pixel position has an
/// isotropic standard deviation of `sigma_px` pixels: `sigma_px · sqrt(λmax(JᵀJ))` with J the
/// Jacobian of `unproject`, i.e. the σ along the most sensitive image direction (conservative).
pub fn ray_sigma_rad<P: Projection + ?Sized>(
    model: &P,
    pixel: &Vector2<f64>,
    sigma_px: f64,
) -> Option<f64> {
    let j = unproject_jacobian(model, pixel)?;
    // JᵀJ is symmetric 2×2: λmax = (a + c)/2 + sqrt(((a − c)/2)² + b²).
    let jtj = j.transpose() * j;
    let (a, b, c) = (jtj[(0, 0)], jtj[(0, 1)], jtj[(1, 1)]);
    let lambda_max = 0.5 * (a + c) + (0.25 * (a - c) * (a - c) + b * b).sqrt();
    let s = sigma_px * lambda_max.max(0.0).sqrt();
    s.is_finite().then_some(s)
}

#[cfg(test)]
mod tests {
    use super::super::CameraModel;
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn sigma_at_centre_is_sigma_over_focal_length() {
        let cam = CameraModel::pinhole(640, 480, 500.0, 500.0, 320.0, 240.0).unwrap();
        let s = ray_sigma_rad(&cam, &Vector2::new(320.0, 240.0), 0.5).unwrap();
        assert_relative_eq!(s, 0.5 / 500.0, epsilon = 1e-8);
        // Off axis a pinhole pixel subtends a smaller angle.
        let s_edge = ray_sigma_rad(&cam, &Vector2::new(620.0, 240.0), 0.5).unwrap();
        assert!(s_edge < s);
    }
}
