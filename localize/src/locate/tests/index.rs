use nalgebra::Vector3;

use super::sim::{landmark, triangle};
use crate::locate::index::{IndexError, IndexParams, LandmarkIndex, LedRef};
use crate::locate::signature::Signature;
use crate::locate::{MapLandmark, MapLed};

fn build(landmarks: Vec<MapLandmark>) -> Result<LandmarkIndex, IndexError> {
    LandmarkIndex::new(landmarks, &IndexParams::default())
}

#[test]
fn signature_is_a_sorted_multiset() {
    let s = Signature::from_colours([3, 1, 3, 0]).unwrap();
    assert_eq!(s.colours(), &[0, 1, 3, 3]);
    assert_eq!(s, Signature::from_colours([3, 3, 0, 1]).unwrap());
    assert_ne!(s, Signature::from_colours([0, 1, 3]).unwrap());
    assert!(Signature::from_colours(0..9).is_none());
    assert!(Signature::from_colours([]).unwrap().is_empty());
}

#[test]
fn precomputes_signatures_distances_heights_and_subsets() {
    let idx = build(vec![
        triangle("a", 0.0, 0.0, 2.50, [1, 2, 3]),
        triangle("b", 5.0, 0.0, 2.53, [3, 2, 1]),
        landmark("c", 10.0, 0.0, 3.2, &[(1, 0.0, 0.0), (1, 0.3, 0.0)]),
    ])
    .unwrap();
    let a = idx.info(0);
    assert_eq!(a.signature.colours(), &[1, 2, 3]);
    assert!((a.distance_m(0, 1) - 0.20).abs() < 1e-12);
    assert!((a.distance_m(2, 1) - (0.15f64.powi(2) + 0.25f64.powi(2)).sqrt()).abs() < 1e-12);
    assert!((a.spread_m - (0.15f64.powi(2) + 0.25f64.powi(2)).sqrt()).abs() < 1e-12);
    // 2.50 and 2.53 merge (within 0.05 m); 3.2 is its own group.
    let groups = idx.height_groups();
    assert_eq!(groups.len(), 2);
    assert!((groups[0].height_m - 2.515).abs() < 1e-12);
    assert!((groups[0].max_deviation_m - 0.015).abs() < 1e-12);
    assert_eq!(
        (
            idx.info(0).height_group,
            idx.info(1).height_group,
            idx.info(2).height_group
        ),
        (0, 0, 1)
    );
    assert!((idx.max_spread_m() - 0.3).abs() < 1e-12);
    // a and b share a signature; c is alone.
    assert_eq!(idx.signature_twins(0), &[0, 1]);
    assert_eq!(idx.signature_twins(2), &[2]);
    // Subsets: each triangle files 3 pairs + 1 triple; the pair {1, 2} of a and b is LEDs 0–1 (0.20 m)
    // for a, and LEDs 1–2 for b (0.2915 m).
    let pair = Signature::from_colours([2, 1]).unwrap();
    let entries = idx.subsets(0, &pair);
    assert_eq!(entries.len(), 2);
    assert!(entries[0].diameter_m <= entries[1].diameter_m);
    let narrow = idx.subsets_by_diameter(0, &pair, 0.19, 0.21);
    assert_eq!(narrow.len(), 1);
    assert_eq!((narrow[0].landmark, narrow[0].leds), (0, 0b011));
    assert!(
        idx.subsets(1, &pair).is_empty(),
        "c is in the other height group"
    );
    assert!(idx.subsets_by_diameter(0, &pair, 0.5, 0.6).is_empty());
    assert_eq!(idx.leds_with_colour(1).len(), 4);
    assert!(idx.leds_with_colour(1).contains(&LedRef {
        landmark: 2,
        led: 1
    }));
    assert_eq!(idx.find("b"), Some(1));
    assert_eq!(idx.find("zz"), None);
}

#[test]
fn rejects_bad_maps_naming_the_landmark() {
    let ok = || triangle("ok", 0.0, 0.0, 2.5, [1, 2, 3]);
    let err = |lms: Vec<MapLandmark>| build(lms).unwrap_err();
    assert_eq!(
        err(vec![ok(), ok()]),
        IndexError::DuplicateId { id: "ok".into() }
    );
    assert_eq!(
        err(vec![triangle("", 0.0, 0.0, 2.5, [1, 2, 3])]),
        IndexError::EmptyId { index: 0 }
    );
    let one = landmark("one", 0.0, 0.0, 2.5, &[(1, 0.0, 0.0)]);
    assert!(matches!(err(vec![one]), IndexError::LedCount { n: 1, .. }));
    let nine: Vec<(u16, f64, f64)> = (0..9).map(|i| (i, 0.05 * f64::from(i), 0.0)).collect();
    assert!(matches!(
        err(vec![landmark("nine", 0.0, 0.0, 2.5, &nine)]),
        IndexError::LedCount { n: 9, .. }
    ));
    let twin = landmark("twin", 0.0, 0.0, 2.5, &[(1, 0.0, 0.0), (2, 0.005, 0.0)]);
    assert!(matches!(
        err(vec![twin]),
        IndexError::CoincidentLeds { a: 0, b: 1, .. }
    ));
    let mut nan = ok();
    nan.leds[2].position.x = f64::NAN;
    assert!(matches!(
        err(vec![nan]),
        IndexError::BadPosition { led: 2, .. }
    ));
    let floor = landmark("floor", 0.0, 0.0, 0.0, &[(1, 0.0, 0.0), (2, 0.2, 0.0)]);
    assert!(matches!(
        err(vec![floor]),
        IndexError::BadPosition { led: 0, .. }
    ));
    let mut tilted = ok();
    tilted.leds[1].position.z += 0.2;
    assert!(matches!(err(vec![tilted]), IndexError::HeightSpread { .. }));
    let huge = landmark("huge", 0.0, 0.0, 2.5, &[(1, 0.0, 0.0), (2, 3.0, 0.0)]);
    assert!(matches!(err(vec![huge]), IndexError::Spread { .. }));
    let small = IndexParams {
        max_landmarks: 1,
        ..IndexParams::default()
    };
    let two = vec![ok(), triangle("ok2", 5.0, 0.0, 2.5, [1, 2, 3])];
    assert!(matches!(
        LandmarkIndex::new(two, &small),
        Err(IndexError::TooManyLandmarks { n: 2, max: 1 })
    ));
    let msg = err(vec![landmark("x7", 0.0, 0.0, 2.5, &[(1, 0.0, 0.0)])]).to_string();
    assert!(msg.contains("x7") && msg.contains("leds"), "{msg}");
}

#[test]
fn empty_map_is_valid_and_finds_nothing() {
    let idx = build(Vec::new()).unwrap();
    assert!(idx.is_empty() && idx.height_groups().is_empty());
    let led = MapLed {
        colour: 1,
        position: Vector3::new(0.0, 0.0, 2.5),
    };
    assert_eq!(idx.leds_with_colour(led.colour), &[]);
}
