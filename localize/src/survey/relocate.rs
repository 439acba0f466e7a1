//! Relocalization: a robot whose start is unknown is placed in the survey's frame from the map
//! built so far. The mapped LEDs are grouped into landmarks and indexed like a map
//! ([`LandmarkIndex`]); the robot's frames are scanned in time order until one sees whole built
//! landmarks, identified by colours and shape ([`identify`]) with a pose fix that every sighting
//! of the frame agrees with. That pose is carried back through the robot's odometry to its first
//! frame.

use asterism_model::{CameraMount, Pose2, wrap_angle};
use nalgebra::Vector3;

use super::{SurveyFrame, SurveyParams, group};
use crate::locate::{
    Identification, IdentifyParams, IndexParams, LandmarkIndex, MAX_LEDS_PER_LANDMARK, MapLandmark,
    MapLed, identify,
};

/// Largest distance between a sighting's own fix and the frame's combined fix, metres: beyond
/// it the frame allows two poses and is refused.
const AGREE_M: f64 = 0.05;
/// Largest heading difference between a sighting's fix and the combined one, radians.
const AGREE_RAD: f64 = 0.05;
/// Fewest LEDs of whole built landmarks a frame must show to place a robot.
const MIN_LEDS: usize = 3;

/// The built landmarks as map landmarks (ids `built-N`): groups of the mapped LEDs within the
/// landmark spread that a map could hold (2 to [`MAX_LEDS_PER_LANDMARK`] LEDs, not coincident,
/// not too tall).
fn built_landmarks(
    positions: &[Vector3<f64>],
    colours: &[u16],
    params: &SurveyParams,
    index: &IndexParams,
) -> Vec<MapLandmark> {
    group::landmarks(positions, params.landmark_spread_m)
        .into_iter()
        .filter(|g| (2..=MAX_LEDS_PER_LANDMARK).contains(&g.len()))
        .enumerate()
        .map(|(n, g)| MapLandmark {
            id: format!("built-{n}"),
            leds: g
                .iter()
                .map(|&l| MapLed {
                    colour: colours[l],
                    position: positions[l],
                })
                .collect(),
        })
        .filter(|lm| LandmarkIndex::new(vec![lm.clone()], index).is_ok())
        .collect()
}

/// The pose at its first frame (survey frame) of a robot placed on the map whose LEDs are
/// `positions` (survey frame, metres) with `colours`, from the first of its `frames` that sees
/// whole built landmarks; `None` if no frame does.
pub(super) fn relocalize(
    positions: &[Vector3<f64>],
    colours: &[u16],
    frames: &[SurveyFrame],
    params: &SurveyParams,
) -> Option<Pose2> {
    let index_params = IndexParams::default();
    let landmarks = built_landmarks(positions, colours, params, &index_params);
    if landmarks.is_empty() {
        return None;
    }
    let index = LandmarkIndex::new(landmarks, &index_params).ok()?;
    // The survey's detections carry no blob area: accept any.
    let identify_params = IdentifyParams {
        min_area_px: 0.0,
        max_area_px: f32::INFINITY,
        ..IdentifyParams::default()
    };
    let first = frames.first()?;
    frames.iter().find_map(|frame| {
        let mount = CameraMount::at(frame.camera);
        let found = identify(&index, &frame.detections, &mount, None, &identify_params);
        let pose = frame_fix(&index, &found)?;
        // start = pose ∘ (odometry_k⁻¹ ∘ odometry_0)
        Some(pose.compose(&first.odometry.relative_to(&frame.odometry)))
    })
}

/// The frame's pose when it shows at least [`MIN_LEDS`] LEDs of whole built landmarks and every
/// landmark it identified gives the same pose as all of them together.
fn frame_fix(index: &LandmarkIndex, found: &Identification) -> Option<Pose2> {
    let whole: usize = found
        .sightings
        .iter()
        .filter(|s| s.pairs.len() == index.landmark(s.landmark).leds.len())
        .map(|s| s.pairs.len())
        .sum();
    if whole < MIN_LEDS {
        return None;
    }
    let combined = found.combined?.pose;
    let agree = found.sightings.iter().all(|s| {
        let d = s.fix.pose - combined;
        d.xy().norm() <= AGREE_M && wrap_angle(d.z).abs() <= AGREE_RAD
    });
    agree.then(|| Pose2::new(combined.x, combined.y, combined.z))
}
