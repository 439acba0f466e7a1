//! The simulator's true camera: the scenario's `[camera]` section as the
//! vision module's [`CameraModel`] (pinhole, plumb_bob or equidistant), so the
//! renderer projects through exactly the model the detector undistorts with.
//! Pixels: origin at the top-left pixel's centre, x right, y down.

use super::scenario::{Camera, DistortionModel};
use crate::vision::{CalibError, CameraModel};

/// Builds the camera model of a scenario's camera.
pub fn camera_model(camera: &Camera) -> Result<CameraModel, CalibError> {
    let mut d = [0.0; 5];
    for (slot, v) in d.iter_mut().zip(&camera.distortion) {
        *slot = *v;
    }
    let (w, h) = (camera.width, camera.height);
    let (fx, fy, cx, cy) = (camera.fx, camera.fy, camera.cx, camera.cy);
    match camera.model {
        DistortionModel::Pinhole => CameraModel::pinhole(w, h, fx, fy, cx, cy),
        DistortionModel::PlumbBob => CameraModel::from_plumb_bob(w, h, fx, fy, cx, cy, d),
        DistortionModel::Equidistant => {
            CameraModel::from_equidistant(w, h, fx, fy, cx, cy, [d[0], d[1], d[2], d[3]])
        }
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector2;

    use super::*;
    use crate::vision::Projection;

    #[test]
    fn project_unproject_round_trip_for_every_model() {
        for (model, d) in [
            (DistortionModel::Pinhole, vec![]),
            (
                DistortionModel::PlumbBob,
                vec![-0.05, 0.01, 0.001, -0.0005, 0.0],
            ),
            (DistortionModel::Equidistant, vec![0.02, -0.01, 0.0, 0.0]),
        ] {
            let cam = camera_model(&Camera {
                model,
                distortion: d,
                ..Camera::default()
            })
            .expect("valid camera");
            for px in [[0.0, 0.0], [319.5, 239.5], [600.0, 50.0], [639.0, 479.0]] {
                let p = Vector2::new(px[0], px[1]);
                let ray = cam.unproject(&p).expect("unproject");
                let back = cam.project(&(ray * 3.0)).expect("project");
                assert!((back - p).norm() < 1e-6, "{model:?} {p:?} -> {back:?}");
            }
        }
    }
}
