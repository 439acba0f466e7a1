//! Tests of `locate`: hand-computed cases, synthetic ground truth, Monte-Carlo checks of the
//! covariances. Every random input comes from a fixed seed.

mod bearing;
mod calibration;
mod identify;
mod index;
mod large_map;
mod reach;
mod sim;
mod solver;
mod stray_light;
