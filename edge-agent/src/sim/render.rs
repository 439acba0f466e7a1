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

mod scene;

use super::mount::camera_in_map;
use super::noise::{PixelNoise, gaussian};
use super::pose::{Pose, Twist};
use super::scenario::Scenario;
use crate::vision::Projection;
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
    pub pose: Pose,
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

/// Renders camera frames of a scenario; every buffer is allocated in [`Renderer::new`].
pub struct Renderer {
    scenario: Scenario,
    projection: Box<dyn Projection>,
    width: usize,
    height: usize,
    /// Camera-frame ray of each pixel (z = 1), NaN where the projection has none.
    rays: Vec<[f32; 3]>,
    /// Signal (DN at gain 1), RGB interleaved.
    acc: Vec<f32>,
    scene: Scene,
    leds: Vec<InstalledLed>,
    noise: PixelNoise,
    /// Output noise σ (DN) by signal bin (`SD_BINS_PER_DN` bins per DN at gain 1), up to saturation.
    noise_sd: Vec<f32>,
}

/// Resolution of the noise σ table (bins per DN of signal at gain 1).
const SD_BINS_PER_DN: f32 = 4.0;

/// σ (DN) of gain·(signal + shot) + read noise for each signal bin up to where the output saturates.
fn noise_table(s: &Scenario) -> Vec<f32> {
    let c = &s.camera;
    let top = 255.0 / c.gain + 10.0 * (c.read_noise_dn + 16.0);
    let n = (top * SD_BINS_PER_DN as f64) as usize + 1;
    (0..n)
        .map(|i| {
            let sig = (i as f64 + 0.5) / SD_BINS_PER_DN as f64;
            (c.gain * c.gain * sig / c.electrons_per_dn + c.read_noise_dn.powi(2)).sqrt() as f32
        })
        .collect()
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
        let mut rng = ChaCha8Rng::seed_from_u64(scenario.seed ^ 0x5EED_0001);
        let sigma = scenario.map.survey_sigma_m;
        let mut leds = Vec::new();
        for (li, lm) in scenario.map_document.landmarks.iter().enumerate() {
            for (i, led) in lm.leds.iter().enumerate() {
                let e = Vector3::new(gaussian(&mut rng), gaussian(&mut rng), gaussian(&mut rng));
                let c = scenario
                    .leds
                    .colours
                    .get(&led.colour)
                    .copied()
                    .unwrap_or([1.0; 3]);
                leds.push(InstalledLed {
                    landmark: li,
                    index: i,
                    position: Vector3::new(led.x, led.y, led.z) + sigma * e,
                    rgb: c.map(|v| v as f32),
                });
            }
        }
        Self {
            scene: Scene::new(scenario),
            noise: PixelNoise::new(&mut rng),
            scenario: scenario.clone(),
            projection,
            width,
            height,
            rays,
            acc: vec![0.0; width * height * 3],
            leds,
            noise_sd: noise_table(scenario),
        }
    }

    /// Renders one exposure into `out`.
    ///
    /// `truth` is the robot's map pose at the middle of `exposure`; `twist` its body velocity, used to
    /// place the motion-blur sub-poses; `tilt` the body's rocking (roll, pitch) in rad; `flashes[i]` the
    /// flash window of landmark `i` of the map document (`None` or a missing entry: dark).
    pub fn render(
        &mut self,
        truth: &Pose,
        twist: &Twist,
        tilt: (f64, f64),
        exposure: Interval,
        flashes: &[Option<Interval>],
        out: &mut Frame,
    ) -> Result<RenderTruth, RenderError> {
        let want = (self.width as u32, self.height as u32);
        if (out.width, out.height) != want || out.data.len() != self.acc.len() {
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
        }; 16];
        self.scene.set_exposure(&self.scenario, t0, t1);
        self.sub_poses(truth, twist, tilt, exposure, &mut subs[..k_ceiling]);
        self.draw_ceiling(&subs[..k_ceiling]);
        self.sub_poses(truth, twist, tilt, exposure, &mut subs[..k_led]);
        let leds = self.draw_leds(truth, twist, tilt, exposure, flashes, &subs[..k_led]);
        self.finish(exposure, out);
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
        truth: &Pose,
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
            let pose = truth.integrate(twist, 0.5 * (a + b) - mid);
            sub.camera = camera_in_map(&pose, &self.scenario.camera.mount, tilt);
            sub.slice = Interval { start: a, end: b };
        }
    }

    /// Sub-poses needed so consecutive ones are at most half a pixel apart (1 without motion blur).
    fn blur_samples(&self, truth: &Pose, twist: &Twist, exposure: Interval) -> usize {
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

    /// Fills `acc` with the ceiling and lamps, averaged over the sub-poses.
    fn draw_ceiling(&mut self, subs: &[SubPose]) {
        let weight = 1.0 / subs.len() as f32;
        let mut all = [([0.0f32; 9], [0.0f32; 3]); 16];
        for (slot, s) in all.iter_mut().zip(subs) {
            let r = s.camera.rotation.to_rotation_matrix();
            let m = r.matrix();
            let t = s.camera.translation.vector;
            *slot = (
                std::array::from_fn(|i| m[(i / 3, i % 3)] as f32),
                [t.x as f32, t.y as f32, t.z as f32],
            );
        }
        let cams = &all[..subs.len()];
        for (ray, px) in self.rays.iter().zip(self.acc.chunks_exact_mut(3)) {
            let mut sum = [0.0f32; 3];
            if !ray[0].is_nan() {
                for (m, c) in cams {
                    let d = [
                        m[0] * ray[0] + m[1] * ray[1] + m[2],
                        m[3] * ray[0] + m[4] * ray[1] + m[5],
                        m[6] * ray[0] + m[7] * ray[1] + m[8],
                    ];
                    if d[2] > 1e-6 {
                        let e = self.scene.shade(self.scene.hit(*c, d));
                        sum = [sum[0] + e[0], sum[1] + e[1], sum[2] + e[2]];
                    }
                }
            }
            px.copy_from_slice(&[sum[0] * weight, sum[1] * weight, sum[2] * weight]);
        }
    }

    /// Records every LED in view and draws the lit ones; returns their truth.
    fn draw_leds(
        &mut self,
        truth: &Pose,
        twist: &Twist,
        tilt: (f64, f64),
        exposure: Interval,
        flashes: &[Option<Interval>],
        subs: &[SubPose],
    ) -> Vec<LedTruth> {
        let mut truths = Vec::new();
        let mid = 0.5 * (exposure.start + exposure.end);
        let radiance = self.scenario.leds.radiance_dn_per_s;
        for li in 0..self.leds.len() {
            let led = &self.leds[li];
            let flash = flashes.get(led.landmark).copied().flatten();
            let lit = flash.map_or(0.0, |f| exposure.overlap(&f));
            let t_ref = match flash {
                Some(f) if lit > 0.0 => {
                    0.5 * (f.start.max(exposure.start) + f.end.min(exposure.end))
                }
                _ => mid,
            };
            let pose = truth.integrate(twist, t_ref - mid);
            let cam = camera_in_map(&pose, &self.scenario.camera.mount, tilt);
            let Some((px, _)) = self.spot(&cam, &led.position) else {
                continue;
            };
            let (w, h) = (self.width as f64, self.height as f64);
            if !(px.x >= -0.5 && px.x < w - 0.5 && px.y >= -0.5 && px.y < h - 0.5) {
                continue;
            }
            let lm = &self.scenario.map_document.landmarks[led.landmark];
            truths.push(LedTruth {
                landmark_id: lm.id.clone(),
                landmark_index: led.landmark,
                led_index: led.index,
                colour: lm.leds[led.index].colour.clone(),
                pixel: [px.x, px.y],
                lit: lit > 0.0,
                lit_fraction: lit / (exposure.end - exposure.start),
                position_m: led.position.into(),
            });
            let Some(f) = flash else { continue };
            for sub in subs {
                let t = f.overlap(&sub.slice);
                let position = self.leds[li].position;
                if let (true, Some((c, r2))) = (t > 0.0, self.spot(&sub.camera, &position)) {
                    let rgb = self.leds[li].rgb;
                    self.draw_spot(c, r2, radiance * t, rgb);
                }
            }
        }
        truths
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

    /// Adds a Gaussian spot with the flux of a disc of radius² `r2` (px²) at surface exposure
    /// `exposure` (DN at gain 1), σ² = r2/4 + psf², coloured `rgb`.
    fn draw_spot(&mut self, c: Vector2<f64>, r2: f64, exposure: f64, rgb: [f32; 3]) {
        let psf = self.scenario.leds.psf_sigma_px;
        let sigma2 = (0.25 * r2 + psf * psf).min(MAX_SIGMA_PX * MAX_SIGMA_PX);
        let sigma = sigma2.sqrt();
        let peak = (exposure * r2 / (2.0 * sigma2)) as f32;
        let reach = 4.0 * sigma;
        let x0 = (c.x - reach).floor().max(0.0) as usize;
        let x1 = ((c.x + reach).ceil() as usize).min(self.width - 1);
        let y0 = (c.y - reach).floor().max(0.0) as usize;
        let y1 = ((c.y + reach).ceil() as usize).min(self.height - 1);
        if c.x + reach < 0.0 || c.y + reach < 0.0 || x0 > x1 || y0 > y1 {
            return;
        }
        let mut gx = [0.0f32; WINDOW];
        for (i, x) in (x0..=x1).enumerate() {
            gx[i] = (-(x as f64 - c.x).powi(2) / (2.0 * sigma2)).exp() as f32;
        }
        for y in y0..=y1 {
            let gy = peak * (-(y as f64 - c.y).powi(2) / (2.0 * sigma2)).exp() as f32;
            let row = &mut self.acc[(y * self.width + x0) * 3..(y * self.width + x1 + 1) * 3];
            for (px, g) in row.chunks_exact_mut(3).zip(&gx) {
                let v = gy * g;
                px[0] += v * rgb[0];
                px[1] += v * rgb[1];
                px[2] += v * rgb[2];
            }
        }
    }

    /// Gain, shot and read noise, rounding and saturation from `acc` into `out`.
    fn finish(&mut self, exposure: Interval, out: &mut Frame) {
        let cam = &self.scenario.camera;
        let gain = cam.gain as f32;
        if !cam.noise {
            for (o, s) in out.data.iter_mut().zip(&self.acc) {
                *o = ((gain * s).clamp(0.0, 255.0) + 0.5) as u8;
            }
            return;
        }
        self.noise
            .reseed(self.scenario.seed ^ exposure.start.to_bits().rotate_left(17));
        let sd = &self.noise_sd;
        let last = sd.len() - 1;
        for (o, s) in out.data.iter_mut().zip(&self.acc) {
            // σ looked up in quarter-DN bins of the signal: one table read instead of a square root
            let i = ((s * SD_BINS_PER_DN) as usize).min(last);
            let v = gain * s + sd[i] * self.noise.sample();
            *o = (v.clamp(0.0, 255.0) + 0.5) as u8;
        }
    }
}

/// Largest LED spot σ drawn (px); closer LEDs are drawn at this size.
const MAX_SIGMA_PX: f64 = 15.0;
/// Spot window length: 2·4σ + 3 pixels.
const WINDOW: usize = 2 * 4 * MAX_SIGMA_PX as usize + 3;
