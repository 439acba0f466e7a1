//! A robot drives under four landmarks: one as mapped, one dead, one moved 30 cm, and one the map
//! does not have.

use super::*;
use crate::locate::MapLed;

fn landmark(id: &str, x: f64, y: f64, colours: [u16; 3]) -> MapLandmark {
    let offsets = [(0.0, 0.0), (0.2, 0.0), (0.0, 0.12)];
    MapLandmark {
        id: id.into(),
        leds: offsets
            .iter()
            .zip(colours)
            .map(|((dx, dy), colour)| MapLed {
                colour,
                position: Vector3::new(x + dx, y + dy, 2.8),
            })
            .collect(),
    }
}

/// What a camera at `pose` sees of `world`: bearings within 40° of straight up, and the map
/// landmarks identified: every one whose id is in view, as the localizer may identify a landmark
/// by its colours and shape even where the map does not have it.
fn frame_of(
    pose: &Pose2,
    world: &[MapLandmark],
    map: &[MapLandmark],
) -> (Vec<(Vector3<f64>, u16)>, Vec<String>) {
    let camera = Vector3::new(0.1, 0.0, 0.4);
    let cam = transform_point(pose, &camera);
    let mut detections = Vec::new();
    let mut identified = Vec::new();
    for l in world {
        let mut all_in = true;
        for d in &l.leds {
            let v = (d.position - cam).normalize();
            if v.z < 40f64.to_radians().cos() {
                all_in = false;
                continue;
            }
            detections.push((crate::survey::group::rotate(-pose.theta, &v), d.colour));
        }
        if all_in && map.iter().any(|m| m.id == l.id) {
            identified.push(l.id.clone());
        }
    }
    (detections, identified)
}

fn drive(world: &[MapLandmark], map: &[MapLandmark]) -> MapHealth {
    let mut health = MapHealth::default();
    for k in 0..=160 {
        let pose = Pose2::new(-1.0 + 0.05 * k as f64, 0.05, 0.0);
        let (detections, identified) = frame_of(&pose, world, map);
        let f = HealthFrame {
            pose,
            pose_sigma_m: 0.01,
            camera: Vector3::new(0.1, 0.0, 0.4),
            detections: &detections,
            identified: &identified,
        };
        health.observe(&f, map, &HealthParams::default());
    }
    health
}

#[test]
fn a_dead_a_moved_and_a_new_landmark_are_told_apart() {
    let map = vec![
        landmark("ok", 0.0, 0.0, [0, 1, 2]),
        landmark("dead", 2.0, 0.0, [1, 2, 3]),
        landmark("moved", 4.0, 0.0, [2, 3, 4]),
    ];
    let world = vec![
        map[0].clone(),
        landmark("moved", 4.3, 0.0, [2, 3, 4]),
        landmark("new", 6.0, 0.0, [0, 3, 4]),
    ];
    let health = drive(&world, &map);
    let (landmarks, appeared) = health.report(&map, &HealthParams::default());
    let verdict = |id: &str| {
        landmarks
            .iter()
            .find(|l| l.id == id)
            .unwrap()
            .verdict
            .clone()
    };
    assert_eq!(verdict("ok"), Verdict::Ok);
    assert_eq!(verdict("dead"), Verdict::Died);
    match verdict("moved") {
        Verdict::Moved(d) => assert!((d - Vector2::new(0.3, 0.0)).norm() < 0.05, "{d}"),
        other => panic!("moved is {other:?}"),
    }
    assert_eq!(appeared.len(), 1, "{appeared:?}");
    let new_centre = Vector2::new(6.0 + 0.2 / 3.0, 0.04);
    assert!(
        (appeared[0].position - new_centre).norm() < 0.15,
        "{:?}",
        appeared[0]
    );
    assert_eq!(appeared[0].colours, vec![0, 3, 4]);
}

#[test]
fn an_unchanged_site_reports_nothing() {
    let map = vec![
        landmark("a", 0.0, 0.0, [0, 1, 2]),
        landmark("b", 2.0, 0.0, [1, 2, 3]),
        landmark("c", 4.0, 0.0, [2, 3, 4]),
    ];
    let health = drive(&map, &map);
    let (landmarks, appeared) = health.report(&map, &HealthParams::default());
    assert!(
        landmarks.iter().all(|l| l.verdict == Verdict::Ok),
        "{landmarks:?}"
    );
    assert!(appeared.is_empty());
    assert!(health.evidence("a").expected >= 30);
}

#[test]
fn frames_of_a_poorly_localized_robot_do_not_count() {
    let map = vec![landmark("a", 0.0, 0.0, [0, 1, 2])];
    let mut health = MapHealth::default();
    let f = HealthFrame {
        pose: Pose2::new(0.0, 0.0, 0.0),
        pose_sigma_m: 0.5,
        camera: Vector3::zeros(),
        detections: &[],
        identified: &[],
    };
    health.observe(&f, &map, &HealthParams::default());
    assert_eq!(health.evidence("a"), Evidence::default());
}
