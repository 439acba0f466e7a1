//! Between the survey estimator and the API: recorded frames into its input, its estimate into a
//! proposed map document with each LED's uncertainty and the differences from the current map.

use asterism_localize::locate::{Detection, MapLandmark, MapLed, palette_of};
use asterism_localize::survey::checks;
use asterism_localize::survey::group::{self, centroid};
use asterism_localize::survey::{Survey, SurveyFrame, SurveyParams, SurveyedLed};
use asterism_model::Pose2;
use asterism_model::map::{Landmark, Led, MapDocument};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::store::SurveyFrameRow;

/// One surveyed LED with its uncertainty.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct SurveyedLedView {
    /// The proposal's landmark it belongs to.
    pub landmark: String,
    /// Palette colour.
    pub colour: String,
    /// Position (map frame), metres.
    pub x: f64,
    pub y: f64,
    pub z: f64,
    /// 1-σ of x, y and z from the estimate's covariance, metres.
    pub sigma_m: [f64; 3],
    /// The horizontal covariance `[xx, xy, yy]`, m² (the map page draws its 2σ ellipse).
    #[serde(default)]
    pub cov_xy_m2: [f64; 3],
    /// Bearings of it the estimate used.
    pub sightings: usize,
}

/// A robot's camera tilt as the survey estimated it.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct SurveyedTiltView {
    /// Robot id.
    pub robot: String,
    /// The correction about the robot's x axis (roll), degrees.
    pub roll_deg: f64,
    /// ... about its y axis (pitch), degrees.
    pub pitch_deg: f64,
    /// 1-σ of each, degrees.
    pub sigma_deg: [f64; 2],
}

/// How a landmark of the proposal differs from the current map.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct LandmarkChange {
    /// Landmark id (the current map's, a reference's, or a new `survey-N`).
    pub landmark: String,
    /// `added`, `moved`, `unchanged` (moved less than 1 cm) or `not_seen` (in the map, not found
    /// by the survey; kept in the proposal as it was).
    pub change: String,
    /// How far its centroid moved, metres (0 for `added` and `not_seen`).
    pub moved_m: f64,
}

/// A solved survey.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct SurveyResultView {
    /// The map as surveyed: what `apply` stores.
    pub map: MapDocument,
    /// Every surveyed LED with its uncertainty.
    pub leds: Vec<SurveyedLedView>,
    /// Differences from the map at solve time.
    pub changes: Vec<LandmarkChange>,
    /// The map version the solve read: `changes` are against it, and `apply` refuses the
    /// proposal once the map has another version (solve again). Absent from proposals stored
    /// before the version was recorded, which `apply` refuses too.
    #[serde(default)]
    pub map_version: Option<i64>,
    /// The reference landmarks found, which anchor the frame; empty: the survey was started
    /// without references and the frame is the first robot's start (a survey with references
    /// that found none of them fails instead).
    pub anchored_to: Vec<String>,
    /// The references the survey did not find (the frame rests on the others).
    #[serde(default)]
    pub references_not_seen: Vec<String>,
    /// Robots that recorded but never relocalized on the map the others built (no whole landmark
    /// of it seen): their frames are left out of the estimate.
    #[serde(default)]
    pub unplaced_robots: Vec<String>,
    /// Robots whose frames the estimate used.
    #[serde(default)]
    pub robots: usize,
    /// Each used robot's camera tilt, estimated with the map (the bearings' correction).
    #[serde(default)]
    pub camera_tilts: Vec<SurveyedTiltView>,
    /// Keyframes the estimate used.
    pub keyframes: usize,
    /// Bearings it used.
    pub bearings: usize,
    /// RMS bearing residual in units of the bearings' σ (≈ 1 when they are right).
    pub rms_bearing: f64,
    /// Bearings more than 3 σ off.
    pub outliers: usize,
    /// Solver iterations.
    pub iterations: usize,
    /// Wall time of the solve, seconds.
    pub solve_s: f64,
}

/// The map's landmarks in the estimator's terms (palette indices).
pub fn map_landmarks(doc: &MapDocument) -> Vec<MapLandmark> {
    asterism_localize::locate::map_landmarks(doc, &palette_of(doc))
}

/// Recorded rows as the estimator's frames (robots numbered in the order their rows come, which
/// the store sorts by robot id; LEDs of colours not in the palette left out). Returns the frames
/// and the robot ids.
pub fn frames(rows: &[SurveyFrameRow], doc: &MapDocument) -> (Vec<SurveyFrame>, Vec<String>) {
    let palette = palette_of(doc);
    let mut robots: Vec<String> = Vec::new();
    let frames = rows
        .iter()
        .map(|r| {
            if robots.last() != Some(&r.robot_id) {
                robots.push(r.robot_id.clone());
            }
            SurveyFrame {
                robot: robots.len() - 1,
                odometry: Pose2::new(r.odom[0], r.odom[1], r.odom[2]),
                camera: Vector3::from(r.camera),
                detections: r
                    .leds
                    .iter()
                    .filter_map(|(colour, x, y, z, sigma)| {
                        Some(Detection {
                            bearing: Vector3::new(*x, *y, *z),
                            colour: *palette.get(colour)?,
                            area_px: 0.0,
                            sigma_rad: *sigma,
                        })
                    })
                    .collect(),
            }
        })
        .collect();
    (frames, robots)
}

/// The estimator's settings for `doc`: its landmark spread, and new LEDs first placed at
/// `ceiling_height_m`, else at the references' mean height, else 3 m.
pub fn params(
    doc: &MapDocument,
    references: &[MapLandmark],
    ceiling_height_m: Option<f64>,
) -> SurveyParams {
    let zs: Vec<f64> = references
        .iter()
        .flat_map(|l| &l.leds)
        .map(|d| d.position.z)
        .collect();
    let mean = (!zs.is_empty()).then(|| zs.iter().sum::<f64>() / zs.len() as f64);
    SurveyParams {
        landmark_spread_m: doc.max_led_spread_m,
        height_guess_m: ceiling_height_m.or(mean).unwrap_or(3.0),
        ..SurveyParams::default()
    }
}

/// Names each surveyed landmark: a matched reference's id, else the id of the current landmark
/// of the same colours and shape within 0.5 m, else a new `survey-N`.
fn names(survey: &Survey, current: &[MapLandmark], references: &[MapLandmark]) -> Vec<String> {
    let colours: Vec<u16> = survey.leds.iter().map(|l| l.colour).collect();
    let positions: Vec<Vector3<f64>> = survey.leds.iter().map(|l| l.position).collect();
    let groups: Vec<Vec<usize>> = survey.landmarks.iter().map(|l| l.leds.clone()).collect();
    let mut names: Vec<Option<String>> = survey
        .landmarks
        .iter()
        .map(|l| l.reference.map(|r| references[r].id.clone()))
        .collect();
    for m in group::match_references(&groups, &colours, &positions, current, 0.03) {
        let c = centroid(
            &m.pairs
                .iter()
                .map(|&(b, _)| MapLed {
                    colour: 0,
                    position: positions[b],
                })
                .collect::<Vec<_>>(),
        );
        let near = (c - centroid(&current[m.reference].leds)).norm() <= 0.5;
        if near
            && names[m.group].is_none()
            && !names.contains(&Some(current[m.reference].id.clone()))
        {
            names[m.group] = Some(current[m.reference].id.clone());
        }
    }
    let mut n = 0;
    names
        .into_iter()
        .map(|name| {
            name.unwrap_or_else(|| {
                loop {
                    n += 1;
                    let id = format!("survey-{n}");
                    if !current.iter().any(|l| l.id == id) {
                        break id;
                    }
                }
            })
        })
        .collect()
}

/// The proposal: the surveyed landmarks (named), then the current ones the survey did not find.
/// `robots` are the recording robots' ids, as [`frames`] numbered them.
pub fn proposal(
    doc: &MapDocument,
    survey: &Survey,
    references: &[MapLandmark],
    robots: &[String],
    solve_s: f64,
) -> SurveyResultView {
    let current = map_landmarks(doc);
    let names = names(survey, &current, references);
    let anchored_to: Vec<String> = survey
        .landmarks
        .iter()
        .filter_map(|l| l.reference.map(|r| references[r].id.clone()))
        .collect();
    let reference_ids: Vec<String> = references.iter().map(|r| r.id.clone()).collect();
    let (map, leds, changes) = surveyed_map(doc, survey, &current, &names);
    SurveyResultView {
        map,
        leds,
        changes,
        map_version: None,
        anchored_to: anchored_to.clone(),
        references_not_seen: checks::references_not_seen(&reference_ids, &anchored_to),
        unplaced_robots: survey
            .unplaced_robots
            .iter()
            .map(|&r| robots.get(r).cloned().unwrap_or_else(|| format!("#{r}")))
            .collect(),
        robots: robots.len() - survey.unplaced_robots.len(),
        camera_tilts: camera_tilts(survey, robots),
        keyframes: survey.poses.len(),
        bearings: survey.bearings,
        rms_bearing: survey.rms_bearing,
        outliers: survey.outliers,
        iterations: survey.iterations,
        solve_s,
    }
}

/// The proposed document of `doc` surveyed as `survey` (its landmarks named `names`, then the
/// `current` ones it did not find), every surveyed LED, and each landmark's change.
fn surveyed_map(
    doc: &MapDocument,
    survey: &Survey,
    current: &[MapLandmark],
    names: &[String],
) -> (MapDocument, Vec<SurveyedLedView>, Vec<LandmarkChange>) {
    let colour = |c: u16| doc.palette.get(usize::from(c)).cloned().unwrap_or_default();
    let mut map = MapDocument {
        landmarks: Vec::new(),
        ..doc.clone()
    };
    let (mut leds, mut changes) = (Vec::new(), Vec::new());
    for (landmark, name) in survey.landmarks.iter().zip(names) {
        let mut out = Landmark {
            id: name.clone(),
            leds: Vec::new(),
        };
        for &l in &landmark.leds {
            let s = &survey.leds[l];
            out.leds.push(Led {
                colour: colour(s.colour),
                x: s.position.x,
                y: s.position.y,
                z: s.position.z,
            });
            leds.push(led_view(name, s, colour(s.colour)));
        }
        changes.push(change(&out, current));
        map.landmarks.push(out);
    }
    for (old, doc_landmark) in current.iter().zip(&doc.landmarks) {
        if !names.contains(&old.id) {
            changes.push(LandmarkChange {
                landmark: old.id.clone(),
                change: "not_seen".into(),
                moved_m: 0.0,
            });
            map.landmarks.push(doc_landmark.clone());
        }
    }
    (map, leds, changes)
}

/// One surveyed LED as the proposal shows it, with its σ and horizontal covariance.
fn led_view(landmark: &str, s: &SurveyedLed, colour: String) -> SurveyedLedView {
    SurveyedLedView {
        landmark: landmark.to_owned(),
        colour,
        x: s.position.x,
        y: s.position.y,
        z: s.position.z,
        sigma_m: [0, 1, 2].map(|i| s.covariance[(i, i)].max(0.0).sqrt()),
        cov_xy_m2: [
            s.covariance[(0, 0)],
            s.covariance[(0, 1)],
            s.covariance[(1, 1)],
        ],
        sightings: s.sightings,
    }
}

/// The camera tilt estimated for each placed robot, in degrees with σ; `robots` names them.
fn camera_tilts(survey: &Survey, robots: &[String]) -> Vec<SurveyedTiltView> {
    survey
        .tilts
        .iter()
        .enumerate()
        .filter(|(r, _)| !survey.unplaced_robots.contains(r))
        .map(|(r, (t, cov))| {
            let ([roll_deg, pitch_deg], sigma_deg) =
                asterism_localize::locate::tilt::degrees(t, cov);
            SurveyedTiltView {
                robot: robots.get(r).cloned().unwrap_or_else(|| format!("#{r}")),
                roll_deg,
                pitch_deg,
                sigma_deg,
            }
        })
        .collect()
}

fn change(surveyed: &Landmark, current: &[MapLandmark]) -> LandmarkChange {
    let c = surveyed
        .leds
        .iter()
        .map(|d| Vector3::new(d.x, d.y, d.z))
        .sum::<Vector3<f64>>()
        / surveyed.leds.len().max(1) as f64;
    match current.iter().find(|l| l.id == surveyed.id) {
        None => LandmarkChange {
            landmark: surveyed.id.clone(),
            change: "added".into(),
            moved_m: 0.0,
        },
        Some(old) => {
            let moved = (c - centroid(&old.leds)).norm();
            let change = if moved < 0.01 { "unchanged" } else { "moved" };
            LandmarkChange {
                landmark: surveyed.id.clone(),
                change: change.into(),
                moved_m: moved,
            }
        }
    }
}
