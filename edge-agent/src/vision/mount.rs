//! The camera's mounting on the robot: the fixed transform from the camera frame (x right, y down,
//! z along the optical axis) to the base frame (x forward, y left, z up; REP-103).
//!
//! # Nominal upward mount (roll = pitch = yaw = 0)
//! The optical axis points straight up and the *top* of the image points forward:
//! camera z = base +z, camera y (image down) = base −x (backward), camera x (image right) =
//! base +y (left). Looking up, the image is the mirror image of a top-down view.
//!
//! # Tilt
//! `R_base_cam = Rz(yaw) · Ry(pitch) · Rx(roll) · R₀`, with R₀ the nominal mount above and
//! Rx, Ry, Rz right-handed rotations about the *base* axes. So positive pitch tilts the optical axis
//! from up toward forward (+x), positive roll toward the right (−y), and yaw turns the image about the
//! vertical. A tilt of the camera by angle a about its own y axis (as in the cycloid-ceiling data)
//! is roll = −a, because camera y is base −x.

use nalgebra::{Matrix3, Rotation3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use super::projection::{Projection, ray_sigma_rad};

/// Where and how the camera is mounted on the robot (see the module docs for the angle convention).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Mounting {
    /// Optical centre in the base frame, metres.
    pub offset_m: Vector3<f64>,
    /// Rotation about base x (forward), radians; positive tilts the optical axis to the right.
    pub roll: f64,
    /// Rotation about base y (left), radians; positive tilts the optical axis forward.
    pub pitch: f64,
    /// Rotation about base z (up), radians.
    pub yaw: f64,
}

impl Default for Mounting {
    /// Upward camera at the base origin, untilted.
    fn default() -> Self {
        Self {
            offset_m: Vector3::zeros(),
            roll: 0.0,
            pitch: 0.0,
            yaw: 0.0,
        }
    }
}

impl Mounting {
    /// R₀: the nominal upward mount (columns are camera x, y, z expressed in the base frame).
    pub fn nominal_rotation() -> Matrix3<f64> {
        Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    }

    /// Rotation from the camera frame to the base frame: `v_base = R · v_cam`.
    pub fn camera_to_base(&self) -> Rotation3<f64> {
        let tilt = Rotation3::from_axis_angle(&Vector3::z_axis(), self.yaw)
            * Rotation3::from_axis_angle(&Vector3::y_axis(), self.pitch)
            * Rotation3::from_axis_angle(&Vector3::x_axis(), self.roll);
        tilt * Rotation3::from_matrix_unchecked(Self::nominal_rotation())
    }

    /// Unit bearing in the base frame of a camera-frame ray (any positive scale). Bearings start
    /// at the optical centre `offset_m`; the translation does not change a direction.
    pub fn bearing(&self, ray_cam: &Vector3<f64>) -> Vector3<f64> {
        (self.camera_to_base() * ray_cam).normalize()
    }

    /// Angular standard deviation (radians) of the bearing of `pixel` when the centroid has an
    /// isotropic σ of `sigma_px` pixels, through the local Jacobian of `unproject` (the larger of
    /// the two principal σ; a rotation does not change angles). `None` where the model cannot be
    /// inverted.
    pub fn bearing_sigma_rad<P: Projection + ?Sized>(
        &self,
        model: &P,
        pixel: &Vector2<f64>,
        sigma_px: f64,
    ) -> Option<f64> {
        ray_sigma_rad(model, pixel, sigma_px)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::calib::CameraModel;
    use approx::assert_relative_eq;

    #[test]
    fn nominal_mount_maps_axes() {
        let m = Mounting::default();
        assert_relative_eq!(m.bearing(&Vector3::z()), Vector3::z(), epsilon = 1e-15);
        // Image right is the robot's left, image down is backward.
        assert_relative_eq!(m.bearing(&Vector3::x()), Vector3::y(), epsilon = 1e-15);
        assert_relative_eq!(m.bearing(&Vector3::y()), -Vector3::x(), epsilon = 1e-15);
    }

    #[test]
    fn pitch_tilts_axis_forward_and_roll_to_the_right() {
        let a = 0.3f64;
        let m = Mounting {
            pitch: a,
            ..Mounting::default()
        };
        assert_relative_eq!(
            m.bearing(&Vector3::z()),
            Vector3::new(a.sin(), 0.0, a.cos()),
            epsilon = 1e-15
        );
        let m = Mounting {
            roll: a,
            ..Mounting::default()
        };
        assert_relative_eq!(
            m.bearing(&Vector3::z()),
            Vector3::new(0.0, -a.sin(), a.cos()),
            epsilon = 1e-15
        );
    }

    #[test]
    fn cycloid_tilt_about_camera_y_is_negative_roll() {
        // README: a camera ray (x, y, z) points at the ceiling as (c·x + s·z, y, −s·x + c·z).
        let (s, c) = 22f64.to_radians().sin_cos();
        let m = Mounting {
            roll: -22f64.to_radians(),
            ..Mounting::default()
        };
        let ray = Vector3::new(0.3, -0.2, 0.9);
        let ceiling_cam = Vector3::new(c * ray.x + s * ray.z, ray.y, -s * ray.x + c * ray.z);
        let expected = (Mounting::nominal_rotation() * ceiling_cam).normalize();
        assert_relative_eq!(m.bearing(&ray), expected, epsilon = 1e-12);
    }

    #[test]
    fn sigma_at_centre_is_sigma_over_focal_length() {
        let cam = CameraModel::pinhole(640, 480, 500.0, 500.0, 320.0, 240.0).unwrap();
        let s = Mounting::default()
            .bearing_sigma_rad(&cam, &Vector2::new(320.0, 240.0), 0.5)
            .unwrap();
        assert_relative_eq!(s, 0.5 / 500.0, epsilon = 1e-8);
        // Off axis a pinhole pixel subtends a smaller angle.
        let s_edge = Mounting::default()
            .bearing_sigma_rad(&cam, &Vector2::new(620.0, 240.0), 0.5)
            .unwrap();
        assert!(s_edge < s);
    }
}
