//! LED colour palette: per colour class, chromaticity statistics and a minimum brightness; learned
//! from frames of known landmarks ([`learn_palette`](crate::vision::learn_palette)) and saved to the edge config (serde).
//!
//! Colour is judged by *chromaticity* (r, g) = (R, G) / (R + G + B), which does not depend on
//! brightness and stays defined for white (1/3, 1/3), unlike hue. A pixel belongs to a class when its
//! Mahalanobis distance to the class mean is at most the class `gate` and its brightness (largest
//! channel) is at least `min_brightness`; the nearest such class wins.

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Most colour classes a palette may have (the detector keeps a fixed-size vote array per blob).
pub const MAX_CLASSES: usize = 16;
/// Smallest chromaticity σ a learned class gets, so a few very uniform samples do not make an
/// over-tight class (camera noise alone is about this large).
pub const MIN_CHROMA_SIGMA: f32 = 0.01;

/// One LED colour.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ColourClass {
    /// Name used in the landmark map (`red`, `green`, …).
    pub name: String,
    /// Mean chromaticity (r, g), dimensionless.
    pub mean: [f32; 2],
    /// Chromaticity covariance (σrr², σrg, σgg²).
    pub cov: [f32; 3],
    /// Largest accepted Mahalanobis distance from `mean`, in σ.
    pub gate: f32,
    /// Smallest brightness (largest channel, 0–255) at which a pixel may vote for this class.
    pub min_brightness: u8,
}

/// The set of LED colours a detector recognises; the index of a class is the blob's `colour`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Palette {
    /// The classes, at most [`MAX_CLASSES`].
    pub classes: Vec<ColourClass>,
}

/// Why a palette is unusable or could not be learned.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum PaletteError {
    /// No classes, or more than [`MAX_CLASSES`].
    #[error("palette must have 1..={MAX_CLASSES} classes, has {0}")]
    ClassCount(usize),
    /// A class has a non-finite or non-positive-definite covariance, or a non-positive gate.
    #[error("colour class `{0}` has an invalid covariance or gate")]
    BadClass(String),
    /// A calibration frame's buffer length does not match its size.
    #[error("calibration frame {frame}: buffer has {got} bytes, expected {expected}")]
    FrameSize {
        /// Index of the frame.
        frame: usize,
        /// Bytes expected (width × height × 3).
        expected: usize,
        /// Bytes given.
        got: usize,
    },
    /// An LED position lies outside its frame.
    #[error("calibration frame {frame}: LED `{colour}` at {x:.1},{y:.1} is outside the image")]
    OutsideFrame {
        /// Index of the frame.
        frame: usize,
        /// The LED's colour name.
        colour: String,
        /// Pixel x.
        x: f64,
        /// Pixel y.
        y: f64,
    },
    /// Too few usable (bright, unclipped) pixels were found for a colour.
    #[error("colour `{colour}`: only {samples} usable pixels near its LEDs (need {needed})")]
    TooFewSamples {
        /// The colour name.
        colour: String,
        /// Pixels found.
        samples: usize,
        /// Pixels needed.
        needed: usize,
    },
}

/// Chromaticity (r, g) of an RGB triple; `None` for black.
pub fn chroma(rgb: [u8; 3]) -> Option<[f32; 2]> {
    let sum = u32::from(rgb[0]) + u32::from(rgb[1]) + u32::from(rgb[2]);
    (sum > 0).then(|| {
        let inv = 1.0 / sum as f32;
        [f32::from(rgb[0]) * inv, f32::from(rgb[1]) * inv]
    })
}

impl ColourClass {
    fn inverse_cov(&self) -> Option<[f32; 3]> {
        let [a, b, c] = self.cov;
        let det = a * c - b * b;
        let ok = [a, b, c, det].iter().all(|v| v.is_finite()) && a > 0.0 && det > 0.0;
        ok.then(|| [c / det, -b / det, a / det])
    }
}

impl Palette {
    /// Saturated red, green, blue, yellow and white LEDs as a typical colour camera renders them
    /// (chromaticity means (0.70, 0.18), (0.15, 0.70), (0.12, 0.20), (0.52, 0.42), (1/3, 1/3)),
    /// isotropic σ = 0.04, gate 3σ, minimum brightness 96. Good enough to start; learn the real
    /// palette with [`learn_palette`](crate::vision::learn_palette).
    pub fn default_rgb() -> Self {
        let class = |name: &str, r: f32, g: f32| ColourClass {
            name: name.to_owned(),
            mean: [r, g],
            cov: [0.04 * 0.04, 0.0, 0.04 * 0.04],
            gate: 3.0,
            min_brightness: 96,
        };
        Self {
            classes: vec![
                class("red", 0.70, 0.18),
                class("green", 0.15, 0.70),
                class("blue", 0.12, 0.20),
                class("yellow", 0.52, 0.42),
                class("white", 1.0 / 3.0, 1.0 / 3.0),
            ],
        }
    }

    /// Checks class count, covariances and gates.
    pub fn validate(&self) -> Result<(), PaletteError> {
        if self.classes.is_empty() || self.classes.len() > MAX_CLASSES {
            return Err(PaletteError::ClassCount(self.classes.len()));
        }
        for c in &self.classes {
            if c.inverse_cov().is_none() || !(c.gate > 0.0 && c.gate.is_finite()) {
                return Err(PaletteError::BadClass(c.name.clone()));
            }
        }
        Ok(())
    }

    /// Index of the class called `name`.
    pub fn index_of(&self, name: &str) -> Option<u16> {
        self.classes
            .iter()
            .position(|c| c.name == name)
            .map(|i| i as u16)
    }

    /// Class of one pixel (see the module docs); `None` if it matches none. Slow path for tools:
    /// the detector uses a precomputed form.
    pub fn classify(&self, rgb: [u8; 3]) -> Option<u16> {
        Compiled::new(self).ok()?.classify(rgb, 1.0)
    }
}

/// A validated palette with inverted covariances, for the per-pixel hot path.
#[derive(Debug, Clone)]
pub(crate) struct Compiled {
    classes: Vec<(Vector2<f32>, [f32; 3], f32, u8)>,
}

impl Compiled {
    pub(crate) fn new(p: &Palette) -> Result<Self, PaletteError> {
        p.validate()?;
        let classes = p
            .classes
            .iter()
            .map(|c| {
                let inv = c.inverse_cov().expect("validated");
                (
                    Vector2::from(c.mean),
                    inv,
                    c.gate * c.gate,
                    c.min_brightness,
                )
            })
            .collect();
        Ok(Self { classes })
    }

    /// The smallest class `min_brightness`: dimmer pixels cast no colour vote at all.
    pub(crate) fn min_brightness(&self) -> u8 {
        self.classes.iter().map(|c| c.3).min().unwrap_or(u8::MAX)
    }

    /// Nearest class within `gate_scale` × its gate, ignoring brightness when `gate_scale` > 1
    /// (the relaxed test used to build the foreground mask).
    pub(crate) fn classify(&self, rgb: [u8; 3], gate_scale: f32) -> Option<u16> {
        let ch = chroma(rgb)?;
        let bright = rgb[0].max(rgb[1]).max(rgb[2]);
        let mut best = None;
        let mut best_d2 = f32::INFINITY;
        for (i, (mean, inv, gate2, min_b)) in self.classes.iter().enumerate() {
            if gate_scale <= 1.0 && bright < *min_b {
                continue;
            }
            let (dr, dg) = (ch[0] - mean.x, ch[1] - mean.y);
            // d² = Δᵀ Σ⁻¹ Δ
            let d2 = inv[0] * dr * dr + 2.0 * inv[1] * dr * dg + inv[2] * dg * dg;
            if d2 <= gate2 * gate_scale * gate_scale && d2 < best_d2 {
                best_d2 = d2;
                best = Some(i as u16);
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_palette_classifies_saturated_leds() {
        let p = Palette::default_rgb();
        p.validate().unwrap();
        assert_eq!(p.classify([250, 60, 50]), p.index_of("red"));
        assert_eq!(p.classify([40, 240, 60]), p.index_of("green"));
        assert_eq!(p.classify([30, 60, 250]), p.index_of("blue"));
        assert_eq!(p.classify([250, 200, 30]), p.index_of("yellow"));
        assert_eq!(p.classify([230, 235, 228]), p.index_of("white"));
        // Too dim, and an in-between orange, match nothing.
        assert_eq!(p.classify([60, 15, 12]), None);
        assert_eq!(p.classify([250, 130, 20]), None);
    }

    #[test]
    fn palette_round_trips_through_json() {
        let p = Palette::default_rgb();
        let text = serde_json::to_string(&p).unwrap();
        assert_eq!(serde_json::from_str::<Palette>(&text).unwrap(), p);
    }

    #[test]
    fn invalid_palettes_are_rejected() {
        assert_eq!(
            Palette { classes: vec![] }.validate(),
            Err(PaletteError::ClassCount(0))
        );
        let mut p = Palette::default_rgb();
        p.classes[1].cov = [0.0, 0.0, 0.0];
        assert_eq!(p.validate(), Err(PaletteError::BadClass("green".into())));
    }
}
