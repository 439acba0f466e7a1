//! One checked target of an accuracy run: what is measured, the goal, the figure, met or missed.

use serde::Serialize;

/// One accuracy target, checked.
#[derive(Debug, Clone, Serialize)]
pub struct Target {
    /// Suite it belongs to.
    pub suite: String,
    /// What is measured.
    pub what: String,
    /// The target, in words.
    pub target: String,
    /// The measured figure.
    pub measured: String,
    /// Whether it was met.
    pub passed: bool,
}

/// A target from its parts.
pub fn target(suite: &str, what: &str, goal: &str, measured: String, passed: bool) -> Target {
    Target {
        suite: suite.into(),
        what: what.into(),
        target: goal.into(),
        measured,
        passed,
    }
}
