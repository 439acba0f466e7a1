//! The `self-calibration` suite: one robot of the static lab first drives its three rows (about a
//! minute, localizing on the lab's map as usual, while the server learns its camera's tilt from
//! its own fixes), then stands at the static grid's 25 poses (51 frames each) as the same robot.
//! The grid's fix error is compared with the same protocol on a server whose self-calibration is
//! off (the peer), lamps off and on, under the scenario's error sources (0.2 % focal length,
//! 0.5 px principal point, 1 mrad mount tilt per axis, 0.1° rocking, 2 mm survey). A last run
//! keeps only the mount tilt, so the learned tilt can be held against the truth (the correction
//! that undoes a mount believed `e` too far is −e), after one pass and after three. The lamps-off
//! and lamps-on runs are repeated as `…-imu` with the robot's IMU levelling its bearings (the
//! simulator's default IMU), which takes the rocking out of what the tilt is learned from.

use std::path::Path;

use anyhow::Context;
use asterism_edge::agent::calibrate_colours;
use asterism_edge::sim::scenario::Scenario;
use asterism_edge::sim::scenarios;
use serde::Serialize;
use serde_json::Value;

use super::experiments::{add_imu, grid_starts};
use super::report::RunReport;
use super::runner::{RobotTrace, stream_robot};
use super::target::{Target, target};
use crate::bench::fleet::register;
use crate::bench::server::BenchServer;

/// One run of the suite.
#[derive(Debug, Clone, Serialize)]
pub struct SelfCalibrationRun {
    /// `lamps off`, `lamps on`, `mount tilt only`, with or without self-calibration; `…-imu` with
    /// the IMU levelling the bearings.
    pub name: String,
    /// Whether the server learned the tilt.
    pub self_calibration: bool,
    /// Passes over the lab's three rows before the grid.
    pub drive_passes: usize,
    /// Frames of the drive before the grid.
    pub drive_frames: usize,
    /// Fixes over the grid.
    pub grid_fixes: usize,
    /// Mean and 95th-percentile fix position error over the grid, m.
    pub fix_mean_m: f64,
    pub fix_p95_m: f64,
    /// The learned correction (roll, pitch) after the grid, degrees, with its 1-σ.
    pub tilt_deg: Option<[f64; 2]>,
    pub tilt_sigma_deg: Option<[f64; 2]>,
    /// Frames the learned tilt rests on.
    pub tilt_frames: Option<u64>,
    /// The correction that undoes the scenario's mount error, degrees (mount-only run).
    pub true_tilt_deg: Option<[f64; 2]>,
}

/// The lab of one run.
#[derive(Debug, Clone, Copy)]
struct Lab {
    lamps_on: bool,
    /// Only the mount tilt of the scenario's calibration errors.
    mount_only: bool,
    /// The IMU levels the bearings.
    imu: bool,
}

impl Lab {
    /// The scenario: lamps as given, the errors as in the scenario or only the mount tilt, the
    /// IMU or not.
    fn scenario(self) -> anyhow::Result<Scenario> {
        let mut s = Scenario::parse(scenarios::STATIC_LAB, Path::new("."))?;
        s.lighting.lamps_on = self.lamps_on;
        if self.mount_only {
            s.camera.calibration_error.focal_fraction = 0.0;
            s.camera.calibration_error.principal_px = [0.0, 0.0];
        }
        if self.imu {
            add_imu(&mut s);
        }
        Ok(s)
    }

    /// The run's name.
    fn name(self) -> String {
        let base = match (self.lamps_on, self.mount_only) {
            (_, true) => "mount tilt only",
            (true, _) => "lamps on",
            (false, _) => "lamps off",
        };
        if self.imu {
            format!("{base}-imu")
        } else {
            base.into()
        }
    }
}

/// Runs the suite.
pub async fn run() -> anyhow::Result<Vec<SelfCalibrationRun>> {
    let mut out = Vec::new();
    let lab = |lamps_on, mount_only, imu| Lab {
        lamps_on,
        mount_only,
        imu,
    };
    for (lab, on, passes) in [
        (lab(false, false, false), true, 1),
        (lab(false, false, false), false, 1),
        (lab(true, false, false), true, 1),
        (lab(true, false, false), false, 1),
        (lab(false, true, false), true, 1),
        (lab(false, true, false), true, 3),
        (lab(false, false, true), true, 1),
        (lab(false, false, true), false, 1),
        (lab(true, false, true), true, 1),
        (lab(true, false, true), false, 1),
    ] {
        out.push(run_one(lab, on, passes).await?);
    }
    Ok(out)
}

async fn run_one(
    lab: Lab,
    self_calibration: bool,
    passes: usize,
) -> anyhow::Result<SelfCalibrationRun> {
    let s = lab.scenario()?;
    let server = BenchServer::start_with(|c| c.filter.self_calibration = self_calibration).await?;
    let api = format!("http://{}/v1", server.http);
    let token = register(&api, &server.admin_key, &s.map_document, 1)
        .await?
        .remove(0);
    let palette = calibrate_colours(&s)?;
    let hidden = indicatif::ProgressBar::hidden();
    let mut drive = s.clone();
    drive.robot.start = [0.3, 0.6, 0.0];
    drive.robot.waypoints = vec![[5.7, 0.6], [5.7, 3.0], [0.3, 3.0], [0.3, 5.4], [5.7, 5.4]];
    drive.duration_s = 0.0;
    let mut drive_frames = 0;
    for pass in 0..passes {
        drive.seed = s.seed.wrapping_add(1_000_003 * pass as u64);
        let driven = stream_robot(&server, &token, "robot-0", &drive, &palette, &hidden).await?;
        drive_frames += driven.frames.len();
    }
    let mut traces: Vec<RobotTrace> = Vec::new();
    for (i, start) in grid_starts(5).into_iter().enumerate() {
        let mut pose = s.clone();
        pose.robot.start = start;
        pose.seed = s.seed.wrapping_add(i as u64 * 7919);
        traces.push(stream_robot(&server, &token, "robot-0", &pose, &palette, &hidden).await?);
    }
    let robot = robot_view(&api, &server.admin_key).await?;
    server.stop().await?;
    let report = RunReport::of(
        "self-calibration",
        "grid",
        s.ceiling.default_height_m,
        &traces,
    );
    let fix = report
        .fix
        .position_m
        .as_ref()
        .context("the grid made no fix")?;
    let tilt = &robot["camera_tilt"];
    let pair = |v: &Value| Some([v[0].as_f64()?, v[1].as_f64()?]);
    let e = s.camera.calibration_error.mount_tilt_rad;
    Ok(SelfCalibrationRun {
        name: lab.name(),
        self_calibration,
        drive_passes: passes,
        drive_frames,
        grid_fixes: report.fixes,
        fix_mean_m: fix.mean,
        fix_p95_m: fix.p95,
        tilt_deg: tilt["roll_deg"]
            .as_f64()
            .zip(tilt["pitch_deg"].as_f64())
            .map(|(r, p)| [r, p]),
        tilt_sigma_deg: pair(&tilt["sigma_deg"]),
        tilt_frames: tilt["frames"].as_u64(),
        true_tilt_deg: lab
            .mount_only
            .then(|| [-e[0].to_degrees(), -e[1].to_degrees()]),
    })
}

/// `GET /v1/robots/robot-0`.
async fn robot_view(api: &str, key: &str) -> anyhow::Result<Value> {
    let res = reqwest::Client::new()
        .get(format!("{api}/robots/robot-0"))
        .bearer_auth(key)
        .send()
        .await?;
    anyhow::ensure!(res.status().is_success(), "robot-0: {}", res.status());
    Ok(res.json().await?)
}

/// The suite's table.
pub fn table(runs: &[SelfCalibrationRun]) -> String {
    let mut t = String::from(
        "\nself-calibration: a drive of the lab's three rows, then the static grid as the same robot\n\
         | run | self-calibration | drive passes (frames) | grid fixes | fix mean / p95 (cm) | learned tilt roll, pitch (°) | σ (°) | counted frames | true (°) |\n\
         |---|---|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    let deg = |v: Option<[f64; 2]>| v.map_or("—".into(), |[a, b]| format!("{a:.4}, {b:.4}"));
    for r in runs {
        t.push_str(&format!(
            "| {} | {} | {} ({}) | {} | {:.2} / {:.2} | {} | {} | {} | {} |\n",
            r.name,
            if r.self_calibration { "on" } else { "off" },
            r.drive_passes,
            r.drive_frames,
            r.grid_fixes,
            r.fix_mean_m * 100.0,
            r.fix_p95_m * 100.0,
            deg(r.tilt_deg),
            deg(r.tilt_sigma_deg),
            r.tilt_frames.map_or("—".into(), |f| f.to_string()),
            deg(r.true_tilt_deg),
        ));
    }
    t
}

/// The suite's targets: the grid's mean fix error with self-calibration, against the peer, and the
/// mount tilt recovered.
pub fn targets(runs: &[SelfCalibrationRun]) -> Vec<Target> {
    let mut out = Vec::new();
    for r in runs.iter().filter(|r| r.self_calibration) {
        let peer = runs
            .iter()
            .find(|p| !p.self_calibration && p.name == r.name);
        let label = format!("{}, {} pass(es)", r.name, r.drive_passes);
        let versus = peer.map_or(String::new(), |p| {
            format!(
                " (without: {:.2} cm, ×{:.2})",
                p.fix_mean_m * 100.0,
                r.fix_mean_m / p.fix_mean_m
            )
        });
        out.push(target(
            "self-calibration",
            &format!("static-grid fix mean error, {label}"),
            "≤ 0.5 cm",
            format!("{:.2} cm{versus}", r.fix_mean_m * 100.0),
            r.fix_mean_m <= 0.005,
        ));
        if let (Some(t), Some(l)) = (r.true_tilt_deg, r.tilt_deg) {
            let err = (t[0] - l[0]).abs().max((t[1] - l[1]).abs());
            out.push(target(
                "self-calibration",
                &format!("mount tilt recovered, {label}"),
                "within 0.02°",
                format!("{err:.4}° off (worst axis)"),
                err <= 0.02,
            ));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(name: &str, on: bool, mean_cm: f64, tilt: Option<[f64; 2]>) -> SelfCalibrationRun {
        SelfCalibrationRun {
            name: name.into(),
            self_calibration: on,
            drive_passes: 1,
            drive_frames: 1880,
            grid_fixes: 1300,
            fix_mean_m: mean_cm / 100.0,
            fix_p95_m: 0.0,
            tilt_deg: tilt,
            tilt_sigma_deg: None,
            tilt_frames: None,
            true_tilt_deg: tilt.map(|_| [-0.0573, 0.0573]),
        }
    }

    #[test]
    fn targets_hold_each_run_against_its_peer_and_the_tilt_against_the_truth() {
        let runs = [
            run("lamps off", true, 0.45, None),
            run("lamps off", false, 0.9, None),
            run("mount tilt only", true, 0.6, Some([-0.05, 0.08])),
        ];
        let t = targets(&runs);
        assert_eq!(t.len(), 3);
        assert!(t[0].passed && t[0].measured.contains("×0.50"), "{:?}", t[0]);
        assert!(!t[1].passed);
        // Worst axis: |0.0573 − 0.08| = 0.0227° > 0.02°.
        assert!(
            !t[2].passed && t[2].measured.starts_with("0.0227"),
            "{:?}",
            t[2]
        );
    }
}
