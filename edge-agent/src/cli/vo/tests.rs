//! `vo` and `flow` on the real ceiling frames of `shared/data/cycloid-ceiling` at their true
//! height (8.25 ft = 2.5146 m above the camera) with default parameters (only the saturation mask
//! off: those frames are thresholded), against `golden.txt` (x, y in ceiling heights, θ turning
//! the other way). The targets: at least 97 % of the steps measured, the median
//! |Δθ − Δθ_golden| ≤ 0.001 rad, the path within 10 % of golden's.

use std::path::PathBuf;

use super::*;
use crate::cli::flow::{FlowOptions, flow};
use crate::vision::test_support::shared_data_dir;

const CEILING_M: f64 = 2.5146;

fn calibration() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("src/vision/camera/testdata/ros_misspelt_equidistant.yaml")
}

fn args(height_m: f64) -> VoArgs {
    VoArgs {
        images: shared_data_dir().join("cycloid-ceiling"),
        rate_hz: 30.0,
        calibration: Some(calibration()),
        focal_px: None,
        // The optical axis is tilted 22° about the camera's y axis (the data's README).
        tilt: crate::cli::TiltArgs {
            roll_deg: -22.0,
            pitch_deg: 0.0,
        },
        ceiling_height_m: height_m,
        saturation: 0,
        json: true,
    }
}

/// golden.txt: (Δθ of the robot, distance in ceiling heights) per step.
fn golden_steps() -> Vec<(f64, f64)> {
    let text =
        std::fs::read_to_string(shared_data_dir().join("cycloid-ceiling/golden.txt")).unwrap();
    let g: Vec<[f64; 3]> = text
        .lines()
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|t| t.parse().unwrap()).collect();
            [v[0], v[1], v[2]]
        })
        .collect();
    g.windows(2)
        .map(|w| {
            (
                -(w[1][2] - w[0][2]),
                (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]),
            )
        })
        .collect()
}

/// The share of steps measured, the median |Δθ − Δθ_golden| and the path ratio to golden's, over
/// the measured steps: `steps[k]` is (Δθ, distance in m) of step k, or `None`.
fn score(steps: &[Option<(f64, f64)>]) -> (f64, f64, f64) {
    let golden = golden_steps();
    assert_eq!(steps.len(), golden.len());
    let (mut diffs, mut ours, mut theirs) = (Vec::new(), 0.0, 0.0);
    for (s, g) in steps.iter().zip(&golden) {
        if let Some((turn, d)) = s {
            diffs.push((turn - g.0).abs());
            ours += d / CEILING_M;
            theirs += g.1;
        }
    }
    diffs.sort_by(f64::total_cmp);
    let measured = diffs.len() as f64 / steps.len() as f64;
    (measured, diffs[diffs.len() / 2], ours / theirs)
}

/// Prints the figures of `command` and checks the targets on them.
fn meets_the_targets(command: &str, steps: &[Option<(f64, f64)>]) {
    let (measured, median, path) = score(steps);
    eprintln!(
        "{command}: {:.1} % measured, median |Δθ − golden| {median:.5} rad, path ×{path:.3}",
        100.0 * measured
    );
    assert!(measured >= 0.97, "{command}: {measured}");
    assert!(median <= 0.001, "{command}: {median}");
    assert!((path - 1.0).abs() <= 0.1, "{command}: {path}");
}

#[test]
fn vo_measures_the_real_sequence_at_its_true_height() {
    let report = vo(&args(CEILING_M)).unwrap();
    assert_eq!(report.frames, 100);
    let steps: Vec<Option<(f64, f64)>> = report
        .steps
        .iter()
        .map(|s| s.measured.then(|| (s.dtheta_rad, s.dx_m.hypot(s.dy_m))))
        .collect();
    meets_the_targets("vo", &steps);
}

#[test]
fn flow_measures_each_real_pair_at_its_true_height() {
    let opts = FlowOptions {
        calibration: Some(calibration()),
        mounting: crate::cli::tilted_mount(-22.0, 0.0),
        ceiling_height_m: CEILING_M,
        harris: Default::default(),
        lk: Default::default(),
        saturation_dn: 0,
    };
    let dir = shared_data_dir().join("cycloid-ceiling");
    let steps: Vec<Option<(f64, f64)>> = (0..99)
        .map(|i| {
            let (a, b) = (
                dir.join(format!("frame{i:03}.png")),
                dir.join(format!("frame{:03}.png", i + 1)),
            );
            let r = flow(&a, &b, &opts).unwrap();
            r.ceiling_motion
                .map(|m| (m.dtheta_deg.to_radians(), m.dx.hypot(m.dy)))
        })
        .collect();
    meets_the_targets("flow", &steps);
}

#[test]
fn the_same_frames_at_another_height_give_the_same_steps_scaled() {
    let (low, high) = (vo(&args(1.0)).unwrap(), vo(&args(CEILING_M)).unwrap());
    for (a, b) in low.steps.iter().zip(&high.steps) {
        assert_eq!(a.measured, b.measured, "step {}", a.frame);
        assert_eq!(a.inliers, b.inliers, "step {}", a.frame);
        assert!(
            (a.dtheta_rad - b.dtheta_rad).abs() < 1e-9,
            "step {}",
            a.frame
        );
        let (da, db) = (a.dx_m.hypot(a.dy_m), b.dx_m.hypot(b.dy_m));
        assert!(
            (db - CEILING_M * da).abs() < 1e-9 + 1e-6 * db,
            "step {}: {da} {db}",
            a.frame
        );
    }
}
