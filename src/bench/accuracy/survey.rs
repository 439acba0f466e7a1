//! The `survey` suite: a robot drives the static lab (25 three-LED landmarks) on a lawnmower path
//! while a survey of a map that holds only one reference landmark — or none — records over the
//! real REST and gRPC path; the survey is solved and its LEDs compared with where the simulator
//! installed them (the lab's map document plus its 2 mm survey error), in the reference's frame
//! and after a planar fit onto the truth (the map's shape).

use std::path::Path;
use std::time::Instant;

use anyhow::Context;
use asterism_edge::agent::{SimAgent, calibrate_colours};
use asterism_edge::sim::scenario::Scenario;
use asterism_edge::sim::scenarios;
use serde_json::{Value, json};

use super::experiments;
use super::runner;
use super::survey_compare;
pub use super::survey_compare::SurveyRunReport;
use super::target::{Target, target};
use crate::bench::fleet::register;
use crate::bench::server::BenchServer;
use crate::link;
use asterism_model::map::MapDocument;

/// A site to survey: its scenario (robot path included) and the landmark that anchors it.
struct Site {
    name: &'static str,
    scenario: Scenario,
    reference: &'static str,
}

/// The lab with the robot on three rows under the grid at 0.5 m/s, anchored to `scl-13`.
fn lab(lamps_on: bool) -> anyhow::Result<Site> {
    let mut s = Scenario::parse(scenarios::STATIC_LAB, Path::new("."))?;
    s.robot.start = [0.3, 0.6, 0.0];
    s.robot.waypoints = vec![[5.7, 0.6], [5.7, 3.0], [0.3, 3.0], [0.3, 5.4], [5.7, 5.4]];
    s.duration_s = 0.0;
    s.lighting.lamps_on = lamps_on;
    let name = if lamps_on { "lamps on" } else { "lamps off" };
    Ok(Site {
        name,
        scenario: s,
        reference: "scl-13",
    })
}

/// The landmark paper's a-b-c-b-a path (three landmarks, a wheelchair's odometry), anchored to
/// the landmark at its start.
fn abcba() -> anyhow::Result<Site> {
    Ok(Site {
        name: "abcba",
        scenario: Scenario::parse(scenarios::ABCBA, Path::new("."))?,
        reference: "scl-a",
    })
}

/// Runs the suite: the lab lamps off and on from one reference landmark and lamps off from
/// nothing, then abcba from its first landmark; the static grid (lamps off) localizes on the first
/// run's map and on the lab's own, and the abcba path on its surveyed map and on its own.
pub async fn run() -> anyhow::Result<Vec<SurveyRunReport>> {
    let mut out = Vec::new();
    let mut built = None;
    for (lamps, reference) in [(false, true), (true, true), (false, false)] {
        let (report, map) = run_one(&lab(lamps)?, reference).await?;
        built.get_or_insert(map);
        out.push(report);
    }
    if let (Some(first), Some(map)) = (out.first_mut(), built) {
        let (on_true, on_built) = localize(map).await?;
        first.fix_error_true_map_m = Some(on_true);
        first.fix_error_built_map_m = Some(on_built);
    }
    let (mut report, map) = run_one(&abcba()?, true).await?;
    let (on_true, on_built) = localize_abcba(map).await?;
    report.fix_error_true_map_m = Some(on_true);
    report.fix_error_built_map_m = Some(on_built);
    out.push(report);
    Ok(out)
}

/// Mean EKF position error along the abcba path on its own map and on `built`, m.
async fn localize_abcba(built: MapDocument) -> anyhow::Result<(f64, f64)> {
    let mut e = experiments::suite("abcba", 5, None)?
        .into_iter()
        .next()
        .context("the abcba experiment")?;
    let mut errors = Vec::new();
    for served in [None, Some(built)] {
        e.served_map = served;
        let traces = runner::run(&e, &indicatif::ProgressBar::hidden()).await?;
        let r = super::report::RunReport::of("survey", "abcba", e.ceiling_height_m, &traces);
        errors.push(r.ekf.position_m.as_ref().map_or(f64::NAN, |s| s.mean));
    }
    Ok((errors[0], errors[1]))
}

/// Mean fix position error of the static grid (lamps off, 25 poses, 10 frames each) on the lab's
/// map and on `built`, m.
async fn localize(built: MapDocument) -> anyhow::Result<(f64, f64)> {
    let mut e = experiments::static_grid(5, Some(10))?
        .into_iter()
        .find(|e| e.name == "lamps-off")
        .context("the static grid's lamps-off experiment")?;
    let mut errors = Vec::new();
    for served in [None, Some(built)] {
        e.served_map = served;
        let traces = runner::run(&e, &indicatif::ProgressBar::hidden()).await?;
        let r = super::report::RunReport::of("survey", "static-grid", e.ceiling_height_m, &traces);
        let mean = r.fix.position_m.as_ref().map_or(f64::NAN, |s| s.mean);
        errors.push(mean);
    }
    Ok((errors[0], errors[1]))
}

async fn run_one(
    site: &Site,
    with_reference: bool,
) -> anyhow::Result<(SurveyRunReport, MapDocument)> {
    let s = &site.scenario;
    let server = BenchServer::start().await?;
    let api = format!("http://{}/v1", server.http);
    let mut map = s.map_document.clone();
    map.landmarks
        .retain(|l| with_reference && l.id == site.reference);
    let token = register(&api, &server.admin_key, &map, 1).await?.remove(0);
    let client = reqwest::Client::new();
    let call = |method: reqwest::Method, path: String, body: Value| {
        let req = client
            .request(method, format!("{api}{path}"))
            .bearer_auth(&server.admin_key);
        async move {
            let res = req.json(&body).send().await?;
            let status = res.status();
            let value: Value = res.json().await?;
            anyhow::ensure!(status.is_success(), "{path}: {status} {value}");
            anyhow::Ok(value)
        }
    };
    let refs: Vec<&str> = if with_reference {
        vec![site.reference]
    } else {
        Vec::new()
    };
    let body = json!({"references": refs, "ceiling_height_m": 2.8});
    let survey = call(
        reqwest::Method::POST,
        format!("/maps/{}/surveys", map.id),
        body,
    )
    .await?;
    let id = survey["id"].as_str().context("survey id")?.to_owned();
    let frames = drive(s, server.grpc, &token).await?;
    // Solving stores the frames still on their way first.
    let path = format!("/maps/{}/surveys/{id}/solve", map.id);
    let t = Instant::now();
    let solved = call(reqwest::Method::POST, path, json!({})).await?;
    anyhow::ensure!(
        solved["status"] == "solved",
        "survey failed: {}",
        solved["error"]
    );
    tracing::debug!(seconds = t.elapsed().as_secs_f64(), "survey solved");
    server.stop().await?;
    let name = format!(
        "{}, {}",
        site.name,
        if with_reference {
            "one reference"
        } else {
            "no reference"
        }
    );
    let map: MapDocument = serde_json::from_value(solved["result"]["map"].clone())?;
    Ok((
        survey_compare::report(name, frames, &solved["result"], s, with_reference),
        map,
    ))
}

/// Streams every frame of the scenario's robot; returns how many.
async fn drive(s: &Scenario, grpc: std::net::SocketAddr, token: &str) -> anyhow::Result<usize> {
    let palette = calibrate_colours(s)?;
    let mut agent = SimAgent::with_palette(s, asterism_server::store::now_ns(), None, palette)?;
    let hello = agent.hello("robot-0", s);
    let mut session = link::open(grpc, token, hello).await?;
    let mut n = 0;
    while let Some(frame) = agent.next_frame()? {
        session.observe(frame.observation).await?;
        session.answers().await?;
        n += 1;
    }
    Ok(n)
}

/// The suite's targets.
pub fn targets(runs: &[SurveyRunReport]) -> Vec<Target> {
    let mut out = Vec::new();
    for r in runs {
        if let (Some(t), Some(b)) = (r.fix_error_true_map_m, r.fix_error_built_map_m) {
            out.push(target(
                "survey",
                &format!("{}: localization error on the surveyed map", r.name),
                "≤ 1.2 × on the true map",
                format!(
                    "{:.2} cm against {:.2} cm (×{:.2})",
                    b * 100.0,
                    t * 100.0,
                    b / t
                ),
                b <= 1.2 * t,
            ));
        }
        out.push(target(
            "survey",
            &format!("{}: LED RMS error", r.name),
            "≤ 1.0 cm",
            format!(
                "{:.1} mm in the map's frame, {:.1} mm shape",
                r.rms_frame_m * 1e3,
                r.rms_shape_m * 1e3
            ),
            r.rms_frame_m <= 0.01,
        ));
        out.push(target(
            "survey",
            &format!("{}: landmarks merged or split", r.name),
            "0 (every landmark whole)",
            format!(
                "{} of {} whole, {} of {} LEDs, {} landmarks",
                r.landmarks_whole, r.true_landmarks, r.leds, r.true_leds, r.landmarks
            ),
            r.landmarks_whole == r.true_landmarks && r.leds == r.true_leds,
        ));
        out.push(target(
            "survey",
            &format!("{}: solve time", r.name),
            "< 10 s",
            format!(
                "{:.2} s ({} keyframes, {} bearings of {} frames)",
                r.solve_s, r.keyframes, r.bearings, r.frames
            ),
            r.solve_s < 10.0,
        ));
    }
    out
}

/// The suite's table.
pub fn table(runs: &[SurveyRunReport]) -> String {
    let mut t = String::from(
        "| survey run | frames | keyframes | bearings | LEDs | landmarks | whole | RMS frame (mm) | RMS shape (mm) | predicted σ (mm) | bearing RMS (σ) | solve (s) |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for r in runs {
        t.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {:.1} | {:.1} | {:.1} | {:.2} | {:.2} |\n",
            r.name,
            r.frames,
            r.keyframes,
            r.bearings,
            r.leds,
            r.landmarks,
            r.landmarks_whole,
            r.rms_frame_m * 1e3,
            r.rms_shape_m * 1e3,
            r.predicted_m * 1e3,
            r.rms_bearing,
            r.solve_s
        ));
    }
    t
}
