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

use nalgebra::{Matrix3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

/// Where and how the camera is mounted on the robot (see the module docs for the angle convention).
/// The edge configuration, the simulator's scenarios, the edge link's hello and the server all
/// speak of the mount through this one type.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CameraMount {
    /// Optical centre in the base frame, metres (z is its height above the floor).
    pub offset_m: Vector3<f64>,
    /// Rotation about base x (forward), radians; positive tilts the optical axis to the right.
    pub roll_rad: f64,
    /// Rotation about base y (left), radians; positive tilts the optical axis forward.
    pub pitch_rad: f64,
    /// Rotation about base z (up), radians.
    pub yaw_rad: f64,
}

impl Default for CameraMount {
    /// Upward camera at the base origin, untilted.
    fn default() -> Self {
        Self {
            offset_m: Vector3::zeros(),
            roll_rad: 0.0,
            pitch_rad: 0.0,
            yaw_rad: 0.0,
        }
    }
}

impl CameraMount {
    /// An untilted upward camera at `offset_m` (base frame, metres).
    pub fn at(offset_m: Vector3<f64>) -> Self {
        Self {
            offset_m,
            ..Self::default()
        }
    }

    /// R₀: the nominal upward mount (columns are camera x, y, z expressed in the base frame).
    pub fn nominal_rotation() -> Matrix3<f64> {
        Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    }

    /// Rotation from the camera frame to the base frame: `v_base = R · v_cam`.
    pub fn camera_to_base(&self) -> Rotation3<f64> {
        let tilt = Rotation3::from_axis_angle(&Vector3::z_axis(), self.yaw_rad)
            * Rotation3::from_axis_angle(&Vector3::y_axis(), self.pitch_rad)
            * Rotation3::from_axis_angle(&Vector3::x_axis(), self.roll_rad);
        tilt * Rotation3::from_matrix_unchecked(Self::nominal_rotation())
    }

    /// Unit bearing in the base frame of a camera-frame ray (any positive scale). Bearings start
    /// at the optical centre `offset_m`; the translation does not change a direction.
    pub fn bearing(&self, ray_cam: &Vector3<f64>) -> Vector3<f64> {
        (self.camera_to_base() * ray_cam).normalize()
    }

    /// Whether every component is finite.
    pub fn is_finite(&self) -> bool {
        self.offset_m.iter().all(|v| v.is_finite())
            && [self.roll_rad, self.pitch_rad, self.yaw_rad]
                .iter()
                .all(|v| v.is_finite())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn nominal_mount_maps_axes() {
        let m = CameraMount::default();
        assert_relative_eq!(m.bearing(&Vector3::z()), Vector3::z(), epsilon = 1e-15);
        // Image right is the robot's left, image down is backward.
        assert_relative_eq!(m.bearing(&Vector3::x()), Vector3::y(), epsilon = 1e-15);
        assert_relative_eq!(m.bearing(&Vector3::y()), -Vector3::x(), epsilon = 1e-15);
    }

    #[test]
    fn pitch_tilts_axis_forward_and_roll_to_the_right() {
        let a = 0.3f64;
        let m = CameraMount {
            pitch_rad: a,
            ..CameraMount::default()
        };
        assert_relative_eq!(
            m.bearing(&Vector3::z()),
            Vector3::new(a.sin(), 0.0, a.cos()),
            epsilon = 1e-15
        );
        let m = CameraMount {
            roll_rad: a,
            ..CameraMount::default()
        };
        assert_relative_eq!(
            m.bearing(&Vector3::z()),
            Vector3::new(0.0, -a.sin(), a.cos()),
            epsilon = 1e-15
        );
    }

    #[test]
    fn cycloid_tilt_about_camera_y_is_negative_roll() {
        // A camera ray (x, y, z) tilted by a about camera y points at the ceiling as
        // (c·x + s·z, y, −s·x + c·z).
        let (s, c) = 22f64.to_radians().sin_cos();
        let m = CameraMount {
            roll_rad: -22f64.to_radians(),
            ..CameraMount::default()
        };
        let ray = Vector3::new(0.3, -0.2, 0.9);
        let ceiling_cam = Vector3::new(c * ray.x + s * ray.z, ray.y, -s * ray.x + c * ray.z);
        let expected = (CameraMount::nominal_rotation() * ceiling_cam).normalize();
        assert_relative_eq!(m.bearing(&ray), expected, epsilon = 1e-12);
    }
}
