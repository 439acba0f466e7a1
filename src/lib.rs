//! Asterism's top-level package: the demo (a server with simulated robots
//! from the edge agent's simulator), a render-free synthetic robot and a
//! minimal edge-link client for the server's tests. Its `tests/` hold the
//! end-to-end tests against a real server.

pub mod bench;
pub mod demo;
pub mod link;
pub mod synth;
