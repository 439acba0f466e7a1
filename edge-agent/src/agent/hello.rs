//! The hello an edge opens its stream with: one builder for every robot, real or simulated, so
//! each field is filled in one place.

use asterism_proto::v1 as pb;

use crate::sim::scenario::Scenario;

/// Builds a [`pb::Hello`]: the robot's id, this build's version, its camera's mounting and a new
/// session; the rest as the robot declares it.
#[derive(Debug, Clone)]
pub struct HelloBuilder(pb::Hello);

impl HelloBuilder {
    /// The hello of `robot_id` with its camera `mounting`, in a new random session (odd, so never
    /// 0), declaring nothing else.
    pub fn new(robot_id: &str, mounting: pb::Mounting) -> Self {
        Self(pb::Hello {
            robot_id: robot_id.to_owned(),
            software_version: env!("CARGO_PKG_VERSION").to_owned(),
            camera: None,
            mounting: Some(mounting),
            session: rand::random::<u64>() | 1,
            bearing_errors: None,
            sent_time: None,
            motion_limits: None,
            ir_reach: None,
        })
    }

    /// The camera's size, model, focal lengths (px) and frame rate (Hz).
    pub fn camera(mut self, camera: pb::CameraSummary) -> Self {
        self.0.camera = Some(camera);
        self
    }

    /// The bearing errors the robot declares (calibration, rocking).
    pub fn bearing_errors(mut self, errors: pb::BearingErrors) -> Self {
        self.0.bearing_errors = Some(errors);
        self
    }

    /// The robot's own top speed and turn rate.
    pub fn motion_limits(mut self, limits: pb::MotionLimits) -> Self {
        self.0.motion_limits = Some(limits);
        self
    }

    /// The reach of its IR trigger, when the landmarks flash on it.
    pub fn ir_reach(mut self, reach: Option<pb::IrReach>) -> Self {
        self.0.ir_reach = reach;
        self
    }

    /// A given session id instead of a random one (a reproducible run); made odd, never 0.
    pub fn session(mut self, session: u64) -> Self {
        self.0.session = session | 1;
        self
    }

    /// The hello.
    pub fn build(self) -> pb::Hello {
        self.0
    }
}

impl super::SimAgent {
    /// The hello of this simulated robot of `scenario`: its camera, mounting, the bearing errors
    /// its mount declares and, when the landmarks flash on its trigger, the IR link's reach.
    pub fn hello(&self, robot_id: &str, scenario: &Scenario) -> pb::Hello {
        let c = &scenario.camera;
        let flash = &scenario.leds.flash;
        HelloBuilder::new(robot_id, asterism_proto::mounting_message(self.mounting()))
            .camera(pb::CameraSummary {
                width_px: c.width,
                height_px: c.height,
                distortion_model: format!("{:?}", c.model).to_lowercase(),
                fx_px: c.fx,
                fy_px: c.fy,
                frame_rate_hz: scenario.frame_rate_hz,
            })
            .bearing_errors(c.mount.declared_errors())
            .ir_reach(flash.synchronized.then(|| pb::IrReach {
                range_m: flash.ir_range_m,
                cone_half_angle_rad: flash.ir_cone_half_angle_deg.to_radians(),
            }))
            .build()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_hello_carries_what_was_declared_in_a_new_odd_session() {
        let mounting = pb::Mounting {
            camera_x: 0.1,
            ..Default::default()
        };
        let h = HelloBuilder::new("r-1", mounting)
            .motion_limits(pb::MotionLimits {
                max_speed_m_s: 2.0,
                max_turn_rate_rad_s: 0.0,
            })
            .build();
        assert_eq!(h.robot_id, "r-1");
        assert_eq!(h.software_version, env!("CARGO_PKG_VERSION"));
        assert_eq!(h.mounting, Some(mounting));
        assert_eq!(h.session % 2, 1);
        assert_eq!(h.motion_limits.map(|m| m.max_speed_m_s), Some(2.0));
        assert!(h.camera.is_none() && h.bearing_errors.is_none() && h.ir_reach.is_none());
        assert_eq!(
            HelloBuilder::new("r", pb::Mounting::default())
                .session(8)
                .build()
                .session,
            9
        );
    }
}
