//! The edge agent's simulator: a scenario file describes a building's ceiling, its landmarks and lamps,
//! a camera and a robot; the simulator drives the robot, integrates its wheel odometry and renders what
//! its upward camera sees, with ground truth for every frame.
//!
//! # Conventions
//! - SI units: metres, radians, seconds. Times are seconds (f64) from the scenario's start.
//! - Map frame: x, y on the floor, z up, floor at z = 0. Robot base frame (REP-103): x forward, y left,
//!   z up, origin on the floor under the robot's centre. θ is CCW from the map's x axis, in (−π, π].
//! - Camera frame: x right, y down, z along the optical axis. For an untilted upward camera
//!   camera z = base +z, camera y = base −x (image top towards the robot's front), camera x = base +y;
//!   see `asterism_model::CameraMount` (and the `mount` module doc for why x is +y, not −y).
//! - Pixels: origin at the top-left pixel's centre, x right, y down.
//! - Radiometry: sources are DN per second of exposure at gain 1; see [`render`].
//!
//! # Modules
//! - [`scenario`]: the TOML scenario file, every field documented with unit, default and reason;
//!   example files in `src/sim/scenarios/` ([`scenarios`]).
//! - [`robot`]: differential-drive path following (truth). [`odometry`]: wheel odometry with errors.
//! - [`camera`]: the true camera model (plumb_bob / equidistant) as a `Projection`.
//! - [`mount`]: camera→base rotation and camera pose in the map.
//! - [`render`]: frames and their LED ground truth. [`world`]: the per-frame loop.

pub mod camera;
pub mod imu;
pub mod mount;
pub mod noise;
pub mod odometry;
pub mod pose;
pub mod render;
pub mod robot;
pub mod scenario;
pub mod world;

#[cfg(test)]
mod test_support;

/// The example scenario files, embedded so tests and demos need no paths.
pub mod scenarios {
    /// The paper's §4.4 run: three 2-LED SCLs more than 3 m apart, path A-B-C-B-A, wheelchair odometry.
    pub const ABCBA: &str = include_str!("scenarios/abcba.toml");
    /// A 5 × 5 grid of landmarks over a lab with the lamps on (the paper's Table 1 setting).
    pub const STATIC_LAB: &str = include_str!("scenarios/static-lab.toml");
    /// A lamp whose colour is close to an LED's, next to a landmark (the paper's Fig. 4).
    pub const SIMILAR_LAMP: &str = include_str!("scenarios/similar-lamp.toml");
    /// The optical-flow paper's laboratory route: right turn after 3.5 m, left after 5.7 m, three SCLs.
    pub const VO_LAB: &str = include_str!("scenarios/vo-lab.toml");
    /// The optical-flow paper's corridor with malfunctioning lights (blinking and dead tubes).
    pub const VO_CORRIDOR: &str = include_str!("scenarios/vo-corridor.toml");
    /// The place-recognition paper's three rooms and a control corridor under one ceiling.
    pub const PLACES: &str = include_str!("scenarios/places.toml");
    /// A 5.5 m high-bay roof, a fisheye on a turned and pitched mount, an AGV at 1.5 m/s, lamps
    /// beside landmarks.
    pub const HIGH_BAY: &str = include_str!("scenarios/high-bay.toml");
    /// A robot rocking strongly over a broken floor, with its wheels slipping.
    pub const ROUGH_FLOOR: &str = include_str!("scenarios/rough-floor.toml");
}
