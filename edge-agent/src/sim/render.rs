//! The renderer: ceiling texture, flickering lamps, LED spots lit only for the part of the exposure that
//! overlaps their flash, motion blur, gain, shot and read noise, 8-bit saturation.
//!
//! Radiometry: every source is given as DN per second of exposure at gain 1; a pixel's signal `s` (DN at
//! gain 1) is the time integral over the exposure. Output = `gain·s + √(gain²·s/k + σ_read²)·N(0,1)`,
//! rounded and clamped to 0..=255 (k = `camera.electrons_per_dn`; shot and read noise are both Gaussian,
//! so one draw with the summed variance is exact).
//!
//! LEDs are Gaussian spots centred on the projection of the LED's centre through the [`Projection`],
//! with σ² = (r_px/2)² + psf² (r_px the diffuser's projected radius) and the disc's flux, so the spot's
//! intensity-weighted centroid is the recorded centre. With motion blur, each of K sub-poses draws the
//! spot with the light of its slice of the exposure; the recorded centre is the projection at the middle
//! of the lit interval (flash ∩ exposure).

mod ceiling;
mod leds;
mod scene;

use super::mount::camera_in_map;
use super::noise::{PixelNoise, gaussian, quantize};
use super::pose::Twist;
use super::scenario::Scenario;
use crate::vision::Projection;
use asterism_model::Pose2;
use ceiling::{Cam, Ceiling, MAX_SUBS};
use leds::{Spot, draw_spot};
use nalgebra::{Isometry3, Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use scene::Scene;

/// An RGB image, 8 bits a channel, row-major, `data.len() == width·height·3`. Pixel (x, y) starts at
/// `(y·width + x)·3`; origin at the top-left pixel's centre, x right, y down.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    /// Width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// Interleaved RGB bytes.
    pub data: Vec<u8>,
}

impl Frame {
    /// A black frame.
    pub fn new(width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            data: vec![0; width as usize * height as usize * 3],
        }
    }

    /// The RGB value of pixel (x, y).
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
        let i = (y as usize * self.width as usize + x as usize) * 3;
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }
}

/// A time window [start, end] (s since the scenario start).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Interval {
    /// Start (s).
    pub start: f64,
    /// End (s), ≥ start.
    pub end: f64,
}

impl Interval {
    /// Length of the overlap with `other` (s), 0 if disjoint.
    pub fn overlap(&self, other: &Interval) -> f64 {
        (self.end.min(other.end) - self.start.max(other.start)).max(0.0)
    }
}

/// Ground truth of one LED that projects into the image.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LedTruth {
    /// Id of the landmark in the map document.
    pub landmark_id: String,
    /// Index of the landmark in the map document.
    pub landmark_index: usize,
    /// Index of the LED within its landmark.
    pub led_index: usize,
    /// Colour name from the palette.
    pub colour: String,
    /// Exact sub-pixel image position of the LED's centre (px; origin top-left pixel centre, y down).
    pub pixel: [f64; 2],
    /// Whether any part of the exposure overlapped the LED's flash.
    pub lit: bool,
    /// Fraction of the exposure the LED was lit (0–1).
    pub lit_fraction: f64,
    /// Installed LED position in the map (m): the map document's plus the survey error.
    pub position_m: [f64; 3],
}

/// What was rendered: the truth pose at mid-exposure and every LED in view.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RenderTruth {
    /// Robot pose (map frame) at the middle of the exposure.
    pub pose: Pose2,
    /// Rocking tilt (roll, pitch) in rad during the exposure.
    pub tilt: (f64, f64),
    /// The exposure window.
    pub exposure: Interval,
    /// LEDs that project inside the image, lit or not.
    pub leds: Vec<LedTruth>,
}

/// Why a frame could not be rendered.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// The output frame's size differs from the projection's.
    #[error("frame is {got:?} but the camera is {want:?}")]
    FrameSize {
        /// Frame size (w, h).
        got: (u32, u32),
        /// Camera size (w, h).
        want: (u32, u32),
    },
    /// The exposure window is not finite or ends before it starts.
    #[error("exposure window [{0}, {1}] is invalid")]
    Exposure(f64, f64),
}

/// An LED where it is really installed.
struct InstalledLed {
    landmark: usize,
    index: usize,
    position: Vector3<f64>,
    rgb: [f32; 3],
}

/// Mixed into the scenario seed for the installed LEDs' survey errors.
const LED_SEED: u64 = 0x5EED_0001;

/// The LEDs as installed, by (landmark, LED) index in document order: the map document's positions
/// plus a survey error of σ = `map.survey_sigma_m` per axis, three draws of `rng` per LED.
fn installed_positions(
    scenario: &Scenario,
    rng: &mut ChaCha8Rng,
) -> Vec<(usize, usize, Vector3<f64>)> {
    let sigma = scenario.map.survey_sigma_m;
    let mut out = Vec::new();
    for (li, lm) in scenario.map_document.landmarks.iter().enumerate() {
        for (i, led) in lm.leds.iter().enumerate() {
            let e = Vector3::new(gaussian(rng), gaussian(rng), gaussian(rng));
            out.push((li, i, Vector3::new(led.x, led.y, led.z) + sigma * e));
        }
    }
    out
}

/// Where a scenario's renderer installs its LEDs (metres, map frame), by (landmark, LED) index: the
/// truth a survey of the site should find, which the map document misses by its survey error.
pub fn installed_leds(scenario: &Scenario) -> Vec<(usize, usize, Vector3<f64>)> {
    let mut rng = ChaCha8Rng::seed_from_u64(scenario.seed ^ LED_SEED);
    installed_positions(scenario, &mut rng)
}

/// Renders camera frames of a scenario; every buffer is allocated in [`Renderer::new`].
pub struct Renderer {
    scenario: Scenario,
    projection: Box<dyn Projection>,
    width: usize,
    height: usize,
    /// Camera-frame rays by run and the ceiling pass's scratch.
    ceiling: Ceiling,
    /// Signal of one band of rows (DN at gain 1), RGB interleaved.
    acc: Vec<f32>,
    scene: Scene,
    /// LED spots of the current frame (capacity for every LED at every sub-pose).
    spots: Vec<Spot>,
    leds: Vec<InstalledLed>,
    noise: PixelNoise,
}

/// One sub-pose of the exposure: camera pose in the map and the slice of the exposure it stands for.
#[derive(Clone, Copy)]
struct SubPose {
    camera: Isometry3<f64>,
    slice: Interval,
}

impl Renderer {
    /// Prepares rays, buffers and the ceiling for `scenario` seen through `projection`. The installed LED
    /// positions are the map document's plus a survey error of σ = `map.survey_sigma_m` per axis, drawn
    /// from the scenario seed.
    pub fn new(scenario: &Scenario, projection: Box<dyn Projection>) -> Self {
        let (w, h) = projection.size();
        let (width, height) = (w as usize, h as usize);
        let mut rays = Vec::with_capacity(width * height);
        for y in 0..height {
            for x in 0..width {
                let r = projection.unproject(&Vector2::new(x as f64, y as f64));
                rays.push(match r {
                    Some(r) if r.z > 0.0 => [(r.x / r.z) as f32, (r.y / r.z) as f32, 1.0],
                    _ => [f32::NAN; 3],
                });
            }
        }
        let mut rng = ChaCha8Rng::seed_from_u64(scenario.seed ^ LED_SEED);
        let leds: Vec<InstalledLed> = installed_positions(scenario, &mut rng)
            .into_iter()
            .map(|(landmark, index, position)| {
                let colour = &scenario.map_document.landmarks[landmark].leds[index].colour;
                let c = scenario
                    .leds
                    .colours
                    .get(colour)
                    .copied()
                    .unwrap_or([1.0; 3]);
                InstalledLed {
                    landmark,
                    index,
                    position,
                    rgb: c.map(|v| v as f32),
                }
            })
            .collect();
        let scene = Scene::new(scenario);
        Self {
            ceiling: Ceiling::new(&rays, width, &scene),
            scene,
            noise: PixelNoise::new(&mut rng),
            scenario: scenario.clone(),
            projection,
            width,
            height,
            acc: vec![0.0; width * BAND_ROWS * 3],
            spots: Vec::with_capacity(leds.len() * MAX_SUBS),
            leds,
        }
    }

    /// Renders one exposure into `out`.
    ///
    /// `truth` is the robot's map pose at the middle of `exposure`; `twist` its body velocity, used to
    /// place the motion-blur sub-poses; `tilt` the body's rocking (roll, pitch) in rad; `flashes[i]` the
    /// flash window of landmark `i` of the map document (`None` or a missing entry: dark).
    pub fn render(
        &mut self,
        truth: &Pose2,
        twist: &Twist,
        tilt: (f64, f64),
        exposure: Interval,
        flashes: &[Option<Interval>],
        out: &mut Frame,
    ) -> Result<RenderTruth, RenderError> {
        let want = (self.width as u32, self.height as u32);
        if (out.width, out.height) != want || out.data.len() != 3 * self.width * self.height {
            return Err(RenderError::FrameSize {
                got: (out.width, out.height),
                want,
            });
        }
        let (t0, t1) = (exposure.start, exposure.end);
        if !(t0.is_finite() && t1.is_finite() && t1 > t0) {
            return Err(RenderError::Exposure(t0, t1));
        }
        // LEDs: sub-poses at most half a pixel apart; the ceiling: at most one pixel apart (its edges
        // are softened by the noise anyway, and it costs a full pass per sub-pose)
        let k_led = self.blur_samples(truth, twist, exposure);
        let k_ceiling = k_led.div_ceil(2);
        let mut subs = [SubPose {
            camera: Isometry3::identity(),
            slice: exposure,
        }; MAX_SUBS];
        self.scene.set_exposure(&self.scenario, t0, t1);
        self.sub_poses(truth, twist, tilt, exposure, &mut subs[..k_ceiling]);
        let cams = Self::cams(&subs[..k_ceiling]);
        self.sub_poses(truth, twist, tilt, exposure, &mut subs[..k_led]);
        let leds = self.led_spots(truth, twist, tilt, exposure, flashes, &subs[..k_led]);
        self.draw_bands(&cams[..k_ceiling], exposure, out);
        Ok(RenderTruth {
            pose: *truth,
            tilt,
            exposure,
            leds,
        })
    }

    /// Fills `subs` with equal slices of the exposure and the camera pose at each slice's middle.
    fn sub_poses(
        &self,
        truth: &Pose2,
        twist: &Twist,
        tilt: (f64, f64),
        exposure: Interval,
        subs: &mut [SubPose],
    ) {
        let (t0, t1) = (exposure.start, exposure.end);
        let (k, mid) = (subs.len() as f64, 0.5 * (t0 + t1));
        for (i, sub) in subs.iter_mut().enumerate() {
            let a = t0 + (t1 - t0) * i as f64 / k;
            let b = t0 + (t1 - t0) * (i + 1) as f64 / k;
            let pose = twist.integrate(truth, 0.5 * (a + b) - mid);
            sub.camera = camera_in_map(&pose, &self.scenario.camera.mount, tilt);
            sub.slice = Interval { start: a, end: b };
        }
    }

    /// Sub-poses needed so consecutive ones are at most half a pixel apart (1 without motion blur).
    fn blur_samples(&self, truth: &Pose2, twist: &Twist, exposure: Interval) -> usize {
        let cam = &self.scenario.camera;
        if !cam.motion_blur {
            return 1;
        }
        let dt = exposure.end - exposure.start;
        let c = camera_in_map(truth, &cam.mount, (0.0, 0.0))
            .translation
            .vector;
        let range = (self.scenario.ceiling.default_height_m - c.z).max(0.3);
        let half_diag = (self.width.pow(2) + self.height.pow(2)) as f64 * 0.25;
        let px = twist.v.abs() * dt * cam.fx / range + twist.omega.abs() * dt * half_diag.sqrt();
        ((2.0 * px).ceil() as usize).clamp(1, cam.blur_samples as usize)
    }

    /// The sub-poses' cameras in f32 for the ceiling pass.
    fn cams(subs: &[SubPose]) -> [Cam; MAX_SUBS] {
        let mut all = [Cam::default(); MAX_SUBS];
        for (slot, s) in all.iter_mut().zip(subs) {
            let r = s.camera.rotation.to_rotation_matrix();
            let m = r.matrix();
            let t = s.camera.translation.vector;
            *slot = Cam {
                m: std::array::from_fn(|i| m[(i / 3, i % 3)] as f32),
                c: [t.x as f32, t.y as f32, t.z as f32],
            };
        }
        all
    }

    /// Renders the image band by band: ceiling, queued LED spots, then gain, noise and rounding, so
    /// the signal of a band stays in cache.
    fn draw_bands(&mut self, cams: &[Cam], exposure: Interval, out: &mut Frame) {
        let cam = &self.scenario.camera;
        let (gain, noise) = (cam.gain as f32, cam.noise);
        let shot_var = (cam.gain * cam.gain / cam.electrons_per_dn) as f32;
        let read_var = (cam.read_noise_dn * cam.read_noise_dn) as f32;
        if noise {
            self.noise
                .reseed(self.scenario.seed ^ exposure.start.to_bits().rotate_left(17));
        }
        let psf = self.scenario.leds.psf_sigma_px;
        let row = 3 * self.width;
        for y0 in (0..self.height).step_by(BAND_ROWS) {
            let rows = BAND_ROWS.min(self.height - y0);
            let band = &mut self.acc[..rows * row];
            self.ceiling.draw_rows(&self.scene, cams, y0, band);
            for spot in &self.spots {
                draw_spot(band, y0, (self.width, self.height), psf, spot);
            }
            let out = &mut out.data[y0 * row..(y0 + rows) * row];
            if noise {
                self.noise.apply(band, gain, shot_var, read_var, out);
            } else {
                for (o, s) in out.iter_mut().zip(band.iter()) {
                    *o = quantize(gain * s);
                }
            }
        }
    }
}

/// Image rows rendered per band (the band's signal, 8 × 640 × 3 f32, stays in L1/L2 cache).
const BAND_ROWS: usize = 8;

#[cfg(test)]
mod tests;
