//! Helpers of the render-and-detect integration tests: scenarios, rendering, truth selection,
//! blob-to-truth matching and statistics.
//!
//! Each test binary uses a part of them, hence the `dead_code` allowance.
#![allow(dead_code)]

use std::path::Path;

use asterism_edge::sim::camera::camera_model;
use asterism_edge::sim::render::{Frame, LedTruth, RenderTruth};
use asterism_edge::sim::scenario::Scenario;
use asterism_edge::sim::world::{SimOptions, Simulation};
use asterism_edge::vision::{
    Blob, DetectorParams, LabelledFrame, LabelledLed, LedDetector, Palette, PaletteParams,
    learn_palette,
};

/// An LED is "clear" when its centre is at least this far from the border (px)...
pub const BORDER_MARGIN_PX: f64 = 8.0;
/// ...and at least this far from every other LED in view (px).
pub const ISOLATION_PX: f64 = 12.0;
/// ...and at least this far from every lamp (m on the ceiling; an LED spot reaches about 2 cm).
pub const LAMP_MARGIN_M: f64 = 0.05;
/// A blob belongs to an LED when its centroid is within this distance of the LED's centre (px).
pub const MATCH_RADIUS_PX: f64 = 3.0;

/// Parses an embedded example scenario.
pub fn scenario(text: &str) -> Scenario {
    Scenario::parse(text, Path::new(".")).expect("example scenario parses")
}

/// A rendered frame with its ground truth.
pub struct Shot {
    pub frame: Frame,
    pub truth: RenderTruth,
}

/// Renders frames `skip`, `skip + 1`, … (`n` of them) of `s` with the robot standing at `start`.
pub fn shots_at(s: &Scenario, start: [f64; 3], skip: usize, n: usize) -> Vec<Shot> {
    let mut s = s.clone();
    s.robot.start = start;
    s.robot.waypoints.clear();
    let mut sim = Simulation::from_scenario(&s, SimOptions::default()).expect("valid camera");
    let mut out = Vec::new();
    for i in 0..skip + n {
        let step = sim.step().expect("render").expect("frame within the run");
        if i >= skip {
            out.push(Shot {
                frame: sim.frame().clone(),
                truth: step.render.expect("rendering on"),
            });
        }
    }
    out
}

/// The lit LEDs clear of the border, of every other LED in view and of the lamps (an LED in front
/// of a saturating lamp is invisible to any detector).
pub fn clear_leds<'a>(s: &Scenario, t: &'a RenderTruth) -> Vec<&'a LedTruth> {
    let (w, h) = (f64::from(s.camera.width), f64::from(s.camera.height));
    let m = BORDER_MARGIN_PX;
    t.leds
        .iter()
        .filter(|l| l.lit && !on_lamp(s, l.position_m))
        .filter(|l| {
            let [x, y] = l.pixel;
            x >= m && y >= m && x <= w - 1.0 - m && y <= h - 1.0 - m
        })
        .filter(|l| {
            t.leds
                .iter()
                .all(|o| std::ptr::eq(*l, o) || px_dist(o.pixel, l.pixel) >= ISOLATION_PX)
        })
        .collect()
}

/// Whether a point of the ceiling is within [`LAMP_MARGIN_M`] of a lit lamp.
pub fn on_lamp(s: &Scenario, p: [f64; 3]) -> bool {
    s.lighting.lamps_on
        && s.lamps.iter().any(|lamp| {
            let (sin, cos) = lamp.yaw_rad.sin_cos();
            let (dx, dy) = (p[0] - lamp.centre_m[0], p[1] - lamp.centre_m[1]);
            let (u, v) = (cos * dx + sin * dy, -sin * dx + cos * dy);
            u.abs() <= 0.5 * lamp.size_m[0] + LAMP_MARGIN_M
                && v.abs() <= 0.5 * lamp.size_m[1] + LAMP_MARGIN_M
        })
}

pub fn px_dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Learns the palette from `shots`, labelling each frame with its clear lit LEDs.
pub fn learn(s: &Scenario, shots: &[Shot]) -> Palette {
    let frames: Vec<LabelledFrame<'_>> = shots
        .iter()
        .map(|shot| LabelledFrame {
            rgb: &shot.frame.data,
            width: shot.frame.width,
            height: shot.frame.height,
            leds: clear_leds(s, &shot.truth)
                .into_iter()
                .map(|l| LabelledLed {
                    position_px: l.pixel.into(),
                    colour: l.colour.clone(),
                })
                .collect(),
        })
        .collect();
    learn_palette(&frames, &PaletteParams::default()).expect("palette learns")
}

/// A colour-mode detector for the scenario's image size.
pub fn detector(s: &Scenario, palette: &Palette) -> LedDetector {
    let model = camera_model(&s.camera).expect("valid camera");
    let (w, h) = asterism_edge::vision::Projection::size(&model);
    let params = DetectorParams {
        palette: Some(palette.clone()),
        ..DetectorParams::default()
    };
    LedDetector::new(w, h, params).expect("detector")
}

/// How the blobs of a set of frames compare with their truth.
#[derive(Debug, Default)]
pub struct Matching {
    /// Centroid error of every found clear LED (px).
    pub errors: Vec<f64>,
    /// The largest centroid error: (px, frame, landmark id, LED index, truth pixel).
    pub worst: Option<(f64, usize, String, usize, [f64; 2])>,
    /// Clear lit LEDs with no blob: (frame, landmark id, LED index, pixel).
    pub missed: Vec<(usize, String, usize, [f64; 2])>,
    /// Blobs near no lit LED: (frame, centroid, area, colour name).
    pub extra: Vec<(usize, [f64; 2], u32, String)>,
    /// Found LEDs whose blob has another colour: (frame, truth colour, blob colour).
    pub wrong_colour: Vec<(usize, String, String)>,
    /// Clear lit LEDs looked for.
    pub expected: usize,
}

impl Matching {
    /// Adds frame `fi`'s `blobs`, judged against `t`, naming colours through `palette`.
    pub fn add(
        &mut self,
        fi: usize,
        blobs: &[Blob],
        t: &RenderTruth,
        s: &Scenario,
        palette: &Palette,
    ) {
        let name = |b: &Blob| match b.colour {
            Some(c) => palette.classes[usize::from(c)].name.clone(),
            None => "-".into(),
        };
        let at = |b: &Blob| [b.centroid_px.x, b.centroid_px.y];
        for led in clear_leds(s, t) {
            self.expected += 1;
            let near = blobs
                .iter()
                .map(|b| (px_dist(at(b), led.pixel), b))
                .filter(|(d, _)| *d < MATCH_RADIUS_PX)
                .min_by(|a, b| a.0.total_cmp(&b.0));
            match near {
                None => self
                    .missed
                    .push((fi, led.landmark_id.clone(), led.led_index, led.pixel)),
                Some((d, b)) => {
                    self.errors.push(d);
                    if self.worst.as_ref().is_none_or(|w| d > w.0) {
                        let id = led.landmark_id.clone();
                        self.worst = Some((d, fi, id, led.led_index, led.pixel));
                    }
                    if name(b) != led.colour {
                        self.wrong_colour.push((fi, led.colour.clone(), name(b)));
                    }
                }
            }
        }
        for b in blobs {
            let lit = t.leds.iter().filter(|l| l.lit);
            if !lit
                .into_iter()
                .any(|l| px_dist(at(b), l.pixel) < MATCH_RADIUS_PX)
            {
                self.extra.push((fi, at(b), b.area_px, name(b)));
            }
        }
    }

    /// "n=…, max …, median …" of the centroid errors.
    pub fn summary(&self) -> String {
        format!(
            "found {}/{} clear LEDs, centroid error max {:.4} px, median {:.4} px; \
             worst {:?}; missed {:?}; extra {:?}; wrong colour {:?}",
            self.errors.len(),
            self.expected,
            max(&self.errors),
            median(&self.errors),
            self.worst,
            self.missed,
            self.extra,
            self.wrong_colour
        )
    }
}

pub fn max(v: &[f64]) -> f64 {
    v.iter().copied().fold(f64::NAN, f64::max)
}

/// The median (NaN when empty).
pub fn median(v: &[f64]) -> f64 {
    quantile(v, 0.5)
}

/// The `q` quantile by nearest rank (NaN when empty).
pub fn quantile(v: &[f64], q: f64) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    if s.is_empty() {
        return f64::NAN;
    }
    s[((s.len() - 1) as f64 * q).round() as usize]
}
