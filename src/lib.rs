//! Asterism's top-level package: the demo (a server with simulated robots),
//! the synthetic robot it drives, and a minimal edge-link client. Its `tests/`
//! hold the end-to-end tests against a real server.

pub mod demo;
pub mod link;
pub mod synth;
