//! The `calibration` suite: a robot drives the static lab's rows while its camera is described
//! wrongly, swept over the error sources a real site has — the size of the calibration error, the
//! lens model, the mount's yaw and pitch and the ceiling height — each case on a server that uses
//! the edge's calibration as it is (suite `calibration`) and on one that learns the camera's tilt
//! (`calibration-self`, `filter.self_calibration = true`), in the same run.
//!
//! What it guards: a landmark fix's error stays within what its covariance predicts in every case
//! (the calibration error is the largest error source a fix's solver does not see, so a covariance
//! that forgets it, or a correction that makes it worse, shows here first), and learning the tilt
//! never makes the fixes worse than not learning it.
//!
//! The cases: `pinhole` is the lab's camera (f = 400 px, mild barrel distortion), `fisheye` a
//! wide equidistant lens (f = 240 px, 153° across); `level` the lab's upright mount, `turned` the
//! sensor turned a quarter turn and pitched 2°; `low` the lab's 2.8 m ceiling, `high` a 5.5 m
//! roof (the LEDs made for the distance, as in `high-bay`); `x1` the simulator's default
//! calibration residual (0.2 % focal length, (0.5, −0.4) px principal point, 1 mrad mount tilt per
//! axis), `x2` twice that in every term, which the robot declares (`calibration_sigma`, 6 mrad
//! instead of the server's 3 mrad). Every case runs again as `…-imu` with the robot's IMU
//! levelling its bearings, so the rocking is out of what the tilt is learned from.

use std::path::Path;

use asterism_edge::sim::scenario::{CalibrationError, DistortionModel, Scenario};
use asterism_edge::sim::scenarios;

use super::experiments::{Experiment, at_height, with_imu};
use super::report::RunReport;
use super::target::{Target, target};

/// The suite of the server that does not learn the tilt.
pub const SUITE: &str = "calibration";
/// The same cases on a server that learns the camera's tilt.
pub const SUITE_SELF: &str = "calibration-self";
/// Frames per case unless `--frames` says otherwise (20 s at 30 Hz).
pub const DEFAULT_FRAMES: usize = 600;
/// How much worse learning the tilt may leave the mean fix error of a case (noise between two
/// runs of the same frames on different servers is far below this).
const SELF_CALIBRATION_SLACK: f64 = 1.05;

/// One point of the sweep.
#[derive(Debug, Clone, Copy)]
struct Case {
    fisheye: bool,
    turned: bool,
    high: bool,
    doubled: bool,
}

impl Case {
    fn name(&self) -> String {
        format!(
            "{}-{}-{}-{}",
            if self.fisheye { "fisheye" } else { "pinhole" },
            if self.turned { "turned" } else { "level" },
            if self.high { "high" } else { "low" },
            if self.doubled { "x2" } else { "x1" },
        )
    }

    /// The scenario of the case: the lab's rows driven once, capped at `frames`.
    fn scenario(&self, frames: usize) -> anyhow::Result<Scenario> {
        let mut s = Scenario::parse(scenarios::STATIC_LAB, Path::new("."))?;
        s.robot.start = [0.3, 0.6, 0.0];
        s.robot.waypoints = vec![[5.7, 0.6], [5.7, 3.0], [0.3, 3.0], [0.3, 5.4], [5.7, 5.4]];
        s.duration_s = (frames as f64 - 0.5) / s.frame_rate_hz;
        if self.fisheye {
            s.camera.model = DistortionModel::Equidistant;
            s.camera.fx = 240.0;
            s.camera.fy = 240.0;
            s.camera.distortion = vec![0.02, -0.01, 0.0, 0.0];
        }
        if self.turned {
            s.camera.mount.yaw_rad = std::f64::consts::FRAC_PI_2;
            s.camera.mount.pitch_rad = 0.035;
        }
        if self.high {
            at_height(&mut s, 5.5);
            // Landmarks built for a high roof, as in `high-bay`: they stay above the detector's
            // floor 5 m away, and their IR link reaches the robot.
            s.leds.radiance_dn_per_s = 50_000.0;
            s.leds.diameter_m = 0.05;
            s.leds.flash.ir_range_m = 10.0;
        }
        if self.doubled {
            let d = CalibrationError::default();
            s.camera.calibration_error = CalibrationError {
                focal_fraction: 2.0 * d.focal_fraction,
                principal_px: d.principal_px.map(|v| 2.0 * v),
                mount_tilt_rad: d.mount_tilt_rad.map(|v| 2.0 * v),
            };
            s.camera.mount.declared_calibration_sigma_rad = 0.006;
        }
        Ok(s)
    }
}

/// Every case of the sweep, without and with the IMU, on a server that does not learn the tilt
/// and on one that does.
pub fn suite(frames: Option<usize>) -> anyhow::Result<Vec<Experiment>> {
    let frames = frames.unwrap_or(DEFAULT_FRAMES);
    let mut out = Vec::new();
    for i in 0..16u8 {
        let case = Case {
            fisheye: i & 1 != 0,
            turned: i & 2 != 0,
            high: i & 4 != 0,
            doubled: i & 8 != 0,
        };
        let s = case.scenario(frames)?;
        for (suite, learn) in [(SUITE, Some(false)), (SUITE_SELF, Some(true))] {
            let e = Experiment {
                suite: suite.into(),
                name: case.name(),
                ceiling_height_m: s.ceiling.default_height_m,
                scenario: s.clone(),
                starts: Vec::new(),
                plot_trajectory: false,
                served_map: None,
                self_calibration: learn,
                bias_considered: None,
            };
            out.push(with_imu(&e));
            out.push(e);
        }
    }
    Ok(out)
}

/// The suite's own target: in every case, the mean fix error with the tilt learned is at most
/// 5 % above that of the server that does not learn it. (The fix error against its covariance,
/// the NEES and the misidentifications are checked for both suites by
/// [`super::report::targets`].)
pub fn targets(runs: &[RunReport]) -> Vec<Target> {
    let mean = |r: &RunReport| r.fix.position_m.as_ref().map_or(f64::NAN, |s| s.mean);
    let pairs: Vec<(&RunReport, &RunReport)> = runs
        .iter()
        .filter(|r| r.suite == SUITE)
        .filter_map(|base| {
            runs.iter()
                .find(|r| r.suite == SUITE_SELF && r.name == base.name)
                .map(|learned| (base, learned))
        })
        .collect();
    if pairs.is_empty() {
        return Vec::new();
    }
    let worst = pairs
        .iter()
        .map(|(b, l)| (b.name.as_str(), mean(l) / mean(b)))
        .fold(
            ("", f64::NEG_INFINITY),
            |w, p| if p.1 > w.1 { p } else { w },
        );
    let ok = pairs
        .iter()
        .all(|(b, l)| mean(l) <= SELF_CALIBRATION_SLACK * mean(b));
    vec![target(
        SUITE_SELF,
        "mean fix error learning the tilt against not learning it",
        "≤ ×1.05 every case",
        format!("worst ×{:.2} ({})", worst.1, worst.0),
        ok,
    )]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sweep_covers_every_combination_with_and_without_the_imu_on_both_servers() {
        let all = suite(Some(10)).unwrap();
        assert_eq!(all.len(), 64);
        let names: std::collections::BTreeSet<&str> = all.iter().map(|e| e.name.as_str()).collect();
        assert_eq!(names.len(), 32);
        let levelled = all.iter().filter(|e| e.scenario.imu.is_some()).count();
        assert_eq!(levelled, 32);
        assert!(
            all.iter()
                .all(|e| e.name.ends_with("-imu") == e.scenario.imu.is_some())
        );
        let high = all
            .iter()
            .find(|e| e.name == "fisheye-turned-high-x2")
            .unwrap();
        assert_eq!(high.scenario.ceiling.default_height_m, 5.5);
        assert_eq!(high.scenario.camera.model, DistortionModel::Equidistant);
        assert_eq!(high.scenario.camera.calibration_error.focal_fraction, 0.004);
        assert_eq!(
            high.scenario.camera.mount.declared_calibration_sigma_rad,
            0.006
        );
        // Ten frames at 30 Hz.
        assert!((high.scenario.duration_s - 9.5 / 30.0).abs() < 1e-12);
        let learned = all
            .iter()
            .filter(|e| e.self_calibration == Some(true))
            .count();
        assert_eq!(learned, 32);
        let fixed = all
            .iter()
            .filter(|e| e.self_calibration == Some(false))
            .count();
        assert_eq!(fixed, 32, "the peer never follows the server's default");
    }
}
