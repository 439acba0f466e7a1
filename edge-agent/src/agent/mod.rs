//! The per-frame step of the agent: a frame and the odometry at its capture
//! time become one observation for the server — LED bearings in the base
//! frame with their colour names, and the cumulative wheel and/or visual
//! odometry.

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
use crate::vision::vo::{VoPose, VoStats};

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

    /// The next observation: capture time in UNIX-epoch ns, the cumulative
    /// wheel odometry (x m, y m, θ rad) with its covariance and/or the visual
    /// odometry with its step statistics, and the bearings. Bearings without a
    /// colour class (monochrome mode) are skipped: the server identifies
    /// landmarks by colour.
    pub fn build(
        &mut self,
        capture_ns: i64,
        wheels: Option<([f64; 3], &Matrix3<f64>)>,
        visual: Option<&(VoPose, VoStats)>,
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
        pb::Observation {
            seq: self.seq,
            capture_time: Some(prost_types::Timestamp {
                seconds: capture_ns.div_euclid(1_000_000_000),
                nanos: i32::try_from(capture_ns.rem_euclid(1_000_000_000)).unwrap_or(0),
            }),
            wheel_odometry: wheels.map(|(p, c)| odometry(p, c)),
            leds,
            visual_odometry: visual.map(|(v, _)| odometry([v.pose.x, v.pose.y, v.pose.z], &v.cov)),
            visual_odometry_stats: visual.map(|(_, s)| pb::VisualOdometryStats {
                tracked: u32::try_from(s.tracked).unwrap_or(u32::MAX),
                inliers: u32::try_from(s.inliers).unwrap_or(u32::MAX),
                rms_residual_m: s.rms_residual_m,
                ceiling_height_m: s.ceiling_height_m,
                degraded: s.degraded,
            }),
            words: None,
        }
    }
}

/// A cumulative odometry pose for the wire, its covariance symmetrized.
fn odometry(pose: [f64; 3], c: &Matrix3<f64>) -> pb::Odometry {
    pb::Odometry {
        x: pose[0],
        y: pose[1],
        theta: pose[2],
        covariance: (0..3)
            .flat_map(|i| (0..3).map(move |j| (i, j)))
            .map(|(i, j)| 0.5 * (c[(i, j)] + c[(j, i)]))
            .collect(),
    }
}

/// Which odometry a robot streams (`[odometry] mode` in `edge.toml`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum OdometryMode {
    /// The robot's wheel odometry only.
    #[default]
    Wheels,
    /// Ceiling visual odometry only (no encoders needed).
    Visual,
    /// Both: the server predicts with the wheels and fuses the visual increment.
    Both,
}

impl OdometryMode {
    /// Whether wheel odometry is streamed.
    pub fn wheels(self) -> bool {
        matches!(self, OdometryMode::Wheels | OdometryMode::Both)
    }

    /// Whether visual odometry is streamed.
    pub fn visual(self) -> bool {
        matches!(self, OdometryMode::Visual | OdometryMode::Both)
    }
}
