//! Colour calibration: learns a [`Palette`] from frames in which the caller knows where each LED is
//! and what colour it has (landmarks of a known map, seen from a known pose).

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

use super::palette::{ColourClass, MAX_CLASSES, MIN_CHROMA_SIGMA, Palette, PaletteError, chroma};

/// One LED known to be in view.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelledLed {
    /// Approximate centre, pixels (origin at the top-left pixel's centre, x right, y down).
    pub position_px: Vector2<f64>,
    /// Colour name (becomes the class name).
    pub colour: String,
}

/// An RGB frame (`width × height × 3` bytes, row-major) with the LEDs in view.
#[derive(Debug, Clone)]
pub struct LabelledFrame<'a> {
    /// Interleaved 8-bit RGB.
    pub rgb: &'a [u8],
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// The LEDs in view.
    pub leds: Vec<LabelledLed>,
}

/// Settings of [`learn_palette`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PaletteParams {
    /// Half-size of the square window sampled around each given LED position, pixels.
    pub window_px: u32,
    /// Only pixels at least this fraction of the LED's peak brightness are sampled (its core, not
    /// its noisy halo); also sets the class `min_brightness` as this fraction of the dimmest peak.
    pub core_fraction: f32,
    /// Channel value counted as clipped; clipped pixels are not sampled.
    pub saturation_level: u8,
    /// Gate of the learned classes, in σ of the learned spread.
    pub gate_sigma: f32,
    /// Fewest sampled pixels a colour needs.
    pub min_samples: usize,
    /// An LED whose brightest pixel in the window is below this (0–255) is not sampled at all
    /// (it was not lit, or the position is wrong).
    pub min_peak: u8,
}

impl Default for PaletteParams {
    /// 4 px window, core at 50 % of the peak, clipping at 250, gate 4σ, 20 samples, peak ≥ 64.
    fn default() -> Self {
        Self {
            window_px: 4,
            core_fraction: 0.5,
            saturation_level: 250,
            gate_sigma: 4.0,
            min_samples: 20,
            min_peak: 64,
        }
    }
}

/// Per-colour sums of the chromaticity samples.
#[derive(Default)]
struct Stats {
    name: String,
    n: usize,
    sum: [f64; 2],
    sum_sq: [f64; 3],
    dimmest_peak: u8,
}

/// Learns one class per colour name, in order of first appearance: mean and covariance of the
/// chromaticity of the unclipped core pixels of the LEDs, σ floored at [`MIN_CHROMA_SIGMA`], gate
/// `gate_sigma`, and `min_brightness` = `core_fraction` × the dimmest LED peak of that colour.
pub fn learn_palette(
    frames: &[LabelledFrame<'_>],
    params: &PaletteParams,
) -> Result<Palette, PaletteError> {
    let mut stats: Vec<Stats> = Vec::new();
    for (fi, frame) in frames.iter().enumerate() {
        let (w, h) = (frame.width as usize, frame.height as usize);
        let expected = w * h * 3;
        if frame.rgb.len() != expected {
            return Err(PaletteError::FrameSize {
                frame: fi,
                expected,
                got: frame.rgb.len(),
            });
        }
        for led in &frame.leds {
            let p = led.position_px;
            let inside = p.x > -0.5 && p.y > -0.5 && p.x < w as f64 - 0.5 && p.y < h as f64 - 0.5;
            if !inside {
                return Err(PaletteError::OutsideFrame {
                    frame: fi,
                    colour: led.colour.clone(),
                    x: p.x,
                    y: p.y,
                });
            }
            let idx = match stats.iter().position(|s| s.name == led.colour) {
                Some(i) => i,
                None => {
                    stats.push(Stats {
                        name: led.colour.clone(),
                        dimmest_peak: u8::MAX,
                        ..Stats::default()
                    });
                    stats.len() - 1
                }
            };
            sample_led(frame, p, params, &mut stats[idx]);
        }
    }
    if stats.is_empty() || stats.len() > MAX_CLASSES {
        return Err(PaletteError::ClassCount(stats.len()));
    }
    let classes = stats
        .into_iter()
        .map(|s| finish_class(s, params))
        .collect::<Result<Vec<_>, _>>()?;
    let palette = Palette { classes };
    palette.validate()?;
    Ok(palette)
}

/// Adds the core pixels of the window around `p` to `s`.
fn sample_led(frame: &LabelledFrame<'_>, p: Vector2<f64>, params: &PaletteParams, s: &mut Stats) {
    let (w, h) = (frame.width as i64, frame.height as i64);
    let r = i64::from(params.window_px);
    let (cx, cy) = (p.x.round() as i64, p.y.round() as i64);
    let (x0, x1) = ((cx - r).max(0), (cx + r).min(w - 1));
    let (y0, y1) = ((cy - r).max(0), (cy + r).min(h - 1));
    let pixel = |x: i64, y: i64| {
        let i = ((y * w + x) * 3) as usize;
        [frame.rgb[i], frame.rgb[i + 1], frame.rgb[i + 2]]
    };
    let bright = |c: [u8; 3]| c[0].max(c[1]).max(c[2]);
    let peak = (y0..=y1)
        .flat_map(|y| (x0..=x1).map(move |x| (x, y)))
        .map(|(x, y)| bright(pixel(x, y)))
        .max()
        .unwrap_or(0);
    if peak < params.min_peak {
        return;
    }
    s.dimmest_peak = s.dimmest_peak.min(peak);
    let core = (f32::from(peak) * params.core_fraction).max(1.0);
    for y in y0..=y1 {
        for x in x0..=x1 {
            let c = pixel(x, y);
            let b = bright(c);
            if f32::from(b) < core || b >= params.saturation_level {
                continue;
            }
            if let Some([r, g]) = chroma(c) {
                let (r, g) = (f64::from(r), f64::from(g));
                s.n += 1;
                s.sum[0] += r;
                s.sum[1] += g;
                s.sum_sq[0] += r * r;
                s.sum_sq[1] += r * g;
                s.sum_sq[2] += g * g;
            }
        }
    }
}

fn finish_class(s: Stats, params: &PaletteParams) -> Result<ColourClass, PaletteError> {
    if s.n < params.min_samples.max(2) {
        return Err(PaletteError::TooFewSamples {
            colour: s.name,
            samples: s.n,
            needed: params.min_samples.max(2),
        });
    }
    let n = s.n as f64;
    let mean = [s.sum[0] / n, s.sum[1] / n];
    // Sample covariance, with the σ floor added to the diagonal.
    let floor = f64::from(MIN_CHROMA_SIGMA).powi(2);
    let var_r = (s.sum_sq[0] / n - mean[0] * mean[0]).max(0.0) + floor;
    let cov_rg = s.sum_sq[1] / n - mean[0] * mean[1];
    let var_g = (s.sum_sq[2] / n - mean[1] * mean[1]).max(0.0) + floor;
    let min_brightness = (f32::from(s.dimmest_peak) * params.core_fraction)
        .round()
        .clamp(1.0, 255.0);
    Ok(ColourClass {
        name: s.name,
        mean: [mean[0] as f32, mean[1] as f32],
        cov: [var_r as f32, cov_rg as f32, var_g as f32],
        gate: params.gate_sigma,
        min_brightness: min_brightness as u8,
    })
}

#[cfg(test)]
mod tests;
