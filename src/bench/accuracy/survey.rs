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
use asterism_server::survey::group;
use nalgebra::Vector3;
use serde::Serialize;
use serde_json::{Value, json};

use super::experiments;
use super::runner;
use super::target::{Target, target};
use crate::bench::fleet::register;
use crate::bench::server::BenchServer;
use crate::link;
use asterism_model::map::MapDocument;

/// The landmark the anchored runs know.
const REFERENCE: &str = "scl-13";

/// One survey run.
#[derive(Debug, Clone, Serialize)]
pub struct SurveyRunReport {
    /// `lamps on` / `lamps off`, with or without the reference.
    pub name: String,
    /// Frames streamed.
    pub frames: usize,
    /// Keyframes and bearings the estimate used.
    pub keyframes: u64,
    pub bearings: u64,
    /// LEDs and landmarks found (the lab has 75 and 25).
    pub leds: usize,
    pub landmarks: usize,
    /// True landmarks found exactly once with all three LEDs.
    pub landmarks_whole: usize,
    /// LED RMS error in the map's frame (the reference's; without one, the start frame placed at
    /// the robot's true start), m.
    pub rms_frame_m: f64,
    /// LED RMS error after the planar fit onto the truth, m.
    pub rms_shape_m: f64,
    /// RMS of the LEDs' predicted 1-σ (trace of the covariance), m.
    pub predicted_m: f64,
    /// The solve's wall time on the server, s.
    pub solve_s: f64,
    /// RMS bearing residual in σ.
    pub rms_bearing: f64,
    /// Mean fix error of the static grid on the lab's own map, m (first run only).
    pub fix_error_true_map_m: Option<f64>,
    /// ... and on this run's surveyed map, m.
    pub fix_error_built_map_m: Option<f64>,
}

/// The lab with the robot on three rows under the grid at 0.5 m/s.
fn scenario(lamps_on: bool) -> anyhow::Result<Scenario> {
    let mut s = Scenario::parse(scenarios::STATIC_LAB, Path::new("."))?;
    s.robot.start = [0.3, 0.6, 0.0];
    s.robot.waypoints = vec![[5.7, 0.6], [5.7, 3.0], [0.3, 3.0], [0.3, 5.4], [5.7, 5.4]];
    s.duration_s = 0.0;
    s.lighting.lamps_on = lamps_on;
    Ok(s)
}

/// Runs the suite: lamps off and on, from one reference landmark and from nothing; then the
/// static grid (lamps off) localizes on the first run's map and on the lab's own.
pub async fn run() -> anyhow::Result<Vec<SurveyRunReport>> {
    let mut out = Vec::new();
    let mut built = None;
    for (lamps, reference) in [(false, true), (true, true), (false, false)] {
        let (report, map) = run_one(lamps, reference).await?;
        built.get_or_insert(map);
        out.push(report);
    }
    if let (Some(first), Some(map)) = (out.first_mut(), built) {
        let (on_true, on_built) = localize(map).await?;
        first.fix_error_true_map_m = Some(on_true);
        first.fix_error_built_map_m = Some(on_built);
    }
    Ok(out)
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
    lamps_on: bool,
    with_reference: bool,
) -> anyhow::Result<(SurveyRunReport, MapDocument)> {
    let s = scenario(lamps_on)?;
    let server = BenchServer::start().await?;
    let api = format!("http://{}/v1", server.http);
    let mut map = s.map_document.clone();
    map.landmarks
        .retain(|l| with_reference && l.id == REFERENCE);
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
        vec![REFERENCE]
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
    let frames = drive(&s, server.grpc, &token).await?;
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
        "lamps {}, {}",
        if lamps_on { "on" } else { "off" },
        if with_reference {
            "one reference"
        } else {
            "no reference"
        }
    );
    let map: MapDocument = serde_json::from_value(solved["result"]["map"].clone())?;
    Ok((
        report(name, frames, &solved["result"], &s, with_reference),
        map,
    ))
}

/// Streams every frame of the scenario's robot; returns how many.
async fn drive(s: &Scenario, grpc: std::net::SocketAddr, token: &str) -> anyhow::Result<usize> {
    let palette = calibrate_colours(s)?;
    let mut agent = SimAgent::with_palette(s, asterism_server::store::now_ns(), None, palette)?;
    let hello = asterism_edge::cli::simulate::hello("robot-0", &agent, s);
    let mut session = link::open(grpc, token, hello).await?;
    let mut n = 0;
    while let Some(frame) = agent.next_frame()? {
        session.observe(frame.observation).await?;
        session.answers().await?;
        n += 1;
    }
    Ok(n)
}

fn xyz(v: &Value) -> Vector3<f64> {
    let f = |k: &str| v[k].as_f64().unwrap_or(f64::NAN);
    Vector3::new(f("x"), f("y"), f("z"))
}

fn rms(pairs: &[(Vector3<f64>, Vector3<f64>)]) -> f64 {
    (pairs
        .iter()
        .map(|(a, b)| (a - b).norm_squared())
        .sum::<f64>()
        / pairs.len().max(1) as f64)
        .sqrt()
}

/// Compares a solved survey with the lab's truth.
fn report(
    name: String,
    frames: usize,
    result: &Value,
    s: &Scenario,
    anchored: bool,
) -> SurveyRunReport {
    let leds: Vec<(String, String, Vector3<f64>, f64)> = result["leds"]
        .as_array()
        .map(|a| {
            a.iter()
                .map(|l| {
                    let sigma = l["sigma_m"].as_array().map_or(f64::NAN, |s| {
                        s.iter()
                            .map(|v| v.as_f64().unwrap_or(0.0).powi(2))
                            .sum::<f64>()
                    });
                    (
                        l["landmark"].as_str().unwrap_or("").to_owned(),
                        l["colour"].as_str().unwrap_or("").to_owned(),
                        xyz(l),
                        sigma,
                    )
                })
                .collect()
        })
        .unwrap_or_default();
    // The truth is where the LEDs are installed: the map document plus its survey error.
    let doc = &s.map_document;
    let truth: Vec<(&str, &str, Vector3<f64>)> = asterism_edge::sim::render::installed_leds(s)
        .into_iter()
        .map(|(l, i, p)| {
            (
                doc.landmarks[l].id.as_str(),
                doc.landmarks[l].leds[i].colour.as_str(),
                p,
            )
        })
        .collect();
    // Without an anchor the map is in the robot's start frame: placed at the robot's true start
    // to pair its LEDs with the truth; then measured both ways from the pairs.
    let positions: Vec<Vector3<f64>> = leds.iter().map(|l| l.2).collect();
    let [x, y, theta] = s.robot.start;
    let coarse = (!anchored).then(|| asterism_model::Pose2::new(x, y, theta));
    let placed = |p: &Vector3<f64>| coarse.as_ref().map_or(*p, |t| group::transform_point(t, p));
    let pairs: Vec<(Vector3<f64>, Vector3<f64>, &str)> = leds
        .iter()
        .zip(&positions)
        .filter_map(|((_, colour, _, _), p)| {
            let q = placed(p);
            truth
                .iter()
                .filter(|t| t.1 == colour)
                .min_by(|a, b| (a.2 - q).norm().total_cmp(&(b.2 - q).norm()))
                .map(|t| (*p, t.2, t.0))
        })
        .collect();
    let frame_pairs: Vec<_> = pairs.iter().map(|(p, t, _)| (placed(p), *t)).collect();
    let (from, to): (Vec<_>, Vec<_>) = pairs.iter().map(|(p, t, _)| (*p, *t)).unzip();
    let shape_pairs: Vec<_> = group::rigid_2d(&from, &to)
        .map(|fit| {
            pairs
                .iter()
                .map(|(p, t, _)| (group::transform_point(&fit, p), *t))
                .collect()
        })
        .unwrap_or_default();
    SurveyRunReport {
        name,
        frames,
        keyframes: result["keyframes"].as_u64().unwrap_or(0),
        bearings: result["bearings"].as_u64().unwrap_or(0),
        leds: leds.len(),
        landmarks: result["map"]["landmarks"].as_array().map_or(0, |a| a.len()),
        landmarks_whole: whole(&leds, &pairs),
        rms_frame_m: rms(&frame_pairs),
        rms_shape_m: rms(&shape_pairs),
        predicted_m: (leds.iter().map(|l| l.3).sum::<f64>() / leds.len().max(1) as f64).sqrt(),
        solve_s: result["solve_s"].as_f64().unwrap_or(f64::NAN),
        rms_bearing: result["rms_bearing"].as_f64().unwrap_or(f64::NAN),
        fix_error_true_map_m: None,
        fix_error_built_map_m: None,
    }
}

/// True landmarks whose three LEDs each were paired once, all from one surveyed landmark.
fn whole(
    leds: &[(String, String, Vector3<f64>, f64)],
    pairs: &[(Vector3<f64>, Vector3<f64>, &str)],
) -> usize {
    let mut by_truth: std::collections::HashMap<&str, Vec<&str>> = std::collections::HashMap::new();
    for ((surveyed, ..), (_, _, truth)) in leds.iter().zip(pairs) {
        by_truth.entry(truth).or_default().push(surveyed.as_str());
    }
    by_truth
        .values()
        .filter(|v| v.len() == 3 && v.iter().all(|s| *s == v[0]))
        .count()
}

/// The suite's targets.
pub fn targets(runs: &[SurveyRunReport]) -> Vec<Target> {
    let mut out = Vec::new();
    for r in runs {
        if let (Some(t), Some(b)) = (r.fix_error_true_map_m, r.fix_error_built_map_m) {
            out.push(target(
                "survey",
                &format!("{}: static-grid fix error on the surveyed map", r.name),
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
            "0 (25 of 25 whole)",
            format!(
                "{} of 25 whole, {} LEDs, {} landmarks",
                r.landmarks_whole, r.leds, r.landmarks
            ),
            r.landmarks_whole == 25 && r.leds == 75,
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
