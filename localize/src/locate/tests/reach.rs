//! Identification with the robot's IR reach: blobs where a landmark the trigger cannot light
//! would be are not taken for its LEDs when the evidence rests on the prediction (a lone LED, a
//! two-LED match), and are when the landmark's whole geometry is seen.

use asterism_model::CameraMount;
use nalgebra::{Matrix3, Vector3};

use super::sim::{self, assert_accounted, triangle};
use crate::locate::index::{IndexParams, LandmarkIndex};
use crate::locate::{Detection, Identification, IdentifyParams, IrReach, identify};

/// "near" above the robot, "far" 4 m off, both 2.8 m up: 2.4 m above the 0.4 m camera, where a
/// 45° cone reaches 2.4 m sideways.
fn map() -> LandmarkIndex {
    let landmarks = vec![
        triangle("near", 0.0, 0.0, 2.8, [1, 2, 3]),
        triangle("far", 4.0, 0.0, 2.8, [4, 5, 6]),
    ];
    LandmarkIndex::new(landmarks, &IndexParams::default()).unwrap()
}

fn mount() -> CameraMount {
    sim::mount(0.1, 0.0, 0.4)
}

fn params(reach: bool) -> IdentifyParams {
    IdentifyParams {
        ir_reach: reach.then_some(IrReach {
            range_m: 10.0,
            cone_half_angle_rad: 45f64.to_radians(),
        }),
        ..IdentifyParams::default()
    }
}

const POSE: Vector3<f64> = Vector3::new(0.3, 0.1, 0.2);

/// Blobs exactly where these LEDs of `idx` would be, seen from [`POSE`].
fn blobs(idx: &LandmarkIndex, picks: &[(usize, usize)]) -> Vec<Detection> {
    let leds: Vec<_> = picks
        .iter()
        .map(|&(l, i)| &idx.landmark(l).leds[i])
        .collect();
    sim::observe(&POSE, &mount(), &leds, 0.001, None)
}

fn run(dets: &[Detection], predicted: bool, reach: bool) -> Identification {
    let cov = Matrix3::from_diagonal(&Vector3::new(0.05f64.powi(2), 0.05f64.powi(2), 0.01));
    let pred = predicted.then_some((&POSE, &cov));
    let id = identify(&map(), dets, &mount(), pred, &params(reach));
    assert_accounted(&id, dets.len());
    id
}

#[test]
fn a_lone_blob_under_a_dark_landmark_is_not_its_led() {
    let idx = map();
    let far = blobs(&idx, &[(1, 1)]);
    let taken = run(&far, true, false);
    assert_eq!(taken.points.len(), 1, "without the reach it is taken");
    assert_eq!(taken.points[0].landmark, 1);
    let refused = run(&far, true, true);
    assert!(refused.points.is_empty());
    assert_eq!(refused.rejected.lone, 1);
    // The landmark above the robot can be lit: its lone LED is still taken.
    let near = run(&blobs(&idx, &[(0, 2)]), true, true);
    assert_eq!(near.points.len(), 1);
    assert_eq!((near.points[0].landmark, near.points[0].led), (0, 2));
}

#[test]
fn a_two_led_match_to_a_dark_landmark_is_gated_a_whole_one_is_kept() {
    let idx = map();
    let two = blobs(&idx, &[(1, 0), (1, 1)]);
    assert_eq!(run(&two, true, false).sightings.len(), 1);
    let gated = run(&two, true, true);
    assert!(gated.sightings.is_empty());
    assert_eq!(gated.rejected.gated, 2);
    // Without a prediction there is no position to judge the reach from.
    assert_eq!(run(&two, false, true).sightings.len(), 1);
    // All three LEDs with their distances are evidence of their own (a robot carried off must
    // still find its landmarks).
    let whole = run(&blobs(&idx, &[(1, 0), (1, 1), (1, 2)]), true, true);
    assert_eq!(whole.sightings.len(), 1);
    assert_eq!(whole.sightings[0].landmark, 1);
}
