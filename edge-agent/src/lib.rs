//! `asterism-edge`: the robot side of Asterism. It drives the synchronized
//! infrared trigger and the upward camera, turns frames into calibrated LED
//! bearings, and streams them with odometry to `asterism-server`.
//!
//! Layout by domain: `agent` (frames and odometry to observations),
//! `camera` (frame sources: recorded image sequences), `trigger` (the IR handshake: simulated and serial),
//! `vision` (camera calibration, LED detection, bearings; pure code), `link`
//! (the stream to the server with its replay buffer), `sim` (scenario files,
//! robot and odometry models, the frame renderer).

pub mod agent;
pub mod camera;
pub mod cli;
pub mod config;
pub mod link;
pub mod sim;
pub mod trigger;
pub mod vision;
