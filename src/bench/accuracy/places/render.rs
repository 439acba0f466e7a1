//! Rendering of the `places` suite's panoramas under what real cameras do, and the features of
//! both paths (attention windows and binary keypoints) of every frame.
//!
//! Conditions of a held-out panorama: the nominal render; the exposure one stop longer and one stop
//! shorter (rendered so: twice or half the light); a motion blur (the nominal frame averaged over 9
//! pixels along the image x axis, a robot at 1 m/s with a 50 ms exposure); JPEG at quality 70
//! (encoded and decoded with the `image` crate); extra sensor noise (Gaussian, σ = 6 DN on every
//! channel, seeded); and a viewpoint a metre off the training path (the panorama rendered at the
//! training spot moved by the design's `off_path_m`).

use std::io::Cursor;

use asterism_edge::sim::pose::Twist;
use asterism_edge::sim::render::{Frame, Interval, Renderer};
use asterism_edge::vision::words::{FeatureKind, WordExtractor};
use asterism_model::Pose2;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::designs::Design;

/// What a held-out frame went through.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Condition {
    /// As rendered.
    Nominal,
    /// One stop more light.
    ExposurePlus1Ev,
    /// One stop less light.
    ExposureMinus1Ev,
    /// Averaged over 9 px along x.
    MotionBlur,
    /// JPEG quality 70.
    Jpeg70,
    /// Gaussian noise σ = 6 DN.
    Noise,
    /// Rendered a metre off the training spot.
    OffPath,
}

/// The conditions derived from the nominal render of a held-out frame (without a new render).
const DERIVED: [Condition; 3] = [Condition::MotionBlur, Condition::Jpeg70, Condition::Noise];

impl Condition {
    /// Every condition, nominal first.
    pub const ALL: [Condition; 7] = [
        Condition::Nominal,
        Condition::ExposurePlus1Ev,
        Condition::ExposureMinus1Ev,
        Condition::MotionBlur,
        Condition::Jpeg70,
        Condition::Noise,
        Condition::OffPath,
    ];

    /// Its name in tables and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Condition::Nominal => "nominal",
            Condition::ExposurePlus1Ev => "+1 EV",
            Condition::ExposureMinus1Ev => "−1 EV",
            Condition::MotionBlur => "motion blur",
            Condition::Jpeg70 => "JPEG 70",
            Condition::Noise => "noise",
            Condition::OffPath => "1 m off path",
        }
    }
}

/// The descriptors of one frame on both feature paths.
#[derive(Debug, Clone, Default)]
pub struct FrameFeatures {
    /// Attention-window descriptors.
    pub windows: Vec<Vec<f32>>,
    /// Binary descriptors.
    pub binary: Vec<[u8; 32]>,
}

/// One rendered panorama: its place (`None` for a control), spot index, condition and frames.
pub struct Panorama {
    /// Place index in the design.
    pub place: Option<usize>,
    /// Spot index within the place (0 = training spot).
    pub spot: usize,
    /// What its frames went through.
    pub condition: Condition,
    /// Features of each frame.
    pub frames: Vec<FrameFeatures>,
}

/// Renderers, extractors and buffers of one design.
struct Studio {
    normal: Renderer,
    changed: Renderer,
    frame: Frame,
    windows: WordExtractor,
    binary: WordExtractor,
    exposure_s: f64,
    frames: usize,
    rng: ChaCha8Rng,
}

impl Studio {
    fn features(&mut self, rgb: &[u8]) -> anyhow::Result<FrameFeatures> {
        self.windows.extract(rgb)?;
        self.binary.extract(rgb)?;
        let windows = match &self.windows {
            WordExtractor::Windows(_, f) => f.iter().map(|f| f.descriptor.to_vec()).collect(),
            WordExtractor::Binary(..) => Vec::new(),
        };
        let binary = match &self.binary {
            WordExtractor::Binary(_, f) => f.iter().map(|f| f.descriptor).collect(),
            WordExtractor::Windows(..) => Vec::new(),
        };
        Ok(FrameFeatures { windows, binary })
    }

    /// Renders heading `k` of the panorama at `spot` with `stops` of exposure change.
    fn render(
        &mut self,
        changed: bool,
        spot: [f64; 2],
        k: usize,
        stops: f64,
    ) -> anyhow::Result<()> {
        let pose = Pose2 {
            x: spot[0],
            y: spot[1],
            theta: std::f64::consts::TAU * k as f64 / self.frames as f64,
        };
        let window = Interval {
            start: 0.0,
            end: self.exposure_s * 2f64.powf(stops),
        };
        let r = if changed {
            &mut self.changed
        } else {
            &mut self.normal
        };
        r.render(
            &pose,
            &Twist::default(),
            (0.0, 0.0),
            window,
            &[],
            &mut self.frame,
        )?;
        Ok(())
    }

    /// The panoramas at `spot` under `conditions` (rendered or derived), one per condition.
    fn panoramas(
        &mut self,
        (place, spot_index, changed): (Option<usize>, usize, bool),
        spot: [f64; 2],
        conditions: &[Condition],
    ) -> anyhow::Result<Vec<Panorama>> {
        let mut out: Vec<Panorama> = conditions
            .iter()
            .map(|&condition| Panorama {
                place,
                spot: spot_index,
                condition,
                frames: Vec::with_capacity(self.frames),
            })
            .collect();
        for k in 0..self.frames {
            for (i, &c) in conditions.iter().enumerate() {
                let features = match c {
                    Condition::ExposurePlus1Ev | Condition::ExposureMinus1Ev => {
                        let stops = if c == Condition::ExposurePlus1Ev {
                            1.0
                        } else {
                            -1.0
                        };
                        self.render(changed, spot, k, stops)?;
                        let rgb = std::mem::take(&mut self.frame.data);
                        let f = self.features(&rgb);
                        self.frame.data = rgb;
                        f?
                    }
                    _ if DERIVED.contains(&c) => continue,
                    _ => {
                        self.render(changed, spot, k, 0.0)?;
                        let rgb = std::mem::take(&mut self.frame.data);
                        let f = self.features(&rgb);
                        let derived = self.derived(&rgb, conditions);
                        self.frame.data = rgb;
                        for (j, d) in derived? {
                            out[j].frames.push(d);
                        }
                        f?
                    }
                };
                out[i].frames.push(features);
            }
        }
        Ok(out)
    }

    /// The derived conditions among `conditions` of one nominal frame, with their indices.
    fn derived(
        &mut self,
        rgb: &[u8],
        conditions: &[Condition],
    ) -> anyhow::Result<Vec<(usize, FrameFeatures)>> {
        let (w, h) = (self.frame.width, self.frame.height);
        let mut out = Vec::new();
        for (j, &c) in conditions.iter().enumerate() {
            let changed = match c {
                Condition::MotionBlur => motion_blur(rgb, w as usize, 9),
                Condition::Jpeg70 => jpeg(rgb, w, h, 70)?,
                Condition::Noise => noisy(rgb, 6.0, &mut self.rng),
                _ => continue,
            };
            out.push((j, self.features(&changed)?));
        }
        Ok(out)
    }
}

/// The frame averaged over `len` pixels along x (each output pixel the mean of the `len` pixels
/// ending at it, clamped at the left edge).
pub fn motion_blur(rgb: &[u8], width: usize, len: usize) -> Vec<u8> {
    let mut out = vec![0u8; rgb.len()];
    for (row_in, row_out) in rgb.chunks(width * 3).zip(out.chunks_mut(width * 3)) {
        for x in 0..width {
            for c in 0..3 {
                let sum: u32 = (0..len)
                    .map(|d| u32::from(row_in[x.saturating_sub(d) * 3 + c]))
                    .sum();
                row_out[x * 3 + c] = ((sum + len as u32 / 2) / len as u32) as u8;
            }
        }
    }
    out
}

/// The frame through a JPEG encoder at `quality` and back.
pub fn jpeg(rgb: &[u8], width: u32, height: u32, quality: u8) -> anyhow::Result<Vec<u8>> {
    let mut buf = Cursor::new(Vec::new());
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut buf, quality).encode(
        rgb,
        width,
        height,
        image::ExtendedColorType::Rgb8,
    )?;
    let img = image::load_from_memory_with_format(buf.get_ref(), image::ImageFormat::Jpeg)?;
    Ok(img.to_rgb8().into_raw())
}

/// The frame with Gaussian noise of `sigma` DN on every channel (Box–Muller), clamped to 0..=255.
pub fn noisy(rgb: &[u8], sigma: f64, rng: &mut ChaCha8Rng) -> Vec<u8> {
    rgb.iter()
        .map(|&v| {
            let (u, t): (f64, f64) = (rng.random_range(f64::EPSILON..1.0), rng.random());
            let n = sigma * (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * t).cos();
            (f64::from(v) + n).round().clamp(0.0, 255.0) as u8
        })
        .collect()
}

/// Every panorama of a design with `frames` frames each: training spots nominal and 1 m off path,
/// held-out spots under every condition but the off-path one, controls nominal.
pub fn render_design(d: &Design, frames: usize) -> anyhow::Result<Vec<Panorama>> {
    let s = &d.scenario;
    let camera = asterism_edge::sim::camera::camera_model(&s.camera)?;
    let (w, h) = (s.camera.width as usize, s.camera.height as usize);
    let mut studio = Studio {
        normal: Renderer::new(s, Box::new(camera.clone())),
        changed: Renderer::new(&d.rearranged, Box::new(camera)),
        frame: Frame::new(s.camera.width, s.camera.height),
        windows: WordExtractor::new(FeatureKind::Windows, w, h)?,
        binary: WordExtractor::new(FeatureKind::Binary, w, h)?,
        exposure_s: s.camera.exposure_s,
        frames,
        rng: ChaCha8Rng::seed_from_u64(70),
    };
    let held_out = &Condition::ALL[..6];
    let mut out = Vec::new();
    for (p, place) in d.places.iter().enumerate() {
        for (i, spot) in place.spots.iter().enumerate() {
            let changed = place.rearranged.contains(&i);
            if i == 0 {
                out.extend(studio.panoramas((Some(p), 0, false), *spot, &[Condition::Nominal])?);
                let off = [spot[0] + d.off_path_m[0], spot[1] + d.off_path_m[1]];
                out.extend(studio.panoramas((Some(p), 0, false), off, &[Condition::OffPath])?);
            } else {
                out.extend(studio.panoramas((Some(p), i, changed), *spot, held_out)?);
            }
        }
    }
    for (i, spot) in d.controls.iter().enumerate() {
        out.extend(studio.panoramas((None, i, false), *spot, &[Condition::Nominal])?);
    }
    Ok(out)
}
