//! Ceiling visual odometry, after the optical-flow paper (Rusdinar & Kim 2013): Harris
//! [`corners`], pyramidal Lucas–Kanade [`flow`], the robot's [`motion`] from the tracked points on
//! the ceiling plane (and the paper's three-ROI method, for comparison), and the cumulative
//! [`VisualOdometry`] of [`vo`] that ties them together frame by frame.

pub mod corners;
pub mod flow;
pub mod motion;
pub mod vo;

pub use vo::{VisualOdometry, VoParams, VoPose, VoStats};
