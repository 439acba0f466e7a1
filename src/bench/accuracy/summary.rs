//! The whole accuracy report: every suite's runs and targets, the printed table and the JSON
//! document (the localization runs' figures are [`super::report`]'s).
//!
//! # JSON schema (`--json FILE`)
//! ```text
//! { "machine": string, "command": string, "elapsed_s": number,
//!   "runs": [ { "suite", "name": string, "ceiling_height_m": number, "robots": int,
//!               "frames": int,            // observations streamed
//!               "fixes": int,             // observations that gave a landmark fix
//!               "identified": int,        // landmark identifications (ids × frames)
//!               "misidentified": int,     // identified ids with no lit LED in the frame
//!               "refused": int,           // observations the server refused
//!               "fix" | "odometry" | "ekf": {
//!                   "position_m":      { "n", "mean", "rms", "p95", "max" } | null,
//!                   "orientation_deg": { "n", "mean", "rms", "p95", "max" } | null },
//!               "odometry_final_error_m": number,  // worst robot's last frame
//!               "fix_nees" | "ekf_nees": { "n", "mean", "band": [low, high] } | null,
//!               "fix_error_vs_covariance":         // RMS fix error against √(mean P_xx + P_yy)
//!                   { "n", "rms_m", "predicted_m", "ratio" } | null,
//!               "relocalizations": int } ],        // nobody carries these robots away
//!   "targets": [ { "suite", "what", "target", "measured": string, "passed": bool } ] }
//! ```

use serde::Serialize;

use super::report::{self, RunReport};
use super::target::Target;
use super::{places, places_report, self_calibration, survey, vo};

/// The whole report.
#[derive(Debug, Clone, Serialize)]
pub struct AccuracyReport {
    /// CPU and cores.
    pub machine: String,
    /// The command line that produced it.
    pub command: String,
    /// Wall time of the whole run, s.
    pub elapsed_s: f64,
    /// Every experiment.
    pub runs: Vec<RunReport>,
    /// The targets of the suites that ran.
    pub targets: Vec<Target>,
    /// The `vo-corridor` suite, when it ran.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub vo: Vec<vo::VoRunReport>,
    /// The `places` suite, when it ran.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub places: Vec<places::PlacesRunReport>,
    /// Place-recognition query time against the number of places, when the suite ran.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub place_queries: Vec<places::QueryTiming>,
    /// The `survey` suite, when it ran.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub survey: Vec<survey::SurveyRunReport>,
    /// The `self-calibration` suite, when it ran.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub self_calibration: Vec<self_calibration::SelfCalibrationRun>,
}

/// The table as Markdown (printed, and pasted into docs/benchmarks.md).
pub fn table(report: &AccuracyReport) -> String {
    let mut t = report::runs_table(&report.runs);
    if !report.vo.is_empty() {
        t.push('\n');
        t.push_str(&vo::table(&report.vo));
    }
    if !report.places.is_empty() {
        t.push('\n');
        t.push_str(&places_report::table(&report.places, &report.place_queries));
    }
    if !report.survey.is_empty() {
        t.push('\n');
        t.push_str(&survey::table(&report.survey));
    }
    if !report.self_calibration.is_empty() {
        t.push_str(&self_calibration::table(&report.self_calibration));
    }
    t.push_str("\n| suite | target | goal | measured | met |\n|---|---|---|---|---|\n");
    for g in &report.targets {
        let met = if g.passed { "yes" } else { "**missed**" };
        t.push_str(&format!(
            "| {} | {} | {} | {} | {met} |\n",
            g.suite, g.what, g.target, g.measured
        ));
    }
    t
}
