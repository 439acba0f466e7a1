//! Helpers of the simulator's tests: an ideal pinhole camera, the example scenarios, a dark test
//! scenario, and a robot driven to the end of its path.

use crate::sim::odometry::WheelOdometry;
use crate::sim::robot::{Phase, RobotSim};
use crate::sim::scenario::Scenario;
use crate::vision::Projection;
use asterism_model::Pose2;
use asterism_model::map::{Landmark, Led, MapDocument};
use nalgebra::{Vector2, Vector3};
use std::path::Path;

/// An ideal pinhole camera for tests: focal `f` (px), principal point (cx, cy), size w × h.
pub(crate) struct Pinhole {
    pub f: f64,
    pub cx: f64,
    pub cy: f64,
    pub w: u32,
    pub h: u32,
}

impl Pinhole {
    pub fn vga() -> Self {
        Self {
            f: 400.0,
            cx: 319.5,
            cy: 239.5,
            w: 640,
            h: 480,
        }
    }
}

impl Projection for Pinhole {
    fn project(&self, ray: &Vector3<f64>) -> Option<Vector2<f64>> {
        (ray.z > 0.0).then(|| {
            Vector2::new(
                self.f * ray.x / ray.z + self.cx,
                self.f * ray.y / ray.z + self.cy,
            )
        })
    }
    fn unproject(&self, p: &Vector2<f64>) -> Option<Vector3<f64>> {
        Some(Vector3::new(
            (p.x - self.cx) / self.f,
            (p.y - self.cy) / self.f,
            1.0,
        ))
    }
    fn size(&self) -> (u32, u32) {
        (self.w, self.h)
    }
}

/// Parses one of the embedded example scenarios.
pub(crate) fn example(text: &str) -> Scenario {
    Scenario::parse(text, Path::new(".")).expect("example scenario parses")
}

/// A dark, noiseless, still scenario with one landmark whose LEDs are at `leds` (m, map frame).
pub(crate) fn dark_scenario(leds: &[[f64; 3]]) -> Scenario {
    let mut s = Scenario::default();
    s.lighting.ambient_on_dn_per_s = 0.0;
    s.camera.noise = false;
    s.camera.mount.offset_m = [0.0, 0.0, 0.0];
    s.camera.mount.tilt_sigma_rad = 0.0;
    s.map.survey_sigma_m = 0.0;
    s.map_document = MapDocument {
        id: "t".into(),
        name: "test".into(),
        palette: vec!["red".into()],
        max_led_spread_m: 1.0,
        survey_sigma_m: None,
        landmarks: vec![Landmark {
            id: "scl-t".into(),
            leds: leds
                .iter()
                .map(|p| Led {
                    colour: "red".into(),
                    x: p[0],
                    y: p[1],
                    z: p[2],
                })
                .collect(),
        }],
    };
    s
}

/// Runs a robot to the end of its path, feeding `odo`; returns the pose after every step.
pub(crate) fn drive(
    robot: &mut RobotSim,
    mut odo: Option<&mut WheelOdometry>,
    max_s: f64,
) -> Vec<Pose2> {
    let mut poses = Vec::new();
    while robot.phase() != Phase::Finished && robot.time_s() < max_s {
        let (ds, dth) = robot.step();
        if let Some(o) = odo.as_deref_mut() {
            o.update(ds, dth);
        }
        poses.push(robot.pose());
    }
    poses
}
