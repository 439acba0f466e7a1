//! The camera's mounting: the camera→base rotation convention and the camera's pose in the map.
//!
//! Convention (an untilted upward camera): camera z = base +z (optical axis up), camera y (image down) =
//! base −x (so the image top points to the robot's front), camera x (image right) = base +y (the
//! robot's left). "Camera x = base −y" would make the frame left-handed (a reflection, not a rotation),
//! so with the image top towards the front, x follows from a right-handed frame. Looking up at the
//! ceiling the image is therefore mirrored compared with a plan view, as any upward photo is. The one
//! implementation of this convention is `asterism_model::CameraMount`.
//!
//! As a matrix, the nominal camera→base rotation is Rz(+90°): columns are the camera axes in the base
//! frame, x_c = (0, 1, 0), y_c = (−1, 0, 0), z_c = (0, 0, 1).

use super::scenario::Mount;
use asterism_model::Pose2;
use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Pose of the camera in the map (camera→map isometry) for a robot at `pose` whose body rocks by `rock`
/// = (roll, pitch) in rad about its floor contact point, with the camera mounted as `mount` says.
/// The base frame's origin is on the floor (z = 0) below the robot's centre.
pub fn camera_in_map(pose: &Pose2, mount: &Mount, rock: (f64, f64)) -> Isometry3<f64> {
    let body = Rotation3::from_euler_angles(rock.0, rock.1, pose.theta);
    let mount = mount.camera_mount();
    let position = Vector3::new(pose.x, pose.y, 0.0) + body * mount.offset_m;
    let rotation = body * mount.camera_to_base();
    Isometry3::from_parts(
        Translation3::from(position),
        UnitQuaternion::from_rotation_matrix(&rotation),
    )
}
