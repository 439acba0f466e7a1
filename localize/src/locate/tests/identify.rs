use asterism_model::CameraMount;
use nalgebra::{Matrix3, Vector3};

use super::sim::{self, assert_accounted, assert_pose, landmark, triangle};
use crate::locate::index::{IndexParams, LandmarkIndex};
use crate::locate::{Detection, Identification, IdentifyParams, MapLandmark, MapLed, identify};

pub(super) const SIGMA: f64 = 0.001;

fn index(landmarks: Vec<MapLandmark>) -> LandmarkIndex {
    LandmarkIndex::new(landmarks, &IndexParams::default()).unwrap()
}

pub(super) fn mount() -> CameraMount {
    sim::mount(0.1, 0.0, 0.4)
}

fn leds<'a>(idx: &'a LandmarkIndex, picks: &[(usize, usize)]) -> Vec<&'a MapLed> {
    picks
        .iter()
        .map(|&(l, i)| &idx.landmark(l).leds[i])
        .collect()
}

fn all_leds(idx: &LandmarkIndex, landmarks: &[usize]) -> Vec<(usize, usize)> {
    landmarks
        .iter()
        .flat_map(|&l| (0..idx.landmark(l).leds.len()).map(move |i| (l, i)))
        .collect()
}

pub(super) fn run(
    idx: &LandmarkIndex,
    dets: &[Detection],
    pred: Option<(&Vector3<f64>, &Matrix3<f64>)>,
) -> Identification {
    let id = identify(idx, dets, &mount(), pred, &IdentifyParams::default());
    assert_accounted(&id, dets.len());
    id
}

fn cov(sxy: f64, sth: f64) -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(sxy * sxy, sxy * sxy, sth * sth))
}

/// Four landmarks with disjoint colour sets, 4 m apart, at 2.8 m.
fn unique_map() -> LandmarkIndex {
    index(vec![
        triangle("a", 0.0, 0.0, 2.8, [1, 2, 3]),
        triangle("b", 4.0, 0.0, 2.8, [4, 5, 6]),
        triangle("c", 0.0, 4.0, 2.8, [7, 8, 9]),
        triangle("d", 4.0, 4.0, 2.8, [10, 11, 12]),
    ])
}

#[test]
fn identifies_unique_signatures_exactly() {
    let idx = unique_map();
    for (l, pose) in [
        (0, Vector3::new(0.3, -0.2, 0.4)),
        (3, Vector3::new(3.5, 4.6, -2.9)),
    ] {
        let picks = all_leds(&idx, &[l]);
        let dets = sim::observe(&pose, &mount(), &leds(&idx, &picks), SIGMA, None);
        let id = run(&idx, &dets, None);
        assert_eq!(id.sightings.len(), 1);
        let s = &id.sightings[0];
        assert_eq!(s.landmark, l);
        assert_eq!(s.pairs, vec![(0, 0), (1, 1), (2, 2)]);
        assert_pose(&s.fix.pose, &pose, 1e-9, 1e-9);
        assert_pose(&id.combined.unwrap().pose, &pose, 1e-9, 1e-9);
        assert_eq!(id.rejected.total(), 0);
    }
}

#[test]
fn noisy_bearings_never_misidentify() {
    let idx = unique_map();
    let mut rng = sim::rng(7);
    for k in 0..200 {
        let l = k % 4;
        let c = idx.landmark(l).leds[0].position;
        let pose = Vector3::new(
            c.x + 1.6 * (sim::normal(&mut rng) * 0.5),
            c.y + 0.8 * sim::normal(&mut rng),
            3.0 * sim::normal(&mut rng),
        );
        let dets = sim::observe(
            &pose,
            &mount(),
            &leds(&idx, &all_leds(&idx, &[l])),
            SIGMA,
            Some(&mut rng),
        );
        let id = run(&idx, &dets, None);
        assert!(
            id.sightings.iter().all(|s| s.landmark == l),
            "frame {k}: {:?}",
            id.sightings
        );
        let s = id
            .sightings
            .first()
            .unwrap_or_else(|| panic!("frame {k}: {:?}", id.rejected));
        assert_pose(&s.fix.pose, &pose, 0.15, 0.05);
        // The error is consistent with the fix's own covariance (χ²₃ 99.99 % ≈ 21.1).
        let mut e = s.fix.pose - pose;
        e.z = asterism_model::wrap_angle(e.z);
        let d2 = e.dot(&s.fix.cov.cholesky().unwrap().solve(&e));
        assert!(d2 < 21.1, "frame {k}: d² = {d2}");
    }
}

/// a and b: same colours, same geometry, 6 m apart; the robot is under a.
fn twins() -> (LandmarkIndex, Vector3<f64>, Vec<Detection>) {
    let idx = index(vec![
        triangle("a", 0.0, 0.0, 2.8, [1, 2, 3]),
        triangle("b", 6.0, 0.0, 2.8, [1, 2, 3]),
    ]);
    let pose = Vector3::new(0.4, 0.1, 0.8);
    let dets = sim::observe(
        &pose,
        &mount(),
        &leds(&idx, &all_leds(&idx, &[0])),
        SIGMA,
        Some(&mut sim::rng(3)),
    );
    (idx, pose, dets)
}

#[test]
fn same_signature_is_refused_without_prediction() {
    let (idx, _, dets) = twins();
    assert_eq!(idx.signature_twins(0), &[0, 1]);
    let id = run(&idx, &dets, None);
    assert!(id.sightings.is_empty() && id.combined.is_none());
    assert_eq!(id.rejected.ambiguous, 3);
    let nan = Vector3::new(f64::NAN, 0.0, 0.0);
    let id = run(&idx, &dets, Some((&nan, &cov(0.5, 0.2))));
    assert_eq!(
        id.rejected.ambiguous, 3,
        "a non-finite prediction counts as none"
    );
}

#[test]
fn same_signature_is_resolved_by_prediction() {
    let (idx, pose, dets) = twins();
    let predicted = pose + Vector3::new(0.3, -0.2, 0.1);
    let id = run(&idx, &dets, Some((&predicted, &cov(0.5, 0.2))));
    assert_eq!(id.sightings.len(), 1);
    assert_eq!(id.sightings[0].landmark, 0);
    assert_pose(&id.sightings[0].fix.pose, &pose, 0.03, 0.03);
}

#[test]
fn same_signature_is_refused_when_prediction_sits_between() {
    let (idx, pose, dets) = twins();
    let between = Vector3::new(3.4, 0.1, pose.z);
    // Wide: both inside the gate, neither clearly better. Narrow: both outside the gate.
    for c in [cov(4.0, 0.3), cov(0.3, 0.1)] {
        let id = run(&idx, &dets, Some((&between, &c)));
        assert!(id.sightings.is_empty(), "{:?}", id.sightings);
        assert_eq!(id.rejected.ambiguous, 3);
    }
}

#[test]
fn symmetric_landmark_needs_the_prediction() {
    // Two LEDs of one colour: the assignments differ by a half turn.
    let idx = index(vec![landmark(
        "rr",
        0.0,
        0.0,
        2.8,
        &[(1, 0.0, 0.0), (1, 0.3, 0.0)],
    )]);
    let pose = Vector3::new(0.2, 0.3, 0.4);
    let dets = sim::observe(
        &pose,
        &mount(),
        &leds(&idx, &all_leds(&idx, &[0])),
        SIGMA,
        None,
    );
    assert_eq!(run(&idx, &dets, None).rejected.ambiguous, 2);
    let id = run(&idx, &dets, Some((&pose, &cov(0.5, 0.5))));
    assert_eq!(id.sightings[0].pairs, vec![(0, 0), (1, 1)]);
    assert_pose(&id.sightings[0].fix.pose, &pose, 1e-9, 1e-9);
}

fn lamp(pose: &Vector3<f64>, at: (f64, f64), colour: u16) -> Detection {
    let p = Vector3::new(at.0, at.1, 2.8);
    sim::detection(sim::bearing_to(pose, &mount(), &p), colour, SIGMA)
}

#[test]
fn lamp_next_to_a_landmark_is_left_out() {
    let idx = unique_map();
    let pose = Vector3::new(-0.3, 0.4, 2.0);
    // All three LEDs plus a lamp of colour 1 15 cm beside them: the lamp is dropped as an outlier.
    let mut dets = sim::observe(
        &pose,
        &mount(),
        &leds(&idx, &all_leds(&idx, &[0])),
        SIGMA,
        None,
    );
    dets.push(lamp(&pose, (0.2, 0.15), 1));
    let id = run(&idx, &dets, None);
    assert_eq!(id.sightings.len(), 1);
    assert_eq!(id.sightings[0].pairs, vec![(0, 0), (1, 1), (2, 2)]);
    assert_pose(&id.sightings[0].fix.pose, &pose, 1e-9, 1e-9);
    assert_eq!(id.rejected.outlier, 1);
    // The real colour-1 LED hidden and the lamp in the cluster instead: the lamp does not fit the
    // triangle, and the landmark is identified from its two real LEDs.
    let mut dets = sim::observe(&pose, &mount(), &leds(&idx, &[(0, 1), (0, 2)]), SIGMA, None);
    dets.push(lamp(&pose, (0.12, -0.12), 1));
    let id = run(&idx, &dets, None);
    assert_eq!(id.sightings.len(), 1);
    assert_eq!(id.sightings[0].pairs, vec![(1, 0), (2, 1)]);
    assert_pose(&id.sightings[0].fix.pose, &pose, 1e-9, 1e-9);
    assert_eq!(id.rejected.outlier, 1);
}

#[test]
fn lamp_in_place_of_a_hidden_led_is_a_geometry_reject() {
    // Landmark rg: colour 1 at (0, 0), colour 2 at (0.25, 0). Its colour-1 LED is hidden and a colour-1
    // lamp at (0.10, 0.12) sits 0.19 m from the colour-2 LED: the distance does not fit.
    let rg = || landmark("rg", 0.0, 0.0, 2.8, &[(1, 0.0, 0.0), (2, 0.25, 0.0)]);
    let pose = Vector3::new(0.5, -0.3, 1.0);
    let scene = |idx: &LandmarkIndex| {
        let mut dets = sim::observe(&pose, &mount(), &leds(idx, &[(0, 1)]), SIGMA, None);
        dets.push(lamp(&pose, (0.1, 0.12), 1));
        dets
    };
    let idx = index(vec![rg(), triangle("other", 4.0, 0.0, 2.8, [4, 5, 6])]);
    for pred in [None, Some((&pose, &cov(0.3, 0.1)))] {
        let id = run(&idx, &scene(&idx), pred);
        assert!(id.sightings.is_empty() && id.points.is_empty(), "{id:?}");
        assert_eq!(id.rejected.geometry, 2);
    }
    // Here "other" has colours 1 and 2 0.20 m apart, which the lamp–LED pair mimics (0.19 m). A
    // two-LED match that contradicts the prediction is gated out rather than misidentified.
    let idx = index(vec![rg(), triangle("other", 4.0, 0.0, 2.8, [1, 2, 3])]);
    let id = run(&idx, &scene(&idx), Some((&pose, &cov(0.3, 0.1))));
    assert!(id.sightings.is_empty() && id.points.is_empty(), "{id:?}");
    assert_eq!(id.rejected.gated, 2);
}

#[test]
fn partial_landmark_two_of_three() {
    let idx = unique_map();
    let pose = Vector3::new(4.6, 0.5, -1.2);
    let dets = sim::observe(&pose, &mount(), &leds(&idx, &[(1, 2), (1, 0)]), SIGMA, None);
    let id = run(&idx, &dets, None);
    assert_eq!(id.sightings.len(), 1);
    assert_eq!(
        (id.sightings[0].landmark, id.sightings[0].pairs.clone()),
        (1, vec![(2, 0), (0, 1)])
    );
    assert_eq!(id.sightings[0].fix.leds, 2);
    assert_pose(&id.sightings[0].fix.pose, &pose, 1e-9, 1e-9);
}

#[test]
fn single_led_point_sighting_needs_prediction_and_uniqueness() {
    let idx = unique_map();
    let pose = Vector3::new(0.6, -0.4, 0.3);
    let dets = sim::observe(&pose, &mount(), &leds(&idx, &[(0, 1)]), SIGMA, None);
    let id = run(&idx, &dets, None);
    assert_eq!((id.points.len(), id.rejected.lone), (0, 1));
    let predicted = pose + Vector3::new(0.2, 0.1, -0.05);
    let id = run(&idx, &dets, Some((&predicted, &cov(0.3, 0.1))));
    assert_eq!(id.points.len(), 1);
    let p = &id.points[0];
    assert_eq!((p.landmark, p.led, p.detection), (0, 1, 0));
    assert!((p.map_xy - idx.landmark(0).leds[1].position.xy()).norm() < 1e-12);
    let truth = sim::to_base(&pose, &idx.landmark(0).leds[1].position).xy();
    assert!((p.base_xy - truth).norm() < 1e-9 && p.cov.cholesky().is_some());
    assert!(id.sightings.is_empty() && id.combined.is_none());
    // A prediction far off gates the LED out.
    let far = pose + Vector3::new(3.0, 0.0, 0.0);
    assert_eq!(
        run(&idx, &dets, Some((&far, &cov(0.3, 0.1)))).rejected.lone,
        1
    );
    // Two LEDs of that colour inside the gate: refused.
    let crowded = index(vec![
        triangle("a", 0.0, 0.0, 2.8, [1, 2, 3]),
        triangle("a2", 0.5, 0.6, 2.8, [4, 2, 5]),
    ]);
    let id = run(&crowded, &dets, Some((&predicted, &cov(1.0, 0.3))));
    assert_eq!((id.points.len(), id.rejected.ambiguous), (0, 1));
}

#[test]
fn several_landmarks_combine_into_one_fix() {
    let idx = index(vec![
        triangle("a", 0.0, 0.0, 2.8, [1, 2, 3]),
        triangle("b", 1.6, 0.9, 2.8, [4, 5, 6]),
        triangle("c", -1.3, 1.1, 2.8, [7, 8, 9]),
    ]);
    let pose = Vector3::new(0.2, 0.4, 2.2);
    let picks = all_leds(&idx, &[0, 1, 2]);
    let exact = sim::observe(&pose, &mount(), &leds(&idx, &picks), SIGMA, None);
    let id = run(&idx, &exact, None);
    let mut found: Vec<usize> = id.sightings.iter().map(|s| s.landmark).collect();
    found.sort();
    assert_eq!(found, vec![0, 1, 2]);
    let combined = id.combined.unwrap();
    assert_eq!(combined.leds, 9);
    assert_pose(&combined.pose, &pose, 1e-9, 1e-9);
    let noisy = sim::observe(
        &pose,
        &mount(),
        &leds(&idx, &picks),
        SIGMA,
        Some(&mut sim::rng(5)),
    );
    let id = run(&idx, &noisy, None);
    let combined = id.combined.unwrap();
    assert_eq!((id.sightings.len(), combined.leds), (3, 9));
    for s in &id.sightings {
        assert!(combined.cov.trace() < s.fix.cov.trace());
    }
    assert_pose(&combined.pose, &pose, 0.02, 0.01);
}

#[test]
fn landmarks_at_different_ceiling_heights() {
    let idx = index(vec![
        triangle("low", 0.0, 0.0, 2.6, [1, 2, 3]),
        triangle("high", 1.4, -0.6, 3.5, [4, 5, 6]),
        landmark(
            "tilted",
            -1.0,
            1.2,
            4.2,
            &[(7, 0.0, 0.0), (8, 0.3, 0.0), (9, 0.1, 0.2)],
        ),
    ]);
    assert_eq!(idx.height_groups().len(), 3);
    let pose = Vector3::new(0.3, 0.2, -0.7);
    let picks = all_leds(&idx, &[0, 1, 2]);
    let dets = sim::observe(&pose, &mount(), &leds(&idx, &picks), SIGMA, None);
    let id = run(&idx, &dets, None);
    assert_eq!(id.sightings.len(), 3, "{:?}", id.rejected);
    for s in &id.sightings {
        assert_pose(&s.fix.pose, &pose, 1e-9, 1e-9);
    }
    assert_eq!(id.combined.unwrap().leds, 9);
    assert_eq!(id.rejected.total(), 0);
}

#[test]
fn bad_detections_are_counted() {
    let idx = unique_map();
    let pose = Vector3::new(0.3, -0.2, 0.4);
    let mut dets = sim::observe(
        &pose,
        &mount(),
        &leds(&idx, &all_leds(&idx, &[0])),
        SIGMA,
        None,
    );
    dets.push(sim::detection(-Vector3::z(), 1, SIGMA));
    dets.push(Detection {
        area_px: f32::NAN,
        ..dets[0].clone()
    });
    dets.push(dets[1].clone());
    let params = IdentifyParams {
        max_detections: 5,
        ..IdentifyParams::default()
    };
    let id = identify(&idx, &dets, &mount(), None, &params);
    assert_accounted(&id, dets.len());
    assert_eq!(
        (
            id.rejected.bad_bearing,
            id.rejected.bad_area,
            id.rejected.over_limit
        ),
        (1, 1, 1)
    );
    assert_eq!(id.sightings.len(), 1);
}

#[test]
fn params_validation_names_the_field() {
    assert_eq!(IdentifyParams::default().validate(), Ok(()));
    let bad = IdentifyParams {
        dist_tol_m: -1.0,
        ..IdentifyParams::default()
    };
    assert_eq!(bad.validate().unwrap_err().field, "dist_tol_m");
    let bad = IdentifyParams {
        max_detections: 65,
        ..IdentifyParams::default()
    };
    assert_eq!(bad.validate().unwrap_err().field, "max_detections");
}

#[test]
fn disagreeing_landmarks_give_no_combined_fix() {
    // b is really 0.3 m east of where the map says: each landmark fits alone, together they do not.
    let idx = index(vec![
        triangle("a", 0.0, 0.0, 2.8, [1, 2, 3]),
        triangle("b", 1.6, 0.9, 2.8, [4, 5, 6]),
    ]);
    let real_b = triangle("b", 1.9, 0.9, 2.8, [4, 5, 6]);
    let pose = Vector3::new(0.7, 0.4, 1.1);
    let mut seen = leds(&idx, &all_leds(&idx, &[0]));
    seen.extend(real_b.leds.iter());
    let dets = sim::observe(&pose, &mount(), &seen, SIGMA, None);
    let id = run(&idx, &dets, None);
    assert_eq!(id.sightings.len(), 2);
    assert!(id.combined.is_none() && id.rejected.combined_inconsistent);
    assert_pose(&id.sightings[0].fix.pose, &pose, 1e-9, 1e-9);
}

#[test]
fn same_signature_at_another_height_scaled_to_look_alike() {
    // b copies a scaled by 3.2/2.2, 1 m higher: with the camera 0.4 m up, a's bearings meet b's height
    // in exactly b's shape (intersection scales about the camera). The two fixes differ by the 5 m
    // between the landmarks, so only the prediction can tell them apart.
    let k = 3.2 / 2.2;
    let scaled: Vec<(u16, f64, f64)> = [1u16, 2, 3]
        .iter()
        .zip(sim::TRIANGLE)
        .map(|(&c, (x, y))| (c, k * x, k * y))
        .collect();
    let idx = index(vec![
        triangle("a", 0.0, 0.0, 2.6, [1, 2, 3]),
        landmark("b", 5.0, 5.0, 3.6, &scaled),
    ]);
    let pose = Vector3::new(0.3, 0.1, 0.2);
    let dets = sim::observe(
        &pose,
        &mount(),
        &leds(&idx, &all_leds(&idx, &[0])),
        SIGMA,
        None,
    );
    assert_eq!(run(&idx, &dets, None).rejected.ambiguous, 3);
    let id = run(&idx, &dets, Some((&pose, &cov(0.5, 0.2))));
    assert_eq!(id.sightings.len(), 1);
    assert_eq!(id.sightings[0].landmark, 0);
    assert_pose(&id.sightings[0].fix.pose, &pose, 1e-9, 1e-9);
}
