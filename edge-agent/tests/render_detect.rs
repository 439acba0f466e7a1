//! The simulator and the LED detector together (issue 3, "Tests"): rendered frames of the example
//! scenarios are run through colour-mode detection and the bearing pipeline, and compared with the
//! renderer's ground truth. Everything is deterministic (scenario seeds).

mod common;

use common::{Matching, Shot, detector, learn, scenario, shots_at};

use asterism_edge::sim::scenario::Scenario;
use asterism_edge::sim::scenarios;
use asterism_edge::vision::{Blob, Palette};

/// Robot poses under the static-lab grid: the scenario's own and four more, turned every way.
const LAB_POSES: [[f64; 3]; 5] = [
    [3.0, 3.0, 0.3],
    [1.8, 1.8, 0.0],
    [2.4, 4.0, 1.2],
    [4.0, 2.0, -2.0],
    [1.2, 1.0, 2.5],
];

/// Frames of static-lab at every pose: `per_pose` frames after skipping `skip`.
fn lab_shots(s: &Scenario, skip: usize, per_pose: usize) -> Vec<Shot> {
    LAB_POSES
        .iter()
        .flat_map(|p| shots_at(s, *p, skip, per_pose))
        .collect()
}

/// Detects every shot with `palette` and matches the blobs with the truth.
fn detect_all(s: &Scenario, shots: &[Shot], palette: &Palette) -> Matching {
    let mut det = detector(s, palette);
    let mut blobs: Vec<Blob> = Vec::new();
    let mut m = Matching::default();
    for (i, shot) in shots.iter().enumerate() {
        det.detect(&shot.frame.data, &mut blobs).expect("detect");
        m.add(i, &blobs, &shot.truth, s, palette);
    }
    m
}

#[test]
fn probe() {
    let t0 = std::time::Instant::now();
    let mut s = scenario(scenarios::STATIC_LAB);
    s.camera.noise = false;
    let cal = lab_shots(&s, 0, 1);
    eprintln!("render {} frames: {:?}", cal.len(), t0.elapsed());
    let p = learn(&s, &cal[..2]);
    let shots = lab_shots(&s, 1, 2);
    let m = detect_all(&s, &shots, &p);
    eprintln!("learned: {}", m.summary());
    let m = detect_all(&s, &shots, &Palette::default_rgb());
    eprintln!("default: {}", m.summary());
    s.camera.noise = true;
    let shots = lab_shots(&s, 1, 2);
    let p = learn(&s, &lab_shots(&s, 0, 1)[..2]);
    let m = detect_all(&s, &shots, &p);
    eprintln!("noisy learned: {}", m.summary());
    let m = detect_all(&s, &shots, &Palette::default_rgb());
    eprintln!("noisy default: {}", m.summary());
    eprintln!("total {:?}", t0.elapsed());
}

#[test]
fn probe2() {
    let mut s = scenario(scenarios::STATIC_LAB);
    s.camera.noise = false;
    let p = learn(&s, &lab_shots(&s, 0, 1)[..2]);
    let shots = lab_shots(&s, 1, 2);
    for (pal, name) in [(p, "learned"), (Palette::default_rgb(), "default")] {
        let mut det = detector(&s, &pal);
        let mut blobs = Vec::new();
        for (fi, shot) in shots.iter().enumerate() {
            det.detect(&shot.frame.data, &mut blobs).unwrap();
            for led in common::clear_leds(&s, &shot.truth) {
                let b = blobs.iter().min_by(|a, b| {
                    common::px_dist([a.centroid_px.x, a.centroid_px.y], led.pixel)
                        .total_cmp(&common::px_dist([b.centroid_px.x, b.centroid_px.y], led.pixel))
                }).unwrap();
                let d = common::px_dist([b.centroid_px.x, b.centroid_px.y], led.pixel);
                if d > 0.06 {
                    eprintln!("{name} f{fi} {} {} {:?} err {d:.3} peak {} area {} sat {} bbox {:?} c {:?}", led.landmark_id, led.led_index, led.pixel, b.peak, b.area_px, b.saturated_px, b.bbox_px, b.centroid_px);
                }
            }
        }
    }
}

#[test]
fn probe3() {
    use asterism_edge::vision::{DetectorParams, LedDetector};
    for dark in [false, true] {
        let mut s = scenario(scenarios::STATIC_LAB);
        s.camera.noise = false;
        if dark {
            s.lighting.ambient_on_dn_per_s = 0.0;
            s.lighting.lamps_on = false;
        }
        let shots = lab_shots(&s, 1, 2);
        let mut det = LedDetector::new(640, 480, DetectorParams::default()).unwrap();
        let mut blobs = Vec::new();
        let mut errs = Vec::new();
        for shot in &shots {
            det.detect(&shot.frame.data, &mut blobs).unwrap();
            for led in common::clear_leds(&s, &shot.truth) {
                let d = blobs.iter().map(|b| common::px_dist([b.centroid_px.x, b.centroid_px.y], led.pixel)).fold(f64::INFINITY, f64::min);
                errs.push(d);
            }
        }
        eprintln!("mono dark={dark}: n {} max {:.3} median {:.3}", errs.len(), common::max(&errs), common::median(&errs));
    }
}
