//! A 1,000-landmark map with 8 colours: signatures repeat hundreds of times, neighbours are seen in
//! part, and the prediction must do the rest. Ground truth is tracked per detection.

use nalgebra::{Matrix3, Vector2, Vector3};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use super::sim;
use crate::locate::index::{IndexParams, LandmarkIndex};
use crate::locate::{Identification, IdentifyParams, MapLandmark, MapLed, identify};

fn random_landmark(rng: &mut ChaCha8Rng, id: usize, centre: Vector2<f64>, z: f64) -> MapLandmark {
    let n = rng.random_range(2..=4);
    let mut leds: Vec<MapLed> = Vec::new();
    while leds.len() < n {
        let p = centre + Vector2::new(rng.random_range(-0.18..0.18), rng.random_range(-0.18..0.18));
        if leds.iter().all(|l| (l.position.xy() - p).norm() > 0.08) {
            leds.push(MapLed {
                colour: rng.random_range(0..8),
                position: Vector3::new(p.x, p.y, z),
            });
        }
    }
    MapLandmark {
        id: format!("scl-{id}"),
        leds,
    }
}

fn map(rng: &mut ChaCha8Rng) -> LandmarkIndex {
    let landmarks = (0..1000)
        .map(|i| {
            let centre = Vector2::new(3.0 * (i % 32) as f64, 3.0 * (i / 32) as f64)
                + Vector2::new(rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3));
            let z = [2.6, 3.0, 3.4][rng.random_range(0..3)] + rng.random_range(-0.01..0.01);
            random_landmark(rng, i, centre, z)
        })
        .collect();
    LandmarkIndex::new(landmarks, &IndexParams::default()).unwrap()
}

/// Checks every identification against the truth; returns whether the target landmark was identified.
fn check(id: &Identification, truth: &[(usize, usize)], target: usize) -> bool {
    for s in &id.sightings {
        for &(led, det) in &s.pairs {
            assert_eq!(
                truth[det],
                (s.landmark, led),
                "misidentified sighting {s:?}"
            );
        }
    }
    for p in &id.points {
        assert_eq!(
            truth[p.detection],
            (p.landmark, p.led),
            "misidentified point {p:?}"
        );
    }
    id.sightings.iter().any(|s| s.landmark == target)
}

#[test]
fn large_map_never_misidentifies() {
    let mut rng = sim::rng(1000);
    let idx = map(&mut rng);
    assert_eq!(idx.height_groups().len(), 3);
    let mount = sim::mount(0.1, 0.0, 0.4);
    let params = IdentifyParams::default();
    let pred_cov = Matrix3::from_diagonal(&Vector3::new(0.04, 0.04, 0.005));
    let (mut with_prediction, mut without) = (0, 0);
    let frames = 150;
    for _ in 0..frames {
        let target = rng.random_range(0..idx.len());
        let c = idx.landmark(target).leds[0].position;
        let pose = Vector3::new(
            c.x + rng.random_range(-1.0..1.0),
            c.y + rng.random_range(-1.0..1.0),
            rng.random_range(-3.1..3.1),
        );
        let camera = pose.xy() + Vector2::new(pose.z.cos() * 0.1, pose.z.sin() * 0.1);
        let mut truth = Vec::new();
        let mut seen = Vec::new();
        for (l, lm) in idx.landmarks().iter().enumerate() {
            for (i, led) in lm.leds.iter().enumerate() {
                if (led.position.xy() - camera).norm() < 2.2 {
                    truth.push((l, i));
                    seen.push(led);
                }
            }
        }
        let dets = sim::observe(&pose, &mount, &seen, 0.001, Some(&mut rng));
        let predicted = pose
            + Vector3::new(
                0.1 * sim::normal(&mut rng),
                0.1 * sim::normal(&mut rng),
                0.03 * sim::normal(&mut rng),
            );
        let id = identify(&idx, &dets, &mount, Some((&predicted, &pred_cov)), &params);
        sim::assert_accounted(&id, dets.len());
        with_prediction += usize::from(check(&id, &truth, target));
        let id = identify(&idx, &dets, &mount, None, &params);
        sim::assert_accounted(&id, dets.len());
        without += usize::from(check(&id, &truth, target));
    }
    // With a prediction nearly every target is found. Without one, a two-LED landmark matches pairs of
    // dozens of others (a third of the map) and is refused, as it should be.
    eprintln!("found with prediction {with_prediction}/{frames}, without {without}/{frames}");
    assert!(
        with_prediction * 100 >= frames * 95,
        "with prediction: {with_prediction}/{frames}"
    );
    assert!(
        without * 100 >= frames * 60,
        "without prediction: {without}/{frames}"
    );
}
