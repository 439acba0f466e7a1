//! Stray light told from LEDs by blob area: a lamp's blob is many times an LED's.

use nalgebra::{Matrix3, Vector3};

use super::identify::{SIGMA, mount, run};
use super::sim::{self, assert_pose, triangle};
use crate::locate::index::{IndexParams, LandmarkIndex};
use crate::locate::{Detection, IdentifyParams};

/// Detections of landmark `l`'s LEDs `which`, seen from `pose`, each of `area_px`.
fn leds_of(
    idx: &LandmarkIndex,
    pose: &Vector3<f64>,
    l: usize,
    which: &[usize],
    area_px: f32,
) -> Vec<Detection> {
    let leds: Vec<_> = which.iter().map(|&i| &idx.landmark(l).leds[i]).collect();
    let mut dets = sim::observe(pose, &mount(), &leds, SIGMA, None);
    for d in &mut dets {
        d.area_px = area_px;
    }
    dets
}

/// A blob of `colour` and `area_px` where the ceiling (2.8 m) holds `at`.
fn blob(pose: &Vector3<f64>, at: (f64, f64), colour: u16, area_px: f32) -> Detection {
    let p = Vector3::new(at.0, at.1, 2.8);
    let mut d = sim::detection(sim::bearing_to(pose, &mount(), &p), colour, SIGMA);
    d.area_px = area_px;
    d
}

#[test]
fn a_lamp_that_completes_another_landmarks_triangle_is_not_its_led() {
    // Landmark "b" is (2, 2, 2) at the corners (4, 0), (4.2, 0), (4, 0.15) — the triangle's own
    // shape; "a" is (1, 2, 2) there at the origin. With a's colour-1 LED hidden, a colour-2 lamp
    // blob at a's colour-1 corner makes the cluster look like b whole.
    let idx = LandmarkIndex::new(
        vec![
            triangle("a", 0.0, 0.0, 2.8, [1, 2, 2]),
            triangle("b", 4.0, 0.0, 2.8, [2, 2, 2]),
        ],
        &IndexParams::default(),
    )
    .unwrap();
    let pose = Vector3::new(0.3, -0.2, 0.4);
    let corner = idx.landmark(0).leds[0].position;
    let scene = |lamp_area: f32| {
        let mut dets = leds_of(&idx, &pose, 0, &[1, 2], 10.0);
        dets.push(blob(&pose, (corner.x, corner.y), 2, lamp_area));
        dets
    };
    // A blob of an LED's size there is b seen whole: taken, as a landmark seen whole always is.
    let id = run(&idx, &scene(12.0), None);
    assert_eq!(id.sightings.len(), 1);
    assert_eq!(id.sightings[0].landmark, 1);
    // Twelve times the LEDs' area: not one landmark's three LEDs, so the cluster is retried without
    // each blob and the two real LEDs give a, the lamp left out.
    let prediction = (pose, Matrix3::from_diagonal_element(0.01));
    let id = run(&idx, &scene(120.0), Some((&prediction.0, &prediction.1)));
    assert_eq!(id.sightings.len(), 1, "{id:?}");
    assert_eq!(id.sightings[0].landmark, 0);
    assert_eq!(id.sightings[0].pairs.len(), 2);
    assert_pose(&id.sightings[0].fix.pose, &pose, 1e-9, 1e-9);
}

#[test]
fn a_lone_blob_many_times_the_frames_leds_is_not_taken_as_an_led() {
    let idx = LandmarkIndex::new(
        vec![
            triangle("a", 0.0, 0.0, 2.8, [1, 2, 3]),
            triangle("b", 1.6, 0.0, 2.8, [4, 5, 6]),
        ],
        &IndexParams::default(),
    )
    .unwrap();
    let pose = Vector3::new(0.5, 0.1, 0.2);
    let cov = Matrix3::from_diagonal(&Vector3::new(0.01, 0.01, 0.003));
    let at = idx.landmark(1).leds[1].position;
    // Landmark a whole (LED blobs of 10 px) and one blob of b's colour 5 where b's LED is.
    let scene = |area: f32| {
        let mut dets = leds_of(&idx, &pose, 0, &[0, 1, 2], 10.0);
        dets.push(blob(&pose, (at.x, at.y), 5, area));
        dets
    };
    // 40 px is four times the frame's LEDs: still an LED (a nearer, brighter one).
    let id = run(&idx, &scene(40.0), Some((&pose, &cov)));
    assert_eq!((id.sightings.len(), id.points.len()), (1, 1));
    assert_eq!((id.points[0].landmark, id.points[0].led), (1, 1));
    // 41 px is more: stray light, counted as a bad area.
    let id = run(&idx, &scene(41.0), Some((&pose, &cov)));
    assert_eq!((id.sightings.len(), id.points.len()), (1, 0));
    assert_eq!(id.rejected.bad_area, 1);
    // Without a landmark in the frame there is no LED to compare with: the blob is gated alone.
    let dets = vec![blob(&pose, (at.x, at.y), 5, 400.0)];
    let id = run(&idx, &dets, Some((&pose, &cov)));
    assert_eq!(id.points.len(), 1);
}

#[test]
fn the_area_ratio_is_refused_below_one_by_name() {
    let params = IdentifyParams {
        max_area_ratio: 0.5,
        ..IdentifyParams::default()
    };
    let e = params.validate().unwrap_err();
    assert_eq!(
        (e.field, e.rule),
        ("max_area_ratio", "must be finite and >= 1")
    );
}
