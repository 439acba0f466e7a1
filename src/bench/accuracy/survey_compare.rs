//! How a solved survey compares with the site: its LEDs paired with where the simulator
//! installed them (the map document plus its survey error), in the map's frame and after a planar
//! fit onto the truth (the map's shape), and the landmarks found whole.

use asterism_edge::sim::scenario::Scenario;
use asterism_localize::survey::group;
use asterism_model::map::MapDocument;
use nalgebra::Vector3;
use serde_json::Value;

use serde::Serialize;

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
    /// True landmarks found exactly once with all their LEDs.
    pub landmarks_whole: usize,
    /// The site's landmarks and LEDs.
    pub true_landmarks: usize,
    pub true_leds: usize,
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
    /// Mean localization error on the site's own map, m: the static grid's fixes in the lab (first
    /// run only), the EKF along the path in `abcba`.
    pub fix_error_true_map_m: Option<f64>,
    /// ... and on this run's surveyed map, m.
    pub fix_error_built_map_m: Option<f64>,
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

/// Compares a solved survey with the site's truth.
pub(super) fn report(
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
    // (surveyed position, true position, true landmark, surveyed landmark).
    let pairs: Vec<(Vector3<f64>, Vector3<f64>, &str, &str)> = leds
        .iter()
        .zip(&positions)
        .filter_map(|((surveyed, colour, _, _), p)| {
            let q = placed(p);
            truth
                .iter()
                .filter(|t| t.1 == colour)
                .min_by(|a, b| (a.2 - q).norm().total_cmp(&(b.2 - q).norm()))
                .map(|t| (*p, t.2, t.0, surveyed.as_str()))
        })
        .collect();
    let frame_pairs: Vec<_> = pairs.iter().map(|(p, t, ..)| (placed(p), *t)).collect();
    let (from, to): (Vec<_>, Vec<_>) = pairs.iter().map(|(p, t, ..)| (*p, *t)).unzip();
    let shape_pairs: Vec<_> = group::rigid_2d(&from, &to)
        .map(|fit| {
            pairs
                .iter()
                .map(|(p, t, ..)| (group::transform_point(&fit, p), *t))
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
        landmarks_whole: whole(&pairs, doc),
        true_landmarks: doc.landmarks.len(),
        true_leds: doc.landmarks.iter().map(|l| l.leds.len()).sum(),
        rms_frame_m: rms(&frame_pairs),
        rms_shape_m: rms(&shape_pairs),
        predicted_m: (leds.iter().map(|l| l.3).sum::<f64>() / leds.len().max(1) as f64).sqrt(),
        solve_s: result["solve_s"].as_f64().unwrap_or(f64::NAN),
        rms_bearing: result["rms_bearing"].as_f64().unwrap_or(f64::NAN),
        fix_error_true_map_m: None,
        fix_error_built_map_m: None,
    }
}

/// True landmarks whose LEDs each were paired once, all from one surveyed landmark.
fn whole(pairs: &[(Vector3<f64>, Vector3<f64>, &str, &str)], doc: &MapDocument) -> usize {
    let mut by_truth: std::collections::HashMap<&str, Vec<&str>> = std::collections::HashMap::new();
    for (_, _, truth, surveyed) in pairs {
        by_truth.entry(truth).or_default().push(surveyed);
    }
    by_truth
        .iter()
        .filter(|(truth, v)| {
            let n = doc
                .landmarks
                .iter()
                .find(|l| l.id == **truth)
                .map_or(0, |l| l.leds.len());
            v.len() == n && v.iter().all(|s| *s == v[0])
        })
        .count()
}
