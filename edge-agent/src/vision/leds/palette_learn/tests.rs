//! Colour calibration: a palette learned from labelled rendered frames classifies new frames, and
//! bad labels name the problem.

use nalgebra::Vector2;

use super::{LabelledFrame, LabelledLed, PaletteParams, learn_palette};
use crate::vision::leds::palette::{PaletteError, chroma};
use crate::vision::leds::{DetectorParams, LedDetector};
use crate::vision::test_support::{Canvas, NOISE_GAIN, NOISE_READ, Spot, spot_centres};

const W: usize = 640;
const H: usize = 480;
const COLOURS: [(&str, [f64; 3]); 4] = [
    ("red", [1.0, 0.3, 0.15]),
    ("green", [0.25, 1.0, 0.3]),
    ("blue", [0.15, 0.3, 1.0]),
    ("amber", [1.0, 0.6, 0.05]),
];

/// A noisy frame of LEDs of the four colours; returns the frame and its labels.
fn calibration_frame(seed: u64) -> (Vec<u8>, Vec<LabelledLed>) {
    let mut canvas = Canvas::new(W, H, 5.0);
    let mut leds = Vec::new();
    for (i, c) in spot_centres(W, H, 24, seed).into_iter().enumerate() {
        let (name, colour) = COLOURS[i % 4];
        canvas.spot(&Spot {
            centre: c,
            sigma_px: 1.7,
            peak: 230.0,
            colour,
        });
        leds.push(LabelledLed {
            position_px: c.map(|v| v.round()),
            colour: name.into(),
        });
    }
    (canvas.to_u8(Some((NOISE_GAIN, NOISE_READ, seed))), leds)
}

#[test]
fn learned_palette_matches_rendered_colours_and_detects_them() {
    let frames: Vec<_> = (0..3).map(|s| calibration_frame(100 + s)).collect();
    let labelled: Vec<_> = frames
        .iter()
        .map(|(rgb, leds)| LabelledFrame {
            rgb,
            width: W as u32,
            height: H as u32,
            leds: leds.clone(),
        })
        .collect();
    let palette = learn_palette(&labelled, &PaletteParams::default()).unwrap();
    assert_eq!(palette.classes.len(), 4);
    for (class, (name, colour)) in palette.classes.iter().zip(COLOURS) {
        assert_eq!(class.name, name);
        // Core pixels average about 170 DN at the peak channel, on a 5 DN background.
        let to_u8 = |v: f64| (v * 170.0 + 5.0) as u8;
        let truth = chroma([to_u8(colour[0]), to_u8(colour[1]), to_u8(colour[2])]).unwrap();
        let err = (class.mean[0] - truth[0])
            .abs()
            .max((class.mean[1] - truth[1]).abs());
        assert!(err < 0.015, "{class:?} vs {truth:?}");
        assert!(
            class.min_brightness > 60 && class.min_brightness < 130,
            "{class:?}"
        );
    }
    // A fresh frame is classified with the learned palette; red and amber are close but separate.
    let (rgb, leds) = calibration_frame(7);
    let params = DetectorParams {
        floor: 40,
        palette: Some(palette.clone()),
        ..DetectorParams::default()
    };
    let mut d = LedDetector::new(W as u32, H as u32, params).unwrap();
    let mut blobs = Vec::new();
    d.detect(&rgb, &mut blobs).unwrap();
    assert_eq!(blobs.len(), leds.len());
    for led in &leds {
        let b = blobs
            .iter()
            .find(|b| (b.centroid_px - led.position_px).norm() < 1.0)
            .unwrap();
        assert_eq!(b.colour, palette.index_of(&led.colour), "{led:?}");
    }
}

#[test]
fn calibration_errors_name_the_problem() {
    let (rgb, mut leds) = calibration_frame(1);
    let frame = |leds: Vec<LabelledLed>| LabelledFrame {
        rgb: &rgb,
        width: W as u32,
        height: H as u32,
        leds,
    };
    let short = LabelledFrame {
        rgb: &rgb[..100],
        ..frame(leds.clone())
    };
    assert!(matches!(
        learn_palette(&[short], &PaletteParams::default()),
        Err(PaletteError::FrameSize { frame: 0, .. })
    ));
    leds.push(LabelledLed {
        position_px: Vector2::new(700.0, 10.0),
        colour: "red".into(),
    });
    assert!(matches!(
        learn_palette(&[frame(leds)], &PaletteParams::default()),
        Err(PaletteError::OutsideFrame { frame: 0, .. })
    ));
    // A "violet" LED where the frame is dark yields no samples.
    let dark = vec![LabelledLed {
        position_px: Vector2::new(5.0, 470.0),
        colour: "violet".into(),
    }];
    let err = learn_palette(&[frame(dark)], &PaletteParams::default()).unwrap_err();
    assert!(
        matches!(&err, PaletteError::TooFewSamples { colour, .. } if colour == "violet"),
        "{err}"
    );
}
