//! Tests of the LED detector: hand-computed arrays, then synthetic rendered spots.

use approx::assert_relative_eq;
use nalgebra::Vector2;

use super::{Blob, DetectorParams, LedDetector};
use crate::vision::VisionError;
use crate::vision::leds::Palette;
use crate::vision::test_support::{Canvas, NOISE_GAIN, NOISE_READ, Spot, spot_centres};

const W: usize = 640;
const H: usize = 480;
const RED: [f64; 3] = [1.0, 0.25, 0.2];
const GREEN: [f64; 3] = [0.2, 1.0, 0.25];
const BLUE: [f64; 3] = [0.12, 0.25, 1.0];
const YELLOW: [f64; 3] = [1.0, 0.8, 0.12];
const ORANGE: [f64; 3] = [1.0, 0.52, 0.08];

fn colour_params() -> DetectorParams {
    DetectorParams {
        floor: 40,
        palette: Some(Palette::default_rgb()),
        ..DetectorParams::default()
    }
}

fn detect(params: DetectorParams, w: usize, h: usize, rgb: &[u8]) -> Vec<Blob> {
    let mut d = LedDetector::new(w as u32, h as u32, params).unwrap();
    let mut out = Vec::new();
    d.detect(rgb, &mut out).unwrap();
    out
}

#[test]
fn hand_computed_centroid_and_area() {
    // 4×3 gray frame, floor 10: weights are value − 10 + 1.
    //   0  11  0  0
    //  20  30  0  0
    //   0   0  0 50
    #[rustfmt::skip]
    let gray = [0u8, 11, 0, 0,
                20, 30, 0, 0,
                0, 0, 0, 50];
    // The raw labeller and centroid: no border rule, no background refinement.
    let params = DetectorParams {
        floor: 10,
        min_area_px: 1,
        reject_border: false,
        subtract_background: false,
        ..DetectorParams::default()
    };
    let mut d = LedDetector::new(4, 3, params).unwrap();
    let mut out = Vec::new();
    d.detect_gray(&gray, &mut out).unwrap();
    assert_eq!(out.len(), 2);
    // Blob 1: weights 2 at (1,0), 11 at (0,1), 21 at (1,1); Σw = 34.
    assert_eq!(out[0].area_px, 3);
    assert_relative_eq!(out[0].centroid_px.x, (2.0 + 21.0) / 34.0, epsilon = 1e-12);
    assert_relative_eq!(out[0].centroid_px.y, (11.0 + 21.0) / 34.0, epsilon = 1e-12);
    assert_eq!(out[0].peak, 30);
    assert_eq!(out[0].bbox_px, [0, 0, 1, 1]);
    assert_eq!(out[0].colour, None);
    // Blob 2: the single pixel (3,2).
    assert_eq!(
        (out[1].area_px, out[1].centroid_px),
        (1, Vector2::new(3.0, 2.0))
    );
}

#[test]
fn clipped_plateau_weighs_evenly() {
    // A clipped 3-px plateau with an unclipped shoulder on the left: clipped pixels weigh 255 − 10 + 1.
    let gray = [0u8, 100, 255, 255, 255, 0];
    let params = DetectorParams {
        floor: 10,
        min_area_px: 1,
        saturation_level: 250,
        reject_border: false,
        subtract_background: false,
        ..DetectorParams::default()
    };
    let mut d = LedDetector::new(6, 1, params).unwrap();
    let mut out = Vec::new();
    d.detect_gray(&gray, &mut out).unwrap();
    let (ws, wc) = (91.0, 246.0);
    assert_relative_eq!(
        out[0].centroid_px.x,
        (ws + wc * 9.0) / (ws + 3.0 * wc),
        epsilon = 1e-12
    );
    assert_eq!(out[0].saturated_px, 3);
}

#[test]
fn wrong_sizes_are_rejected_before_work() {
    let mut d = LedDetector::new(8, 4, DetectorParams::default()).unwrap();
    let mut out = vec![];
    let err = d.detect(&[0; 10], &mut out).unwrap_err();
    assert!(matches!(
        err,
        VisionError::FrameSize {
            name: "rgb",
            expected: 96,
            got: 10,
            ..
        }
    ));
    let err = d
        .detect_difference(&[0; 96], &[0; 95], &mut out)
        .unwrap_err();
    assert!(matches!(err, VisionError::FrameSize { name: "dark", .. }));
    let bad = DetectorParams {
        min_area_px: 10,
        max_area_px: 5,
        ..DetectorParams::default()
    };
    assert!(matches!(
        LedDetector::new(8, 4, bad),
        Err(VisionError::InvalidParam {
            field: "min_area_px",
            ..
        })
    ));
}

#[test]
fn too_many_blobs_is_an_error() {
    let mut gray = vec![0u8; 64 * 8];
    for (i, p) in gray.iter_mut().enumerate() {
        if i % 2 == 0 && (i / 64) % 2 == 0 {
            *p = 200;
        }
    }
    let params = DetectorParams {
        min_area_px: 1,
        max_blobs: 10,
        ..DetectorParams::default()
    };
    let mut d = LedDetector::new(64, 8, params).unwrap();
    let mut out = vec![];
    assert_eq!(
        d.detect_gray(&gray, &mut out),
        Err(VisionError::TooManyBlobs { limit: 10 })
    );
}

/// Renders `n` spots, detects them, and returns the worst centroid error (px) after checking that
/// every spot was found once with the expected colour.
fn worst_error(
    spots: &[Spot],
    canvas: Canvas,
    noise: bool,
    params: DetectorParams,
    colours: &[Option<u16>],
) -> f64 {
    let mut canvas = canvas;
    for s in spots {
        canvas.spot(s);
    }
    let rgb = canvas.to_u8(noise.then_some((NOISE_GAIN, NOISE_READ, 42)));
    let blobs = detect(params, canvas.width, canvas.height, &rgb);
    assert_eq!(blobs.len(), spots.len(), "{blobs:?}");
    let mut worst = 0.0f64;
    for (s, want) in spots.iter().zip(colours) {
        let b = blobs
            .iter()
            .min_by(|a, b| {
                let da = (a.centroid_px - s.centre).norm();
                da.total_cmp(&(b.centroid_px - s.centre).norm())
            })
            .unwrap();
        assert_eq!(b.colour, *want, "spot at {}", s.centre);
        worst = worst.max((b.centroid_px - s.centre).norm());
    }
    worst
}

fn colour_spots(n: usize, seed: u64, peak: f64) -> (Vec<Spot>, Vec<Option<u16>>) {
    let palette = [RED, GREEN, BLUE, YELLOW, [1.0, 1.0, 1.0]];
    let centres = spot_centres(W, H, n, seed);
    let spots = centres
        .iter()
        .enumerate()
        .map(|(i, &c)| Spot {
            centre: c,
            sigma_px: 1.6,
            peak,
            colour: palette[i % 5],
        })
        .collect();
    (spots, (0..n).map(|i| Some((i % 5) as u16)).collect())
}

#[test]
fn rendered_spots_without_noise_within_a_tenth_of_a_pixel() {
    let (spots, colours) = colour_spots(40, 1, 220.0);
    let worst = worst_error(
        &spots,
        Canvas::new(W, H, 4.0),
        false,
        colour_params(),
        &colours,
    );
    assert!(worst < 0.1, "worst centroid error {worst:.3} px");
}

#[test]
fn rendered_spots_with_noise_within_three_tenths_of_a_pixel() {
    let (spots, colours) = colour_spots(40, 2, 220.0);
    let worst = worst_error(
        &spots,
        Canvas::new(W, H, 6.0),
        true,
        colour_params(),
        &colours,
    );
    assert!(worst < 0.3, "worst centroid error {worst:.3} px");
}

#[test]
fn clipped_spots_keep_their_colour_and_centroid() {
    // Peak 600 DN: every LED clips over its core; the rim decides the colour.
    let (spots, colours) = colour_spots(24, 3, 600.0);
    let worst = worst_error(
        &spots,
        Canvas::new(W, H, 4.0),
        false,
        colour_params(),
        &colours,
    );
    assert!(worst < 0.1, "worst centroid error {worst:.3} px");
}

#[test]
fn monochrome_mode_finds_every_spot() {
    let (spots, _) = colour_spots(40, 4, 220.0);
    let none = vec![None; spots.len()];
    let params = DetectorParams {
        floor: 40,
        ..DetectorParams::default()
    };
    let worst = worst_error(&spots, Canvas::new(W, H, 6.0), true, params, &none);
    assert!(worst < 0.3, "worst centroid error {worst:.3} px");
}

#[test]
fn no_false_led_from_lamps() {
    let mut canvas = Canvas::new(W, H, 5.0);
    // A big fluorescent panel in the LEDs' yellow (rejected by area) and a white one.
    canvas.rect(50, 50, 120, 30, [230.0, 184.0, 28.0]);
    canvas.rect(300, 300, 200, 40, [240.0, 240.0, 235.0]);
    // A small lamp whose orange is close to red and yellow (the paper's Fig. 4 case): LED-sized,
    // so only its chroma can reject it.
    canvas.spot(&Spot {
        centre: Vector2::new(420.3, 120.6),
        sigma_px: 1.8,
        peak: 230.0,
        colour: ORANGE,
    });
    let leds = [
        Spot {
            centre: Vector2::new(200.4, 200.7),
            sigma_px: 1.6,
            peak: 220.0,
            colour: RED,
        },
        Spot {
            centre: Vector2::new(250.2, 210.1),
            sigma_px: 1.6,
            peak: 220.0,
            colour: YELLOW,
        },
    ];
    for s in &leds {
        canvas.spot(s);
    }
    let rgb = canvas.to_u8(Some((NOISE_GAIN, NOISE_READ, 9)));
    let blobs = detect(colour_params(), W, H, &rgb);
    let p = Palette::default_rgb();
    let found: Vec<_> = blobs.iter().map(|b| b.colour).collect();
    assert_eq!(
        found,
        vec![p.index_of("red"), p.index_of("yellow")],
        "{blobs:?}"
    );
    for (b, s) in blobs.iter().zip(&leds) {
        assert!((b.centroid_px - s.centre).norm() < 0.3);
    }
    // Monochrome mode has only the area filter: the orange lamp passes, the panels do not.
    let mono = detect(
        DetectorParams {
            floor: 40,
            ..DetectorParams::default()
        },
        W,
        H,
        &rgb,
    );
    assert_eq!(mono.len(), 3, "{mono:?}");
}

#[test]
fn difference_mode_cancels_bright_ambient_light() {
    let mut ambient = Canvas::new(W, H, 0.0);
    // A bright ambient gradient across the frame and a lamp, the same in both frames.
    for y in 0..H {
        for x in 0..W {
            let v = 30.0 + 80.0 * x as f64 / W as f64;
            ambient.dn[(y * W + x) * 3..(y * W + x) * 3 + 3].fill(v);
        }
    }
    ambient.rect(100, 100, 80, 60, [40.0, 40.0, 36.0]);
    let dark = ambient.to_u8(None);
    let mut lit_canvas = Canvas {
        width: W,
        height: H,
        dn: ambient.dn.clone(),
    };
    let (spots, colours) = colour_spots(16, 5, 100.0);
    for s in &spots {
        lit_canvas.spot(s);
    }
    let lit = lit_canvas.to_u8(None);
    // Differences are dimmer than direct LEDs: let pixels from 30 DN vote for a colour.
    let mut palette = Palette::default_rgb();
    palette
        .classes
        .iter_mut()
        .for_each(|c| c.min_brightness = 30);
    let params = DetectorParams {
        floor: 20,
        palette: Some(palette),
        ..colour_params()
    };
    let mut d = LedDetector::new(W as u32, H as u32, params).unwrap();
    let mut out = Vec::new();
    // The plain lit frame is one big bright blob and no LED.
    d.detect(&lit, &mut out).unwrap();
    assert!(out.is_empty(), "{out:?}");
    d.detect_difference(&lit, &dark, &mut out).unwrap();
    assert_eq!(out.len(), spots.len());
    for (s, c) in spots.iter().zip(&colours) {
        let b = out
            .iter()
            .min_by(|a, b| {
                (a.centroid_px - s.centre)
                    .norm()
                    .total_cmp(&(b.centroid_px - s.centre).norm())
            })
            .unwrap();
        assert!(
            (b.centroid_px - s.centre).norm() < 0.15,
            "{b:?} vs {}",
            s.centre
        );
        assert_eq!(b.colour, *c);
    }
}

#[test]
fn background_is_subtracted_and_border_blobs_are_dropped() {
    // A symmetric spot (+160 at (5, 4), +120 at its 4-neighbours) on the
    // background ramp 40 + 2x; the column x = 0 is a bright blob touching
    // the border. Raw weights lean towards the brighter side; subtracting the
    // plane fitted to the window's ring leaves the spot alone.
    let (w, h) = (11usize, 9usize);
    let mut gray = vec![0u8; w * h];
    for y in 0..h {
        for x in 0..w {
            let spot = match (x.abs_diff(5), y.abs_diff(4)) {
                (0, 0) => 160,
                (1, 0) | (0, 1) => 120,
                _ => 0,
            };
            gray[y * w + x] = if x == 0 {
                90
            } else {
                (40 + 2 * x + spot) as u8
            };
        }
    }
    let params = DetectorParams {
        floor: 80,
        min_area_px: 1,
        ..DetectorParams::default()
    };
    let mut d = LedDetector::new(w as u32, h as u32, params).unwrap();
    let mut out = Vec::new();
    d.detect_gray(&gray, &mut out).unwrap();
    assert_eq!(
        out.len(),
        1,
        "the column at x = 0 touches the border: {out:?}"
    );
    let c = out[0].centroid_px;
    assert!(
        (c.x - 5.0).abs() < 1e-9 && (c.y - 4.0).abs() < 1e-9,
        "{c:?}"
    );
    let raw = DetectorParams {
        floor: 80,
        min_area_px: 1,
        subtract_background: false,
        ..DetectorParams::default()
    };
    let mut d = LedDetector::new(w as u32, h as u32, raw).unwrap();
    d.detect_gray(&gray, &mut out).unwrap();
    assert!(
        (out[0].centroid_px.x - 5.0).abs() > 0.005,
        "the raw centroid leans: {:?}",
        out[0].centroid_px
    );
}
