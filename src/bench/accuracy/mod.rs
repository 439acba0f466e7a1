//! `asterism bench accuracy`: the papers' accuracy experiments, end to end —
//! the renderer, the edge pipeline, and the server's identification, fixes
//! and EKF over real gRPC — compared with the simulator's ground truth.
//!
//! Suites ([`experiments::SUITES`]): `static-grid` (Table 1 of the landmark
//! paper: 25 poses × 50 observations, lamps on and off), `ceiling-heights`
//! (the grid at 2.0–4.0 m, StarGazer's Fig. 5), `same-colour-lamp` (Fig. 4),
//! `abcba` (§4.4: path A-B-C-B-A with wheelchair odometry), `high-bay` (a
//! 5.5 m roof, a fisheye on a turned and pitched mount, an AGV at 1.5 m/s,
//! lamps beside landmarks), `rough-floor` (strong rocking and wheel slip),
//! `vo-corridor`
//! (the optical-flow paper's laboratory route and corridor: wheels, visual
//! odometry and both, without and with landmarks; see [`vo`]), `places` (the
//! place-recognition paper's rooms and ten generated ones, and the real `vpr-corridor` frames; see
//! [`places`] and [`places::real`]; `places-real` runs the real frames alone),
//! and `all`; apart from `all`: `survey` (maps built by driving), `self-calibration` (the camera's
//! tilt learned while driving) and `calibration` (the calibration-error sweep of [`calibration`]).
//! Any scenario file runs with `--scenario FILE`.

pub mod calibration;
pub mod consistency;
pub mod experiments;
pub mod places;
pub mod places_report;
pub mod report;
pub mod runner;
pub mod self_calibration;
pub mod summary;
pub mod survey;
mod survey_compare;
pub mod target;
pub mod vo;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};

use crate::bench::plots::{Series, SeriesStyle, lines_svg, trajectory_svg};
use experiments::Experiment;
use report::RunReport;
use runner::RobotTrace;
use summary::AccuracyReport;

/// What to run.
#[derive(Debug, Clone)]
pub struct AccuracyOptions {
    /// A suite name (ignored when `scenario` is set).
    pub suite: String,
    /// Any scenario file instead of a suite.
    pub scenario: Option<PathBuf>,
    /// Static poses per side of the grid (5: the paper's 25 poses).
    pub grid: usize,
    /// At most this many observations per pose (default: the scenario's).
    pub frames: Option<usize>,
    /// Where to write the JSON report.
    pub json: Option<PathBuf>,
    /// Where to write the SVG plots.
    pub plots: Option<PathBuf>,
    /// Show progress bars.
    pub progress: bool,
    /// The server's `filter.self_calibration` for every experiment that does not set its own;
    /// `None`: the server's default.
    pub self_calibration: Option<bool>,
    /// The server's `filter.fix_bias_considered` for every experiment that does not set its own;
    /// `None`: the server's default.
    pub bias_considered: Option<bool>,
}

impl Default for AccuracyOptions {
    fn default() -> Self {
        Self {
            suite: "all".into(),
            scenario: None,
            grid: 5,
            frames: None,
            json: None,
            plots: None,
            progress: true,
            self_calibration: None,
            bias_considered: None,
        }
    }
}

/// Runs the experiments, prints the table, writes the JSON and the plots.
pub async fn run(opts: &AccuracyOptions) -> anyhow::Result<AccuracyReport> {
    anyhow::ensure!((1..=10).contains(&opts.grid), "--grid must be in 1..=10");
    anyhow::ensure!(
        opts.frames.is_none_or(|n| (2..=100_000).contains(&n)),
        "--frames must be in 2..=100000"
    );
    let vo_suite = opts.scenario.is_none() && matches!(opts.suite.as_str(), "vo-corridor" | "all");
    let places_suite = opts.scenario.is_none() && matches!(opts.suite.as_str(), "places" | "all");
    let real_places_suite =
        opts.scenario.is_none() && matches!(opts.suite.as_str(), "places" | "places-real" | "all");
    let survey_suite = opts.scenario.is_none() && opts.suite == "survey";
    let self_calibration_suite = opts.scenario.is_none() && opts.suite == "self-calibration";
    let list = match &opts.scenario {
        Some(path) => vec![experiments::from_file(path, opts.frames)?],
        None if matches!(
            opts.suite.as_str(),
            "vo-corridor" | "places" | "places-real" | "survey" | "self-calibration"
        ) =>
        {
            Vec::new()
        }
        None if opts.suite == calibration::SUITE => calibration::suite(opts.frames)?,
        None => experiments::suite(&opts.suite, opts.grid, opts.frames)?,
    };
    let list: Vec<Experiment> = list
        .into_iter()
        .map(|mut e| {
            e.self_calibration = e.self_calibration.or(opts.self_calibration);
            e.bias_considered = e.bias_considered.or(opts.bias_considered);
            e
        })
        .collect();
    if let Some(dir) = &opts.plots {
        std::fs::create_dir_all(dir).with_context(|| format!("plots folder {}", dir.display()))?;
    }
    let started = Instant::now();
    let mut runs = Vec::with_capacity(list.len());
    for e in &list {
        let bar = progress_bar(e, opts.progress);
        let traces = runner::run(e, &bar).await?;
        bar.finish_and_clear();
        let r = RunReport::of(&e.suite, &e.name, e.ceiling_height_m, &traces);
        if let (Some(dir), true) = (&opts.plots, e.plot_trajectory) {
            plot_trajectory(dir, e, &traces)?;
        }
        runs.push(r);
    }
    if let Some(dir) = &opts.plots {
        plot_heights(dir, &runs)?;
    }
    let vo_runs = if vo_suite {
        run_vo(opts).await?
    } else {
        Vec::new()
    };
    let (place_runs, place_queries) = if places_suite {
        let frames = opts
            .frames
            .unwrap_or(places::PANORAMA_FRAMES)
            .min(places::PANORAMA_FRAMES);
        tokio::task::spawn_blocking(move || places::run(frames)).await??
    } else {
        (Vec::new(), Vec::new())
    };
    let real_places = if real_places_suite {
        Some(tokio::task::spawn_blocking(places::real::run).await??)
    } else {
        None
    };
    let survey_runs = if survey_suite {
        survey::run().await?
    } else {
        Vec::new()
    };
    let self_calibration_runs = if self_calibration_suite {
        self_calibration::run().await?
    } else {
        Vec::new()
    };
    let mut targets = report::targets(&runs);
    targets.extend(survey::targets(&survey_runs));
    targets.extend(self_calibration::targets(&self_calibration_runs));
    targets.extend(calibration::targets(&runs));
    targets.extend(vo::targets(&vo_runs));
    targets.extend(places_report::targets(&place_runs, &place_queries));
    if let Some(r) = &real_places {
        targets.extend(places_report::real_targets(r));
    }
    let report = AccuracyReport {
        machine: crate::bench::fleet::machine(),
        command: std::env::args().collect::<Vec<_>>().join(" "),
        elapsed_s: started.elapsed().as_secs_f64(),
        targets,
        runs,
        vo: vo_runs,
        places: place_runs,
        place_queries,
        survey: survey_runs,
        self_calibration: self_calibration_runs,
    };
    if let Some(r) = &real_places {
        println!("{}", places_report::real_table(r));
    }
    println!("{}", summary::table(&report));
    println!("machine: {}; {:.0} s", report.machine, report.elapsed_s);
    if let Some(path) = &opts.json {
        let mut json = serde_json::to_value(&report)?;
        if let (Some(r), Some(map)) = (&real_places, json.as_object_mut()) {
            map.insert("places_real".into(), serde_json::to_value(r)?);
        }
        std::fs::write(path, serde_json::to_string_pretty(&json)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(report)
}

/// The `vo-corridor` suite: both of the optical-flow paper's experiments.
async fn run_vo(opts: &AccuracyOptions) -> anyhow::Result<Vec<vo::VoRunReport>> {
    let mut out = Vec::new();
    for (name, text) in [
        ("vo-lab", asterism_edge::sim::scenarios::VO_LAB),
        ("vo-corridor", asterism_edge::sim::scenarios::VO_CORRIDOR),
    ] {
        let scenario = asterism_edge::sim::scenario::Scenario::parse(text, Path::new("."))?;
        let bar = if opts.progress {
            let bar = ProgressBar::new(vo::frame_count(&scenario, opts.frames));
            bar.set_style(
                ProgressStyle::with_template(
                    "{prefix:>34} [{bar:30}] {pos}/{len} frames {elapsed}",
                )
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
            );
            bar.set_prefix(format!("vo-corridor {name}"));
            bar
        } else {
            ProgressBar::hidden()
        };
        let r = vo::run(name, &scenario, opts.frames, &bar).await?;
        bar.finish_and_clear();
        if let Some(dir) = &opts.plots {
            vo::plot(dir, &r)?;
        }
        out.push(r);
    }
    Ok(out)
}

fn progress_bar(e: &Experiment, show: bool) -> ProgressBar {
    if !show {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(runner::frame_count(e));
    let style =
        ProgressStyle::with_template("{prefix:>34} [{bar:30}] {pos}/{len} frames {elapsed}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> ");
    bar.set_style(style);
    bar.set_prefix(format!("{} {}", e.suite, e.name));
    bar
}

/// Truth, odometry, fixes and EKF of every robot (the paper's Figs. 7–8).
fn plot_trajectory(dir: &Path, e: &Experiment, traces: &[RobotTrace]) -> anyhow::Result<()> {
    let mut series = Vec::new();
    let pick = |f: fn(&runner::FrameSample) -> Option<runner::Xyt>| -> Vec<(f64, f64)> {
        traces
            .iter()
            .flat_map(|t| &t.frames)
            .filter_map(|s| f(s).map(|p| (p.0, p.1)))
            .collect()
    };
    series.push(named("truth", pick(|f| Some(f.truth)), SeriesStyle::Line));
    series.push(named(
        "odometry",
        pick(|f| Some(f.odometry)),
        SeriesStyle::Line,
    ));
    series.push(named(
        "landmark fixes",
        pick(|f| f.fix),
        SeriesStyle::Points,
    ));
    series.push(named("EKF", pick(|f| f.ekf), SeriesStyle::Line));
    let landmarks = vo::landmark_centres(&e.scenario);
    let path = dir.join(format!("{}-{}.svg", e.suite, e.name));
    let title = format!("{} {}: truth, odometry, fixes, EKF", e.suite, e.name);
    trajectory_svg(&path, &title, &series, &landmarks)?;
    Ok(())
}

fn named(name: &str, points: Vec<(f64, f64)>, style: SeriesStyle) -> Series {
    Series {
        name: name.into(),
        points,
        style,
    }
}

/// Mean error of fixes and EKF against ceiling height (StarGazer's Fig. 5).
fn plot_heights(dir: &Path, runs: &[RunReport]) -> anyhow::Result<()> {
    let heights: Vec<&RunReport> = runs
        .iter()
        .filter(|r| r.suite == "ceiling-heights")
        .collect();
    if heights.is_empty() {
        return Ok(());
    }
    let line = |f: fn(&RunReport) -> Option<f64>| -> Vec<(f64, f64)> {
        heights
            .iter()
            .filter_map(|r| f(r).map(|v| (r.ceiling_height_m, v * 100.0)))
            .collect()
    };
    let series = vec![
        (
            "landmark fixes".to_string(),
            line(|r| r.fix.position_m.as_ref().map(|s| s.mean)),
        ),
        (
            "EKF".to_string(),
            line(|r| r.ekf.position_m.as_ref().map(|s| s.mean)),
        ),
    ];
    lines_svg(
        &dir.join("ceiling-heights.svg"),
        "Mean position error against ceiling height",
        "ceiling height (m)",
        "mean position error (cm)",
        &series,
    )?;
    Ok(())
}
