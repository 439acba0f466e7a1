//! The accuracy suites as lists of experiments: each is a scenario and the
//! robot starts to run it from, built from the example scenarios the way the
//! papers' experiments were set up.
//!
//! The error sources every suite carries come from the scenario files (see
//! `edge-agent/src/sim/scenarios/`, each magnitude and its reason next to
//! it): sensor read and shot noise at the default 5 ms exposure, the
//! scenario's residual calibration error, the camera tilt of the robot
//! rocking, and LED positions surveyed with a few millimetres of error.

use std::path::Path;

use asterism_edge::sim::scenario::{Imu, Scenario};
use asterism_edge::sim::scenarios;

/// The suites of `asterism bench accuracy`.
pub const SUITES: [&str; 9] = [
    "static-grid",
    "ceiling-heights",
    "same-colour-lamp",
    "abcba",
    "high-bay",
    "rough-floor",
    "vo-corridor",
    "places",
    "all",
];

/// Ceiling heights of the `ceiling-heights` suite (m), as in StarGazer's Fig. 5.
pub const CEILING_HEIGHTS_M: [f64; 5] = [2.0, 2.5, 3.0, 3.5, 4.0];

/// One experiment: a scenario run once per robot start.
#[derive(Debug, Clone)]
pub struct Experiment {
    /// The suite it belongs to.
    pub suite: String,
    /// A short name (`lamps-on`, `h=3.0m`, …).
    pub name: String,
    /// The scenario (map, ceiling, camera, robot, odometry).
    pub scenario: Scenario,
    /// Robot starts (x m, y m, θ rad); one robot per start. Empty: the
    /// scenario's own start.
    pub starts: Vec<[f64; 3]>,
    /// Ceiling height of the experiment, for the height plot (m).
    pub ceiling_height_m: f64,
    /// Whether the trajectory is worth a plot (a moving robot).
    pub plot_trajectory: bool,
    /// The map the server is given, when it is not the scenario's own (a surveyed map, to
    /// localize on it in the scenario's world); `None`: the scenario's map document.
    pub served_map: Option<asterism_model::map::MapDocument>,
    /// The server's `filter.self_calibration` for this experiment; `None`: the server's default.
    pub self_calibration: Option<bool>,
    /// The server's `filter.fix_bias_considered` for this experiment; `None`: the server's default.
    pub bias_considered: Option<bool>,
}

/// The experiments of `suite`; `grid` is the number of static poses per
/// side (5 for the paper's 25) and `frames` caps the observations per pose
/// (`None`: the scenario's duration).
pub fn suite(name: &str, grid: usize, frames: Option<usize>) -> anyhow::Result<Vec<Experiment>> {
    let mut out = Vec::new();
    let all = name == "all";
    if all || name == "static-grid" {
        out.extend(static_grid(grid, frames)?);
    }
    if all || name == "ceiling-heights" {
        out.extend(ceiling_heights(grid, frames)?);
    }
    if all || name == "same-colour-lamp" {
        let mut s = parse(scenarios::SIMILAR_LAMP)?;
        cap(&mut s, frames);
        out.push(single("same-colour-lamp", "lamp-beside-landmark", s, false));
    }
    if all || name == "abcba" {
        let mut s = parse(scenarios::ABCBA)?;
        cap(&mut s, frames);
        out.push(single("abcba", "a-b-c-b-a", s, true));
    }
    // The harder suites: one moving robot each, nobody carries it away.
    for (suite, run, text) in [
        ("high-bay", "agv-loop", scenarios::HIGH_BAY),
        ("rough-floor", "rocking-loop", scenarios::ROUGH_FLOOR),
    ] {
        if all || name == suite {
            let mut s = parse(text)?;
            cap(&mut s, frames);
            out.push(single(suite, run, s, true));
        }
    }
    anyhow::ensure!(
        !out.is_empty(),
        "unknown suite `{name}`: one of {}",
        SUITES.join(", ")
    );
    let twins: Vec<Experiment> = out
        .iter()
        .filter(|e| IMU_SUITES.contains(&e.suite.as_str()))
        .map(with_imu)
        .collect();
    out.extend(twins);
    Ok(out)
}

/// The suites whose robots rock, run again with an IMU levelling the bearings (`…-imu`).
pub const IMU_SUITES: [&str; 4] = ["static-grid", "abcba", "high-bay", "rough-floor"];

/// The same experiment with the robot's IMU levelling its bearings, named `…-imu`: the simulator's
/// default IMU ([`Imu`]), the robot declaring as its rocking what the IMU leaves of it.
pub fn with_imu(e: &Experiment) -> Experiment {
    let mut out = e.clone();
    out.name = format!("{}-imu", e.name);
    add_imu(&mut out.scenario);
    out
}

/// Gives the scenario's robot the simulator's default IMU ([`Imu`]), levelling its bearings, the
/// robot declaring as its rocking what the IMU leaves of it.
pub fn add_imu(s: &mut Scenario) {
    let imu = Imu::default();
    let m = &mut s.camera.mount;
    if m.declared_rocking_sigma_rad > 0.0 {
        m.declared_rocking_sigma_rad =
            imu.residual_sigma_rad(m.tilt_sigma_rad, m.tilt_time_constant_s);
    }
    s.imu = Some(imu);
}

/// An experiment from any scenario file.
pub fn from_file(path: &Path, frames: Option<usize>) -> anyhow::Result<Experiment> {
    let mut s =
        Scenario::load(path).map_err(|e| anyhow::anyhow!("scenario {}: {e}", path.display()))?;
    cap(&mut s, frames);
    let moving = !s.robot.waypoints.is_empty();
    let name = s.name.clone();
    Ok(single("scenario", &name, s, moving))
}

fn parse(text: &str) -> anyhow::Result<Scenario> {
    Ok(Scenario::parse(text, Path::new("."))?)
}

fn single(suite: &str, name: &str, scenario: Scenario, plot: bool) -> Experiment {
    Experiment {
        suite: suite.into(),
        name: name.into(),
        ceiling_height_m: scenario.ceiling.default_height_m,
        scenario,
        starts: Vec::new(),
        plot_trajectory: plot,
        served_map: None,
        self_calibration: None,
        bias_considered: None,
    }
}

/// Limits the run to `frames` frames.
fn cap(s: &mut Scenario, frames: Option<usize>) {
    if let Some(n) = frames {
        let limit = (n as f64 - 0.5) / s.frame_rate_hz;
        if s.duration_s <= 0.0 || s.duration_s > limit {
            s.duration_s = limit;
        }
    }
}

/// Robot poses of the static grid: `n × n` poses spread over the lab's
/// landmark grid, offset from the landmarks and turned differently so
/// that every pose sees the landmarks from its own angle.
pub fn grid_starts(n: usize) -> Vec<[f64; 3]> {
    let mut out = Vec::with_capacity(n * n);
    for i in 0..n {
        for j in 0..n {
            let k = (i * n + j) as f64;
            out.push([
                0.85 + 1.2 * i as f64 * 4.0 / (n.max(2) - 1) as f64,
                0.75 + 1.2 * j as f64 * 4.0 / (n.max(2) - 1) as f64,
                (0.7 * k).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI,
            ]);
        }
    }
    out
}

/// Table 1: the grid with the lamps on and with them off.
pub fn static_grid(n: usize, frames: Option<usize>) -> anyhow::Result<Vec<Experiment>> {
    let mut out = Vec::new();
    for lamps_on in [true, false] {
        let mut s = parse(scenarios::STATIC_LAB)?;
        s.lighting.lamps_on = lamps_on;
        cap(&mut s, frames);
        let name = if lamps_on { "lamps-on" } else { "lamps-off" };
        let mut e = single("static-grid", name, s, false);
        e.starts = grid_starts(n);
        out.push(e);
    }
    Ok(out)
}

/// StarGazer's Fig. 5: the static grid under ceilings of each height, the
/// landmarks mounted on the ceiling.
fn ceiling_heights(n: usize, frames: Option<usize>) -> anyhow::Result<Vec<Experiment>> {
    let mut out = Vec::new();
    for h in CEILING_HEIGHTS_M {
        let mut s = parse(scenarios::STATIC_LAB)?;
        at_height(&mut s, h);
        cap(&mut s, frames);
        let mut e = single("ceiling-heights", &format!("h={h:.1}m"), s, false);
        e.starts = grid_starts(n);
        out.push(e);
    }
    Ok(out)
}

/// Moves the ceiling, and every landmark on it, to `h` metres.
pub fn at_height(s: &mut Scenario, h: f64) {
    let old = s.ceiling.default_height_m;
    s.ceiling.default_height_m = h;
    for r in &mut s.ceiling.regions {
        r.height_m += h - old;
    }
    for lm in &mut s.map_document.landmarks {
        for led in &mut lm.leds {
            led.z += h - old;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn suites_have_the_papers_shapes() {
        let grid = suite("static-grid", 5, None).unwrap();
        assert_eq!(grid.len(), 4, "lamps on and off, without and with the IMU");
        assert_eq!(grid[2].name, "lamps-on-imu");
        assert!(grid[2].scenario.imu.is_some() && grid[0].scenario.imu.is_none());
        assert_eq!(grid[0].starts.len(), 25);
        assert!(grid[0].scenario.lighting.lamps_on && !grid[1].scenario.lighting.lamps_on);
        let heights = suite("ceiling-heights", 2, Some(5)).unwrap();
        let z: Vec<f64> = heights
            .iter()
            .map(|e| e.scenario.map_document.landmarks[0].leds[0].z)
            .collect();
        assert_eq!(z, CEILING_HEIGHTS_M.to_vec());
        assert!((heights[0].scenario.duration_s - 4.5 / 30.0).abs() < 1e-12);
        assert_eq!(suite("all", 5, None).unwrap().len(), 16);
        let bay = suite("high-bay", 5, None).unwrap();
        assert_eq!(bay.len(), 2);
        assert!(bay[0].plot_trajectory && bay[0].ceiling_height_m == 5.5);
        let rough = suite("rough-floor", 5, None).unwrap();
        assert_eq!(rough.len(), 2);
        // The robot declares what the IMU leaves of its rocking.
        let (m0, m1) = (
            &rough[0].scenario.camera.mount,
            &rough[1].scenario.camera.mount,
        );
        assert!(m1.declared_rocking_sigma_rad < 0.5 * m0.declared_rocking_sigma_rad);
        assert!(
            suite("nope", 5, None)
                .unwrap_err()
                .to_string()
                .contains("static-grid")
        );
    }

    #[test]
    fn grid_starts_span_the_lab() {
        let s = grid_starts(5);
        assert_eq!(s.len(), 25);
        assert!((s[0][0] - 0.85).abs() < 1e-12 && (s[24][0] - 5.65).abs() < 1e-12);
        assert!(
            s.iter()
                .all(|p| p[2] > -std::f64::consts::PI - 1e-12 && p[2] <= std::f64::consts::PI)
        );
    }
}
