//! LED truth and spots: every LED in view is recorded, and each lit sub-pose's spot is queued as a
//! [`Spot`] and drawn band by band ([`draw_spot`]) with the same values as drawing it whole.

use super::{InstalledLed, Interval, LedTruth, Renderer, SubPose};
use crate::sim::mount::camera_in_map;
use crate::sim::pose::Twist;
use asterism_model::Pose2;
use nalgebra::{Isometry3, Vector2, Vector3};

/// One Gaussian spot to add to the signal.
#[derive(Debug, Clone, Copy)]
pub(super) struct Spot {
    /// Centre (px).
    c: Vector2<f64>,
    /// The diffuser's projected radius² (px²).
    r2: f64,
    /// Surface exposure (DN at gain 1).
    exposure: f64,
    /// LED colour (relative RGB).
    rgb: [f32; 3],
}

/// Largest LED spot σ drawn (px); closer LEDs are drawn at this size.
const MAX_SIGMA_PX: f64 = 15.0;
/// Spot window length: 2·4σ + 3 pixels.
const WINDOW: usize = 2 * 4 * MAX_SIGMA_PX as usize + 3;

impl Renderer {
    /// Records every LED in view and queues the lit ones' spots in `self.spots`; returns their truth.
    pub(super) fn led_spots(
        &mut self,
        truth: &Pose2,
        twist: &Twist,
        tilt: (f64, f64),
        exposure: Interval,
        flashes: &[Option<Interval>],
        subs: &[SubPose],
    ) -> Vec<LedTruth> {
        let mut truths = Vec::new();
        self.spots.clear();
        let mid = 0.5 * (exposure.start + exposure.end);
        let radiance = self.scenario.leds.radiance_dn_per_s;
        for led in &self.leds {
            let flash = flashes.get(led.landmark).copied().flatten();
            let lit = flash.map_or(0.0, |f| exposure.overlap(&f));
            let t_ref = match flash {
                Some(f) if lit > 0.0 => {
                    0.5 * (f.start.max(exposure.start) + f.end.min(exposure.end))
                }
                _ => mid,
            };
            let pose = twist.integrate(truth, t_ref - mid);
            let cam = camera_in_map(&pose, &self.scenario.camera.mount, tilt);
            let Some((px, _)) = self.spot(&cam, &led.position) else {
                continue;
            };
            let (w, h) = (self.width as f64, self.height as f64);
            if !(px.x >= -0.5 && px.x < w - 0.5 && px.y >= -0.5 && px.y < h - 0.5) {
                continue;
            }
            truths.push(self.truth(led, px, lit / (exposure.end - exposure.start)));
            let Some(f) = flash else { continue };
            for sub in subs {
                let t = f.overlap(&sub.slice);
                if let (true, Some((c, r2))) = (t > 0.0, self.spot(&sub.camera, &led.position)) {
                    let (exposure, rgb) = (radiance * t, led.rgb);
                    self.spots.push(Spot {
                        c,
                        r2,
                        exposure,
                        rgb,
                    });
                }
            }
        }
        truths
    }

    /// The truth record of `led` seen at `px`, lit for `lit_fraction` of the exposure.
    fn truth(&self, led: &InstalledLed, px: Vector2<f64>, lit_fraction: f64) -> LedTruth {
        let lm = &self.scenario.map_document.landmarks[led.landmark];
        LedTruth {
            landmark_id: lm.id.clone(),
            landmark_index: led.landmark,
            led_index: led.index,
            colour: lm.leds[led.index].colour.clone(),
            pixel: [px.x, px.y],
            lit: lit_fraction > 0.0,
            lit_fraction,
            position_m: led.position.into(),
        }
    }

    /// Projects an LED for a camera pose: its centre (px) and its diffuser's projected radius² (px²).
    fn spot(
        &self,
        camera: &Isometry3<f64>,
        position: &Vector3<f64>,
    ) -> Option<(Vector2<f64>, f64)> {
        let p = camera.inverse_transform_point(&(*position).into()).coords;
        let centre = self.projection.project(&p)?;
        let n = p.norm();
        let r = 0.5 * self.scenario.leds.diameter_m;
        // two directions perpendicular to the line of sight
        let e1 = p
            .cross(&Vector3::y())
            .try_normalize(1e-12)
            .unwrap_or(Vector3::x());
        let e2 = p.cross(&e1) / n;
        let mut r2 = 0.0;
        for e in [e1, e2] {
            let q = self.projection.project(&(p + r * e))?;
            r2 += 0.5 * (q - centre).norm_squared();
        }
        Some((centre, r2))
    }
}

/// Adds the rows `y0..y0 + band.len() / (3·width)` of a Gaussian spot with the flux of a disc of
/// radius² `r2` (px²) at surface exposure `exposure` (DN at gain 1), σ² = r2/4 + psf² (`psf` in px),
/// coloured `rgb`, to `band` (RGB signal rows of a `width` × `height` image).
pub(super) fn draw_spot(
    band: &mut [f32],
    y0: usize,
    (width, height): (usize, usize),
    psf: f64,
    spot: &Spot,
) {
    let Spot {
        c,
        r2,
        exposure,
        rgb,
    } = *spot;
    let sigma2 = (0.25 * r2 + psf * psf).min(MAX_SIGMA_PX * MAX_SIGMA_PX);
    let sigma = sigma2.sqrt();
    let peak = (exposure * r2 / (2.0 * sigma2)) as f32;
    let reach = 4.0 * sigma;
    let x0 = (c.x - reach).floor().max(0.0) as usize;
    let x1 = ((c.x + reach).ceil() as usize).min(width - 1);
    let top = (c.y - reach).floor().max(0.0) as usize;
    let bottom = ((c.y + reach).ceil() as usize).min(height - 1);
    let (top, bottom) = (top.max(y0), bottom.min(y0 + band.len() / (3 * width) - 1));
    if c.x + reach < 0.0 || c.y + reach < 0.0 || x0 > x1 || top > bottom {
        return;
    }
    let mut gx = [0.0f32; WINDOW];
    for (i, x) in (x0..=x1).enumerate() {
        gx[i] = (-(x as f64 - c.x).powi(2) / (2.0 * sigma2)).exp() as f32;
    }
    for y in top..=bottom {
        let gy = peak * (-(y as f64 - c.y).powi(2) / (2.0 * sigma2)).exp() as f32;
        let row = (y - y0) * width;
        for (px, g) in band[(row + x0) * 3..(row + x1 + 1) * 3]
            .chunks_exact_mut(3)
            .zip(&gx)
        {
            let v = gy * g;
            px[0] += v * rgb[0];
            px[1] += v * rgb[1];
            px[2] += v * rgb[2];
        }
    }
}
