//! The simulator and the LED detector together: rendered frames of the example
//! scenarios are run through colour-mode detection and the bearing pipeline, and compared with the
//! renderer's ground truth. Everything is deterministic (scenario seeds).

mod common;

use common::{Matching, Shot, detector, learn, scenario, shots_at};

use asterism_edge::sim::camera::camera_model;
use asterism_edge::sim::mount::camera_in_map;
use asterism_edge::sim::pose::Twist;
use asterism_edge::sim::render::{Frame, Interval, RenderTruth, Renderer};
use asterism_edge::sim::scenario::Scenario;
use asterism_edge::sim::scenarios;
use asterism_edge::sim::world::{SimOptions, Simulation};
use asterism_edge::vision::{Blob, DetectorParams, Palette, Pipeline, PipelineParams};
use asterism_model::Pose2;
use nalgebra::{Rotation3, Vector3};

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

/// Learns the palette from two noise-free frames, then detects noise-free or noisy frames at
/// every lab pose with the learned and the default palette; returns (learned, default) matchings.
fn lab_matchings(noise: bool) -> (Matching, Matching) {
    let mut s = scenario(scenarios::STATIC_LAB);
    s.camera.noise = noise;
    let learned = learn(&s, &lab_shots(&s, 0, 1)[..2]);
    let shots = lab_shots(&s, 1, 3);
    (
        detect_all(&s, &shots, &learned),
        detect_all(&s, &shots, &Palette::default_rgb()),
    )
}

/// Every clear lit LED found with the right colour, no other blob, and centroids within `limit_px`.
fn assert_lab(m: &Matching, palette: &str, limit_px: f64) {
    let max = common::max(&m.errors);
    let ok = m.expected >= 100 && m.missed.is_empty() && m.wrong_colour.is_empty();
    assert!(ok, "{palette} palette: {}", m.summary());
    assert!(
        m.extra.is_empty(),
        "{palette} palette, false LEDs: {}",
        m.summary()
    );
    assert!(
        max < limit_px,
        "{palette} palette: max error {max:.4} px ≥ {limit_px}: {}",
        m.summary()
    );
}

#[test]
fn static_lab_without_noise_finds_every_led_within_a_tenth_of_a_pixel() {
    let (learned, default) = lab_matchings(false);
    eprintln!("noise off, learned: {}", learned.summary());
    eprintln!("noise off, default: {}", default.summary());
    assert_lab(&learned, "learned", 0.1);
    assert_lab(&default, "default", 0.1);
}

#[test]
fn static_lab_with_default_noise_finds_every_led_within_0_3_px() {
    let (learned, default) = lab_matchings(true);
    eprintln!("noise on, learned: {}", learned.summary());
    eprintln!("noise on, default: {}", default.summary());
    assert_lab(&learned, "learned", 0.3);
    assert_lab(&default, "default", 0.3);
}

/// The similar-lamp scenario's pose (below scl-1, the yellow lamp beside it, fully in view), and
/// two that cut the lamp at the image's right border: a wide strip, and a sliver under the blob
/// size limit (the landmark's yellow LED is then near the border too).
const LAMP_POSES: [[f64; 3]; 3] = [[2.2, 2.0, 0.0], [2.0, 0.85, 0.0], [2.0, 0.55, 0.0]];

#[test]
fn a_lamp_the_colour_of_an_led_yields_no_blob_and_the_landmark_is_still_found() {
    let s = scenario(scenarios::SIMILAR_LAMP);
    let palette = learn(&s, &shots_at(&s, LAMP_POSES[0], 0, 4));
    let shots: Vec<Shot> = LAMP_POSES
        .iter()
        .flat_map(|p| shots_at(&s, *p, 2, 6))
        .collect();
    let m = detect_all(&s, &shots, &palette);
    // bright pixels at the right border: none at the first pose, a strip, then a sliver
    let border_px: Vec<usize> = shots.iter().step_by(6).map(lamp_at_right_border).collect();
    eprintln!("lamp pixels in the 20 right-most columns per pose: {border_px:?}");
    let sliver = (20..2000).contains(&border_px[2]);
    assert!(
        border_px[0] == 0 && border_px[1] > 2000 && sliver,
        "{border_px:?}"
    );
    // the lamp's neighbour, scl-1's yellow LED, must be among the LEDs looked for in every frame
    let yellow_seen = shots[..12]
        .iter()
        .filter(|sh| {
            common::clear_leds(&s, &sh.truth)
                .iter()
                .any(|l| l.landmark_id == "scl-1" && l.colour == "yellow")
        })
        .count();
    eprintln!(
        "similar lamp: scl-1 yellow clear in {yellow_seen}/12 frames; {}",
        m.summary()
    );
    assert_eq!(
        yellow_seen,
        12,
        "scl-1's yellow LED not in view: {}",
        m.summary()
    );
    assert!(m.extra.is_empty(), "false LEDs (lamp): {}", m.summary());
    assert!(
        m.missed.is_empty() && m.wrong_colour.is_empty(),
        "landmark LEDs lost next to the lamp: {}",
        m.summary()
    );
}

/// Pixels of the 20 right-most columns bright enough to be the lamp.
fn lamp_at_right_border(shot: &Shot) -> usize {
    let f = &shot.frame;
    (0..f.height)
        .flat_map(|y| (f.width - 20..f.width).map(move |x| f.pixel(x, y)))
        .filter(|p| p.iter().any(|&v| v > 120))
        .count()
}

/// Renders static-lab at its pose with every landmark flashing over `flash` (relative to the
/// exposure start; `None`: no flash), and counts (LEDs in view, lit LEDs, blobs, matching).
fn flash_case(
    s: &Scenario,
    palette: &Palette,
    flash: Option<(f64, f64)>,
) -> (usize, usize, Matching) {
    let exposure = Interval {
        start: 0.1,
        end: 0.1 + s.camera.exposure_s,
    };
    let window = flash.map(|(a, b)| Interval {
        start: exposure.start + a,
        end: exposure.start + b,
    });
    let flashes = vec![window; s.map_document.landmarks.len()];
    let model = camera_model(&s.camera).expect("valid camera");
    let mut renderer = Renderer::new(s, Box::new(model));
    let mut frame = Frame::new(s.camera.width, s.camera.height);
    let start = s.robot.start;
    let pose = Pose2::new(start[0], start[1], start[2]);
    let truth = renderer
        .render(
            &pose,
            &Twist::default(),
            (0.0, 0.0),
            exposure,
            &flashes,
            &mut frame,
        )
        .expect("render");
    let mut blobs = Vec::new();
    detector(s, palette)
        .detect(&frame.data, &mut blobs)
        .expect("detect");
    let mut m = Matching::default();
    m.add(0, &blobs, &truth, s, palette);
    let lit = truth.leds.iter().filter(|l| l.lit).count();
    (truth.leds.len(), lit, m)
}

#[test]
fn leds_are_seen_only_when_their_flash_overlaps_the_exposure() {
    let s = scenario(scenarios::STATIC_LAB);
    let palette = learn(&s, &lab_shots(&s, 0, 1)[..2]);
    let e = s.camera.exposure_s;
    // (name, flash window relative to the exposure start)
    let dark_cases = [
        ("flash ends before", Some((-0.007, -0.0001))),
        ("flash starts after", Some((e + 0.0001, e + 0.006))),
        ("missed flash", None),
    ];
    for (name, flash) in dark_cases {
        let (in_view, lit, m) = flash_case(&s, &palette, flash);
        let blobs = m.errors.len() + m.extra.len();
        eprintln!("{name}: {in_view} LEDs in view, {lit} lit, {blobs} blobs");
        assert!(
            in_view >= 6 && lit == 0,
            "{name}: {in_view} in view, {lit} lit"
        );
        assert_eq!(blobs, 0, "{name}: blobs without a flash: {}", m.summary());
    }
    let (in_view, lit, m) = flash_case(&s, &palette, Some((-0.0005, e + 0.0005)));
    eprintln!(
        "full overlap: {in_view} LEDs in view, {lit} lit; {}",
        m.summary()
    );
    assert!(
        lit == in_view && m.expected >= 6,
        "{in_view} in view, {lit} lit"
    );
    let ok = m.missed.is_empty() && m.extra.is_empty() && m.wrong_colour.is_empty();
    assert!(ok, "full overlap: {}", m.summary());
}

#[test]
fn unsynchronized_flashes_light_only_the_leds_they_overlap() {
    let mut s = scenario(scenarios::STATIC_LAB);
    let palette = learn(&s, &lab_shots(&s, 0, 1)[..2]);
    s.leds.flash.synchronized = false;
    let shots = shots_at(&s, s.robot.start, 0, 30);
    let m = detect_all(&s, &shots, &palette);
    let leds = shots.iter().flat_map(|sh| &sh.truth.leds);
    let (dark, full): (Vec<_>, Vec<_>) = leds.partition(|l| !l.lit);
    let full = full.iter().filter(|l| l.lit_fraction == 1.0).count();
    eprintln!(
        "unsynchronized: {} dark and {full} fully lit LED views in 30 frames; {}",
        dark.len(),
        m.summary()
    );
    assert!(
        dark.len() >= 100 && full >= 10,
        "{} dark, {full} fully lit",
        dark.len()
    );
    // a blob at a dark LED (or anywhere but at a lit LED) is ambient light let through
    assert!(
        m.extra.is_empty(),
        "blobs away from lit LEDs: {}",
        m.summary()
    );
}

/// True unit bearing of an LED in the (rocking) body frame, from the camera's optical centre.
fn true_bearing(s: &Scenario, t: &RenderTruth, p: [f64; 3]) -> Vector3<f64> {
    let cam = camera_in_map(&t.pose, &s.camera.mount, t.tilt)
        .translation
        .vector;
    let body = Rotation3::from_euler_angles(t.tilt.0, t.tilt.1, t.pose.theta);
    (body.inverse() * (Vector3::from(p) - cam)).normalize()
}

/// ABCBA: every 10th frame, rendered through the true camera, processed through the pipeline with the
/// believed calibration. Returns the angular errors in units of the reported σ, and in rad.
fn abcba_bearing_errors(exact_calibration: bool) -> (Vec<f64>, Vec<f64>, usize) {
    let s = scenario(scenarios::ABCBA);
    let mut sim = Simulation::from_scenario(
        &s,
        SimOptions {
            render: false,
            ..SimOptions::default()
        },
    )
    .expect("camera");
    let mut renderer = Renderer::new(&s, Box::new(camera_model(&s.camera).expect("camera")));
    let mut frame = Frame::new(s.camera.width, s.camera.height);
    let mut shots = Vec::new();
    while let Some(st) = sim.step().expect("step") {
        if st.index % 10 == 0 {
            let (tw, tilt) = (st.twist, st.tilt);
            let truth = renderer.render(&st.truth, &tw, tilt, st.exposure, &st.flashes, &mut frame);
            shots.push(Shot {
                frame: frame.clone(),
                truth: truth.expect("render"),
            });
        }
    }
    let calib: Vec<Shot> = shots
        .iter()
        .filter(|sh| common::clear_leds(&s, &sh.truth).len() >= 2)
        .take(6)
        .map(|sh| Shot {
            frame: sh.frame.clone(),
            truth: sh.truth.clone(),
        })
        .collect();
    let palette = learn(&s, &calib);
    let believed = if exact_calibration {
        s.camera.clone()
    } else {
        s.camera.believed()
    };
    let params = DetectorParams {
        palette: Some(palette.clone()),
        ..DetectorParams::default()
    };
    let model = camera_model(&believed).expect("camera");
    let mut pipe = Pipeline::new(
        model,
        believed.mount.camera_mount(),
        params,
        PipelineParams::default(),
    )
    .expect("pipeline");
    let (mut norm, mut rad, mut out) = (Vec::new(), Vec::new(), Vec::new());
    for sh in &shots {
        pipe.process(&sh.frame.data, &mut out).expect("process");
        for b in &out {
            let lit = sh.truth.leds.iter().filter(|l| l.lit);
            let best = lit
                .map(|l| {
                    (
                        b.bearing.angle(&true_bearing(&s, &sh.truth, l.position_m)),
                        l,
                    )
                })
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .expect("a lit LED");
            assert_eq!(
                palette.index_of(&best.1.colour),
                b.colour,
                "colour of {:?}",
                best.1
            );
            norm.push(best.0 / b.sigma_rad);
            rad.push(best.0);
        }
    }
    (norm, rad, shots.len())
}

/// "n bearings; error/σ median, p95, max; error median, max" of one run.
fn bearing_report(exact_calibration: bool) -> (String, f64, f64, usize) {
    let (norm, rad, frames) = abcba_bearing_errors(exact_calibration);
    let q = |v: &[f64], p| common::quantile(v, p);
    let (median, max) = (q(&norm, 0.5), common::max(&norm));
    let report = format!(
        "{} bearings in {frames} frames; error/σ median {median:.2}, p95 {:.2}, max {max:.2}; \
         error median {:.5} rad, max {:.5} rad",
        norm.len(),
        q(&norm, 0.95),
        q(&rad, 0.5),
        common::max(&rad)
    );
    (report, median, max, norm.len())
}

#[test]
fn pipeline_bearings_agree_with_the_truth_within_a_few_sigma() {
    let (exact, ..) = bearing_report(true);
    let (report, median, max, n) = bearing_report(false);
    eprintln!("believed calibration: {report}\nexact calibration (control): {exact}");
    let msg = format!("believed calibration: {report}; exact calibration (control): {exact}");
    assert!(n >= 100, "too few bearings: {msg}");
    assert!(median < 2.0 && max < 5.0, "{msg}");
}

#[test]
fn difference_images_find_every_lit_led_and_nothing_else_under_the_lamps() {
    let mut s = scenario(scenarios::SIMILAR_LAMP);
    s.leds.flash.difference_image = true;
    s.duration_s = 0.5;
    let mut agent = asterism_edge::agent::SimAgent::new(&s, 0).expect("agent");
    let (w, h) = (f64::from(s.camera.width), f64::from(s.camera.height));
    let mut frames = 0;
    while let Some(frame) = agent.next_frame().expect("frame") {
        assert!(frame.step.has_dark_frame);
        let truth = frame.step.render.as_ref().expect("rendered");
        let lit = truth.leds.iter().filter(|l| l.lit);
        let inner = lit
            .clone()
            .filter(|l| {
                let [x, y] = l.pixel;
                x > 8.0 && y > 8.0 && x < w - 9.0 && y < h - 9.0
            })
            .count();
        let found = frame.observation.leds.len();
        assert!(
            inner <= found && found <= lit.count(),
            "frame {frames}: {found} LEDs found, {inner} lit well inside the image"
        );
        frames += 1;
    }
    assert!(frames >= 10);
}
