//! The per-frame step of the agent: a frame and the odometry at its capture
//! time become one observation for the server — LED bearings in the base
//! frame with their colour names, and the cumulative wheel odometry.

mod odometry;
mod replay;
mod sim;

pub use odometry::{
    LIVE_HISTORY, LIVE_STALE_S, LiveOdometry, OdometrySource, parse_odometry_line, read_odometry,
};
pub use replay::{Next, OdomSample, RobotAgent, odometry_at};
pub use sim::{SimAgent, SimAgentError, SimFrame, calibrate_colours};

use asterism_proto::v1 as pb;
use nalgebra::Matrix3;

use crate::vision::LedBearing;

/// Numbers observations and stamps them.
#[derive(Debug, Clone)]
pub struct ObservationBuilder {
    seq: u64,
    /// Palette class names, by class index.
    colours: Vec<String>,
}

impl ObservationBuilder {
    /// A builder whose colour indices name `colours` (the detector palette's
    /// class names, which must be the map palette's names).
    pub fn new(colours: Vec<String>) -> Self {
        Self { seq: 0, colours }
    }

    /// The next observation: capture time in UNIX-epoch ns, cumulative
    /// odometry (x m, y m, θ rad) with its covariance, and the bearings.
    /// Bearings without a colour class (monochrome mode) are skipped: the
    /// server identifies landmarks by colour.
    pub fn build(
        &mut self,
        capture_ns: i64,
        odometry: [f64; 3],
        odometry_cov: &Matrix3<f64>,
        bearings: &[LedBearing],
    ) -> pb::Observation {
        self.seq += 1;
        let leds = bearings
            .iter()
            .filter_map(|b| {
                let colour = self.colours.get(usize::from(b.colour?))?.clone();
                Some(pb::LedDetection {
                    bearing_x: b.bearing.x,
                    bearing_y: b.bearing.y,
                    bearing_z: b.bearing.z,
                    colour,
                    area_px: b.area_px as f32,
                    sigma: b.sigma_rad,
                })
            })
            .collect();
        let c = odometry_cov;
        pb::Observation {
            seq: self.seq,
            capture_time: Some(prost_types::Timestamp {
                seconds: capture_ns.div_euclid(1_000_000_000),
                nanos: i32::try_from(capture_ns.rem_euclid(1_000_000_000)).unwrap_or(0),
            }),
            wheel_odometry: Some(pb::Odometry {
                x: odometry[0],
                y: odometry[1],
                theta: odometry[2],
                covariance: (0..3)
                    .flat_map(|i| (0..3).map(move |j| (i, j)))
                    .map(|(i, j)| 0.5 * (c[(i, j)] + c[(j, i)]))
                    .collect(),
            }),
            leds,
            visual_odometry: None,
            visual_odometry_stats: None,
        }
    }
}
