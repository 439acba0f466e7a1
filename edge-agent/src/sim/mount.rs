//! The camera's mounting: the camera→base rotation convention and the camera's pose in the map.
//!
//! Convention (an untilted upward camera): camera z = base +z (optical axis up), camera y (image down) =
//! base −x (so the image top points to the robot's front), camera x (image right) = base +y (the
//! robot's left). "Camera x = base −y" would make the frame left-handed (a reflection, not a rotation),
//! so with the image top towards the front, x follows from a right-handed frame. Looking up at the
//! ceiling the image is therefore mirrored compared with a plan view, as any upward photo is. The one
//! implementation of this convention is `vision::Mounting`; [`camera_to_base`] delegates to it.
//!
//! As a matrix, the nominal camera→base rotation is Rz(+90°): columns are the camera axes in the base
//! frame, x_c = (0, 1, 0), y_c = (−1, 0, 0), z_c = (0, 0, 1).

use super::pose::Pose;
use super::scenario::Mount;
use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Rotation that maps camera-frame vectors to base-frame vectors for a camera mounted with the given
/// roll (about base x), pitch (about base y) and yaw (about base z), all in rad, applied to the nominal
/// upward camera as `Rz(yaw)·Ry(pitch)·Rx(roll)·R_nominal`. Positive pitch tips the optical axis forward
/// (+x), positive roll tips it to the right (−y).
pub fn camera_to_base(roll: f64, pitch: f64, yaw: f64) -> Rotation3<f64> {
    // The vision module's mounting is the one convention; the simulator uses it.
    crate::vision::Mounting {
        offset_m: Vector3::zeros(),
        roll,
        pitch,
        yaw,
    }
    .camera_to_base()
}

/// Pose of the camera in the map (camera→map isometry) for a robot at `pose` whose body rocks by `rock`
/// = (roll, pitch) in rad about its floor contact point, with the camera mounted as `mount` says.
/// The base frame's origin is on the floor (z = 0) below the robot's centre.
pub fn camera_in_map(pose: &Pose, mount: &Mount, rock: (f64, f64)) -> Isometry3<f64> {
    let body = Rotation3::from_euler_angles(rock.0, rock.1, pose.theta);
    let offset = Vector3::from(mount.offset_m);
    let position = Vector3::new(pose.x, pose.y, 0.0) + body * offset;
    let rotation = body * camera_to_base(mount.roll_rad, mount.pitch_rad, mount.yaw_rad);
    Isometry3::from_parts(
        Translation3::from(position),
        UnitQuaternion::from_rotation_matrix(&rotation),
    )
}
