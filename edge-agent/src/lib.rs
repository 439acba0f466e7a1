//! `asterism-edge`: the robot side of Asterism. It drives the synchronized
//! infrared trigger and the upward camera, turns frames into calibrated LED
//! bearings, and streams them with odometry to `asterism-server`.
//!
//! Layout by domain:
//! - [`trigger`]: the IR handshake — a simulated IR world and a trigger
//!   controller on a serial port (its protocol and an emulator).
//! - [`camera`]: frame sources — a folder of recorded PNG/JPEG frames, and a
//!   Video4Linux device behind the `v4l` feature.
//! - [`vision`]: pure code from pixels on — camera geometry, LED detection and
//!   bearings, ceiling visual odometry, visual words.
//! - [`agent`]: frames and odometry to observations, for a real robot
//!   ([`agent::RobotAgent`]) and a simulated one ([`agent::SimAgent`]).
//! - [`link`]: the stream to the server with its replay buffer.
//! - [`pose_out`]: the robot's own pose at its odometry's rate — the server's pose as a
//!   `map → odom` correction composed with the odometry, through link loss — and its sinks
//!   (UDP JSON).
//! - [`sim`]: the simulator — scenario files, robot and odometry models, the
//!   frame renderer.
//! - [`config`]: a robot's `edge.toml`; [`cli`]: the `asterism-edge` commands.
//!
//! Tests: a module's unit tests are its child module `tests` — inline at the
//! end of the file when short, otherwise the file `<module>/tests.rs`, and
//! the folder `<module>/tests/` (`mod.rs` and one file per topic) only when
//! one module's tests need several files. Fixtures sit next to the tests that
//! read them (`testdata/`). Integration tests are in `edge-agent/tests/`.

pub mod agent;
pub mod camera;
pub mod cli;
pub mod config;
#[cfg(test)]
mod fuzzing;
pub mod link;
pub mod pose_out;
pub mod sim;
pub mod trigger;
pub mod vision;
