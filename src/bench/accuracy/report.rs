//! Per-run figures of the localization suites: error statistics for fixes, odometry and the
//! EKF, their consistency, the targets checked against them, and their tables (the whole report
//! and its JSON schema: [`super::summary`]).

use serde::Serialize;

use nalgebra::{Matrix3, Vector3};

use super::consistency::{ErrorVsCovariance, Nees};
use super::runner::{RobotTrace, Xyt};
use super::target::{Target, target};
use crate::bench::metrics::{ErrorStats, PoseErrors};

/// The figures of one experiment.
#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    /// Suite name.
    pub suite: String,
    /// Experiment name.
    pub name: String,
    /// Ceiling height, m.
    pub ceiling_height_m: f64,
    /// Robots (poses) run.
    pub robots: usize,
    /// Observations streamed.
    pub frames: usize,
    /// Observations with a landmark fix.
    pub fixes: usize,
    /// Landmark identifications.
    pub identified: usize,
    /// Identifications of a landmark that had no lit LED in the frame.
    pub misidentified: usize,
    /// Observations the server refused.
    pub refused: u64,
    /// Landmark fixes alone against the truth.
    pub fix: PoseErrors,
    /// Wheel odometry alone against the truth.
    pub odometry: PoseErrors,
    /// The server's EKF against the truth (from its first pose on).
    pub ekf: PoseErrors,
    /// The worst robot's odometry position error at its last frame, m.
    pub odometry_final_error_m: f64,
    /// NEES of the landmark fixes against the truth.
    pub fix_nees: Option<Nees>,
    /// NEES of the EKF pose against the truth.
    pub ekf_nees: Option<Nees>,
    /// The fixes' RMS position error against the RMS their covariances predict.
    pub fix_error_vs_covariance: Option<ErrorVsCovariance>,
    /// Relocalizations, summed over the robots (none of them is ever carried away).
    pub relocalizations: u64,
}

/// An estimate with its row-major covariance.
type WithCov = Option<(Xyt, [f64; 9])>;

/// The (estimate, covariance, truth) triples of one estimate of the frames.
fn triples<'a>(
    frames: impl Iterator<Item = &'a super::runner::FrameSample>,
    pick: fn(&super::runner::FrameSample) -> WithCov,
) -> Vec<(Vector3<f64>, Matrix3<f64>, Vector3<f64>)> {
    let v = |p: Xyt| Vector3::new(p.0, p.1, p.2);
    frames
        .filter_map(|f| {
            let (est, cov) = pick(f)?;
            Some((v(est), Matrix3::from_row_slice(&cov), v(f.truth)))
        })
        .collect()
}

impl RunReport {
    /// Statistics of the traces of one experiment.
    pub fn of(suite: &str, name: &str, height: f64, traces: &[RobotTrace]) -> Self {
        let frames = traces.iter().flat_map(|t| &t.frames);
        let pairs = |pick: fn(&super::runner::FrameSample) -> Option<Xyt>| {
            let (est, truth): (Vec<Xyt>, Vec<Xyt>) = frames
                .clone()
                .filter_map(|f| pick(f).map(|e| (e, f.truth)))
                .unzip();
            PoseErrors::between(&est, &truth)
        };
        let misidentified = frames
            .clone()
            .map(|f| {
                f.identified
                    .iter()
                    .filter(|id| !f.in_view.contains(id))
                    .count()
            })
            .sum();
        let final_error = traces
            .iter()
            .filter_map(|t| t.frames.last())
            .map(|f| (f.odometry.0 - f.truth.0).hypot(f.odometry.1 - f.truth.1))
            .fold(0.0, f64::max);
        Self {
            suite: suite.into(),
            name: name.into(),
            ceiling_height_m: height,
            robots: traces.len(),
            frames: frames.clone().count(),
            fixes: frames.clone().filter(|f| f.fix.is_some()).count(),
            identified: frames.clone().map(|f| f.identified.len()).sum(),
            misidentified,
            refused: traces.iter().map(|t| t.refused).sum(),
            fix: pairs(|f| f.fix),
            odometry: pairs(|f| Some(f.odometry)),
            ekf: pairs(|f| f.ekf),
            odometry_final_error_m: final_error,
            fix_nees: Nees::of(triples(frames.clone(), |f| f.fix.zip(f.fix_cov))),
            ekf_nees: Nees::of(triples(frames.clone(), |f| f.ekf.zip(f.ekf_cov))),
            fix_error_vs_covariance: ErrorVsCovariance::of(triples(frames.clone(), |f| {
                f.fix.zip(f.fix_cov)
            })),
            relocalizations: traces.iter().map(|t| t.relocalizations).sum(),
        }
    }
}

fn mean(s: &Option<ErrorStats>) -> f64 {
    s.as_ref().map_or(f64::NAN, |s| s.mean)
}

/// Checks the accuracy targets on the runs present.
pub fn targets(runs: &[RunReport]) -> Vec<Target> {
    let mut out = Vec::new();
    let find = |suite: &str, name: &str| runs.iter().find(|r| r.suite == suite && r.name == name);
    if let (Some(on), Some(off)) = (
        find("static-grid", "lamps-on"),
        find("static-grid", "lamps-off"),
    ) {
        for r in [on, off] {
            let (p, o) = (mean(&r.fix.position_m), mean(&r.fix.orientation_deg));
            let what = format!("fix mean error, {}", r.name);
            let measured = format!("{:.2} cm, {:.3}°", p * 100.0, o);
            out.push(target(
                "static-grid",
                &what,
                "≤ 1.0 cm and ≤ 0.3°",
                measured,
                p <= 0.01 && o <= 0.3,
            ));
        }
        let (a, b) = (mean(&on.fix.position_m), mean(&off.fix.position_m));
        let ratio = a.max(b) / a.min(b);
        let measured = format!(
            "{:.2} vs {:.2} cm ({:+.1} %)",
            a * 100.0,
            b * 100.0,
            (ratio - 1.0) * 100.0
        );
        out.push(target(
            "static-grid",
            "lamps on vs off",
            "within 10 %",
            measured,
            ratio <= 1.1,
        ));
    }
    out.extend(imu_targets(runs));
    // `ceiling-heights` has no ratio target: position error grows with the distance to the
    // ceiling for any angular error, so its targets are the consistency ones at each height
    // (`consistency_targets`, every run of the suite, and the fix error against its covariance).
    if let Some(r) = runs.iter().find(|r| r.suite == "abcba") {
        let rms = r.ekf.position_m.as_ref().map_or(f64::NAN, |s| s.rms);
        out.push(target(
            "abcba",
            "EKF RMS position error",
            "≤ 5 cm",
            format!("{:.2} cm", rms * 100.0),
            rms <= 0.05,
        ));
        let end = r.odometry_final_error_m;
        out.push(target(
            "abcba",
            "odometry alone, final error",
            "> 30 cm",
            format!("{:.1} cm", end * 100.0),
            end > 0.30,
        ));
    }
    out.extend(suite_targets(runs));
    out
}

/// The targets every suite has, once per suite in the order of its first run (a suite's runs
/// need not be adjacent: the calibration sweep alternates its two servers case by case): the
/// consistency targets, the fix error against its covariance where the suite has it, and no
/// misidentified landmark.
fn suite_targets(runs: &[RunReport]) -> Vec<Target> {
    let mut suites: Vec<&str> = Vec::new();
    for r in runs {
        if !suites.contains(&r.suite.as_str()) {
            suites.push(r.suite.as_str());
        }
    }
    let mut out = Vec::new();
    for suite in &suites {
        out.extend(consistency_targets(suite, runs));
        if FIX_ERROR_SUITES.contains(suite) {
            out.push(fix_error_target(suite, runs));
        }
    }
    for suite in suites {
        let n: usize = runs
            .iter()
            .filter(|r| r.suite == suite)
            .map(|r| r.misidentified)
            .sum();
        out.push(target(
            suite,
            "misidentified landmarks",
            "0",
            n.to_string(),
            n == 0,
        ));
    }
    out
}

/// The IMU's targets: the rough floor's fix error with it at most half of without it, and the
/// static grid's mean fix error with it ≤ 0.5 cm (the best published colour-LED figure is 0.54 cm).
fn imu_targets(runs: &[RunReport]) -> Vec<Target> {
    let find = |suite: &str, name: &str| runs.iter().find(|r| r.suite == suite && r.name == name);
    let mut out = Vec::new();
    if let (Some(without), Some(with)) = (
        find("rough-floor", "rocking-loop"),
        find("rough-floor", "rocking-loop-imu"),
    ) {
        let (a, b) = (mean(&without.fix.position_m), mean(&with.fix.position_m));
        out.push(target(
            "rough-floor",
            "fix mean error with the IMU against without",
            "≤ ×0.5",
            format!("{:.2} vs {:.2} cm (×{:.2})", b * 100.0, a * 100.0, b / a),
            b <= 0.5 * a,
        ));
    }
    for name in ["lamps-on-imu", "lamps-off-imu"] {
        if let Some(r) = find("static-grid", name) {
            let p = mean(&r.fix.position_m);
            out.push(target(
                "static-grid",
                &format!("fix mean error, {name}"),
                "≤ 0.5 cm",
                format!("{:.2} cm", p * 100.0),
                p <= 0.005,
            ));
        }
    }
    out
}

/// The suites with the target "fix error within 1.3× of what its covariance predicts".
const FIX_ERROR_SUITES: [&str; 5] = [
    "ceiling-heights",
    "high-bay",
    "rough-floor",
    super::calibration::SUITE,
    super::calibration::SUITE_SELF,
];
/// How far the fixes' RMS error may be from the RMS their covariances predict, either way.
const FIX_ERROR_FACTOR: f64 = 1.3;

/// The target "fix error within 1.3× of what its covariance predicts", in every run of `suite`: the
/// RMS position error of the fixes over `√(mean (P_xx + P_yy))` of their covariances
/// ([`ErrorVsCovariance`]) lies in `[1/1.3, 1.3]`. A run without fixes misses it.
fn fix_error_target(suite: &str, runs: &[RunReport]) -> Target {
    let runs: Vec<&RunReport> = runs.iter().filter(|r| r.suite == suite).collect();
    let measured = runs
        .iter()
        .map(|r| match r.fix_error_vs_covariance {
            Some(e) => format!(
                "{} ×{:.2} ({:.2} vs {:.2} cm)",
                r.name,
                e.ratio,
                e.rms_m * 100.0,
                e.predicted_m * 100.0
            ),
            None => format!("{} no fixes", r.name),
        })
        .collect::<Vec<_>>()
        .join("; ");
    let ok = runs.iter().all(|r| {
        r.fix_error_vs_covariance
            .is_some_and(|e| e.within(FIX_ERROR_FACTOR))
    });
    target(
        suite,
        "fix RMS error against the RMS its covariance predicts",
        "within 1.3× every run",
        measured,
        ok,
    )
}

/// The consistency targets of `suite`: the mean NEES of fixes and of the EKF inside the 95 % band
/// of every run, and no relocalization of these robots, which nobody moves (standing robots) or
/// carries away (moving ones: then every relocalization counts).
fn consistency_targets(suite: &str, runs: &[RunReport]) -> Vec<Target> {
    let runs: Vec<&RunReport> = runs.iter().filter(|r| r.suite == suite).collect();
    let mut out = Vec::new();
    for (what, pick) in [
        (
            "fix NEES inside its 95 % band",
            (|r: &RunReport| r.fix_nees) as fn(&RunReport) -> Option<Nees>,
        ),
        ("EKF NEES inside its 95 % band", |r: &RunReport| r.ekf_nees),
    ] {
        let all: Vec<(String, Nees)> = runs
            .iter()
            .filter_map(|r| pick(r).map(|n| (r.name.clone(), n)))
            .collect();
        if all.is_empty() {
            continue;
        }
        let measured = all
            .iter()
            .map(|(name, n)| format!("{name} {:.1} [{:.2}, {:.2}]", n.mean, n.band[0], n.band[1]))
            .collect::<Vec<_>>()
            .join("; ");
        let ok = all.iter().all(|(_, n)| n.consistent());
        out.push(target(suite, what, "every run", measured, ok));
    }
    let n: u64 = runs.iter().map(|r| r.relocalizations).sum();
    out.push(target(
        suite,
        "relocalizations of robots nobody moved",
        "0",
        n.to_string(),
        n == 0,
    ));
    out
}

fn cm(s: &Option<ErrorStats>, f: fn(&ErrorStats) -> f64) -> String {
    s.as_ref()
        .map_or("—".into(), |s| format!("{:.2}", f(s) * 100.0))
}

fn deg(s: &Option<ErrorStats>, f: fn(&ErrorStats) -> f64) -> String {
    s.as_ref().map_or("—".into(), |s| format!("{:.3}", f(s)))
}

/// The runs' error table and their consistency table, as Markdown (empty without runs).
pub fn runs_table(runs: &[RunReport]) -> String {
    let mut t = String::new();
    if !runs.is_empty() {
        t.push_str(
        "| suite | run | frames | fixes | misid. | fix mean / RMS / p95 / max (cm) | fix θ mean / RMS / max (°) | odometry mean / final (cm) | EKF mean / RMS / p95 / max (cm) | EKF θ mean / max (°) |\n|---|---|---:|---:|---:|---|---|---|---|---|\n",
    );
        for r in runs {
            let (f, fo, e, eo) = (
                &r.fix.position_m,
                &r.fix.orientation_deg,
                &r.ekf.position_m,
                &r.ekf.orientation_deg,
            );
            t.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} / {} / {} / {} | {} / {} / {} | {} / {:.1} | {} / {} / {} / {} | {} / {} |\n",
            r.suite, r.name, r.frames, r.fixes, r.misidentified,
            cm(f, |s| s.mean), cm(f, |s| s.rms), cm(f, |s| s.p95), cm(f, |s| s.max),
            deg(fo, |s| s.mean), deg(fo, |s| s.rms), deg(fo, |s| s.max),
            cm(&r.odometry.position_m, |s| s.mean), r.odometry_final_error_m * 100.0,
            cm(e, |s| s.mean), cm(e, |s| s.rms), cm(e, |s| s.p95), cm(e, |s| s.max),
            deg(eo, |s| s.mean), deg(eo, |s| s.max),
        ));
        }
    }
    if !runs.is_empty() {
        t.push('\n');
        t.push_str(&consistency_table(runs));
    }
    t
}

fn nees_cell(n: &Option<Nees>) -> String {
    n.map_or("—".into(), |n| {
        format!(
            "{:.2} [{:.2}, {:.2}] (n {})",
            n.mean, n.band[0], n.band[1], n.n
        )
    })
}

/// The covariances' honesty per run: mean NEES of fixes and EKF with their 95 % bands, and the
/// relocalizations.
fn consistency_table(runs: &[RunReport]) -> String {
    let mut t = String::from(
        "| suite | run | fix NEES mean [95 % band] | EKF NEES mean [95 % band] | fix RMS error / predicted (cm) | relocalizations |\n|---|---|---|---|---|---:|\n",
    );
    for r in runs {
        t.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} |\n",
            r.suite,
            r.name,
            nees_cell(&r.fix_nees),
            nees_cell(&r.ekf_nees),
            r.fix_error_vs_covariance.map_or("—".into(), |e| format!(
                "{:.2} / {:.2} (×{:.2})",
                e.rms_m * 100.0,
                e.predicted_m * 100.0,
                e.ratio
            )),
            r.relocalizations
        ));
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_suite_has_its_targets_once_though_its_runs_alternate_with_another_suites() {
        let runs: Vec<RunReport> = ["a", "b", "c"]
            .iter()
            .flat_map(|name| {
                [
                    RunReport::of("calibration", name, 2.8, &[]),
                    RunReport::of("calibration-self", name, 2.8, &[]),
                ]
            })
            .collect();
        let t = suite_targets(&runs);
        let misidentified: Vec<&str> = t
            .iter()
            .filter(|t| t.what == "misidentified landmarks")
            .map(|t| t.suite.as_str())
            .collect();
        assert_eq!(misidentified, ["calibration", "calibration-self"]);
        let fix_error = t
            .iter()
            .filter(|t| t.what.starts_with("fix RMS error"))
            .count();
        assert_eq!(fix_error, 2);
    }
}
