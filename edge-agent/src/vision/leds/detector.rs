//! LED blob detection: the SCL paper's "cluster detection" and "cluster filter" (§3.2) as one kernel.
//!
//! Pixels: origin at the top-left pixel's centre, x right, y down; centroids are in that convention.
//!
//! Per frame, with buffers allocated once in [`LedDetector::new`]:
//! 1. **Foreground**: pixels whose brightness (largest channel) is below `floor` are skipped a
//!    16-pixel chunk at a time. In colour mode a bright pixel is foreground only if it is clipped
//!    or its chromaticity is near some palette class (a 32×32×32 lookup table at 1.5× the class
//!    gates), so an LED in front of a lamp of another colour is not swallowed by the lamp.
//! 2. **Connected components** over the foreground with a run-based union-find labeller
//!    ([`Connectivity::Eight`] by default; colours are *not* separated while labelling, so an LED's
//!    clipped white core and its coloured rim stay one blob).
//! 3. **Size filter**: components outside `min_area_px..=max_area_px` are dropped (lamps, noise).
//! 4. **Centroid and colour**, only for the pixels of the surviving blobs: an intensity-weighted
//!    centroid with weight `brightness − floor + 1`; clipped pixels all carry the largest weight,
//!    so a clipped plateau contributes its geometric centre instead of biasing toward the unclipped
//!    side. Each unclipped pixel bright enough for a class votes with its exact class (or "none");
//!    the blob takes the majority class if its share of the votes is at least `min_purity`,
//!    otherwise (colour mode) the blob is dropped.

use nalgebra::Vector2;

pub use super::labeller::Connectivity;
use super::labeller::Labeller;
use super::palette::{Compiled, MAX_CLASSES, Palette};
use super::source::{Difference, Gray, Rgb, Source};
use crate::vision::VisionError;

/// Detector settings. `palette: None` selects monochrome mode (bright blobs without colour).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DetectorParams {
    /// Brightness (largest channel, 0–255) below which a pixel is background.
    pub floor: u8,
    /// Smallest blob kept, pixels.
    pub min_area_px: u32,
    /// Largest blob kept, pixels (a lamp is larger than an LED).
    pub max_area_px: u32,
    /// Pixel connectivity of a blob.
    pub connectivity: Connectivity,
    /// A channel value at or above this counts as clipped by the sensor.
    pub saturation_level: u8,
    /// Smallest share of a blob's colour votes its winning class needs (0–1).
    pub min_purity: f32,
    /// Most blobs a frame may yield before [`VisionError::TooManyBlobs`].
    pub max_blobs: usize,
    /// LED colours; `None` for monochrome mode.
    pub palette: Option<Palette>,
    /// Drop blobs that touch the image border: their centroid is biased
    /// and a lamp cut by the border can look like an LED.
    #[serde(default = "yes")]
    pub reject_border: bool,
    /// Refine each centroid over its bounding box grown by 3 pixels, with a
    /// plane fitted to that window's border ring subtracted, so the ceiling
    /// texture under a spot does not pull the centroid.
    #[serde(default = "yes")]
    pub subtract_background: bool,
}

fn yes() -> bool {
    true
}

impl Default for DetectorParams {
    /// Monochrome, floor 64, 3–2000 px, 8-connectivity, clipping at 250, purity 0.6, 1024 blobs,
    /// border blobs dropped, background-subtracted centroids.
    fn default() -> Self {
        Self {
            floor: 64,
            min_area_px: 3,
            max_area_px: 2000,
            connectivity: Connectivity::Eight,
            saturation_level: 250,
            min_purity: 0.6,
            max_blobs: 1024,
            palette: None,
            reject_border: true,
            subtract_background: true,
        }
    }
}

/// One detected LED candidate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Blob {
    /// Palette index of its colour; `None` in monochrome mode.
    pub colour: Option<u16>,
    /// Intensity-weighted centroid, pixels (origin at the top-left pixel's centre, x right, y down).
    pub centroid_px: Vector2<f64>,
    /// Pixel count.
    pub area_px: u32,
    /// Largest brightness in the blob (0–255).
    pub peak: u8,
    /// Pixels with a clipped channel.
    pub saturated_px: u32,
    /// Share of the colour votes that went to `colour` (1 in monochrome mode).
    pub purity: f32,
    /// Bounding box, inclusive: (min x, min y, max x, max y), pixels.
    pub bbox_px: [u16; 4],
}

/// Per-blob accumulators of the second pass.
#[derive(Debug, Clone, Copy)]
struct Acc {
    sw: u64,
    swx: u64,
    swy: u64,
    peak: u8,
    saturated: u32,
    area: u32,
    bbox: [u16; 4],
    /// Votes per class; index `MAX_CLASSES` counts "bright but no class".
    votes: [u32; MAX_CLASSES + 1],
}

impl Acc {
    const EMPTY: Acc = Acc {
        sw: 0,
        swx: 0,
        swy: 0,
        peak: 0,
        saturated: 0,
        area: 0,
        bbox: [u16::MAX, u16::MAX, 0, 0],
        votes: [0; MAX_CLASSES + 1],
    };
}

const NO_SLOT: u32 = u32::MAX;
/// Bits per channel of the colour-mode foreground lookup table.
const LUT_BITS: u32 = 5;
/// Gate widening of the lookup table, to absorb its quantisation.
const LUT_GATE_SCALE: f32 = 1.5;

/// The LED detection kernel. Create once per image size; `detect*` allocate nothing.
pub struct LedDetector {
    width: usize,
    height: usize,
    params: DetectorParams,
    palette: Option<Compiled>,
    /// Colour mode: whether a quantised colour is near any class.
    lut: Vec<bool>,
    labeller: Labeller,
    slot: Vec<u32>,
    acc: Vec<Acc>,
}

impl LedDetector {
    /// Allocates every buffer for `width × height` frames (each 1..=65535 pixels).
    pub fn new(width: u32, height: u32, params: DetectorParams) -> Result<Self, VisionError> {
        check_params(width, height, &params)?;
        let palette = match &params.palette {
            Some(p) => Some(Compiled::new(p).map_err(|e| VisionError::InvalidParam {
                field: "palette",
                reason: e.to_string(),
            })?),
            None => None,
        };
        let lut = palette.as_ref().map(build_lut).unwrap_or_default();
        let (w, h) = (width as usize, height as usize);
        let labeller = Labeller::new(w, h, params.connectivity);
        let capacity = w.div_ceil(2) * h;
        Ok(Self {
            width: w,
            height: h,
            palette,
            lut,
            labeller,
            slot: Vec::with_capacity(capacity),
            acc: Vec::with_capacity(params.max_blobs),
            params,
        })
    }

    /// The settings this detector was built with.
    pub fn params(&self) -> &DetectorParams {
        &self.params
    }

    /// Frame size (width, height) in pixels.
    pub fn size(&self) -> (u32, u32) {
        (self.width as u32, self.height as u32)
    }

    /// Detects LEDs in an interleaved 8-bit RGB frame (`width × height × 3` bytes, row-major).
    /// Clears `out` and fills it in raster order of each blob's first pixel.
    pub fn detect(&mut self, rgb: &[u8], out: &mut Vec<Blob>) -> Result<(), VisionError> {
        self.check_len("rgb", rgb.len(), 3)?;
        let src = Rgb {
            data: rgb,
            width: self.width,
        };
        self.run(&src, true, out)
    }

    /// Detects bright blobs in an 8-bit gray frame (`width × height` bytes), always monochrome.
    pub fn detect_gray(&mut self, gray: &[u8], out: &mut Vec<Blob>) -> Result<(), VisionError> {
        self.check_len("gray", gray.len(), 1)?;
        let src = Gray {
            data: gray,
            width: self.width,
        };
        self.run(&src, false, out)
    }

    /// Detects LEDs in `lit − dark` (two RGB frames, LEDs lit and dark, saturating at 0), which
    /// cancels ambient light that is the same in both.
    pub fn detect_difference(
        &mut self,
        lit: &[u8],
        dark: &[u8],
        out: &mut Vec<Blob>,
    ) -> Result<(), VisionError> {
        self.check_len("lit", lit.len(), 3)?;
        self.check_len("dark", dark.len(), 3)?;
        let src = Difference {
            lit,
            dark,
            width: self.width,
        };
        self.run(&src, true, out)
    }

    fn check_len(
        &self,
        name: &'static str,
        got: usize,
        channels: usize,
    ) -> Result<(), VisionError> {
        let expected = self.width * self.height * channels;
        if got == expected {
            return Ok(());
        }
        Err(VisionError::FrameSize {
            name,
            expected,
            got,
            width: self.width as u32,
            height: self.height as u32,
            channels: channels as u32,
        })
    }

    fn run<S: Source>(
        &mut self,
        src: &S,
        colour: bool,
        out: &mut Vec<Blob>,
    ) -> Result<(), VisionError> {
        out.clear();
        let colour = colour && self.palette.is_some();
        let floor = self.params.floor;
        if colour {
            let (lut, sat) = (&self.lut, self.params.saturation_level);
            self.labeller.label(src, floor, |x, y| {
                src.clipped(x, y, sat) || lut[lut_index(src.rgb(x, y))]
            });
        } else {
            self.labeller.label(src, floor, |_, _| true);
        }
        self.select_blobs()?;
        self.accumulate(src, colour);
        self.emit(colour, out);
        self.refine(src, out);
        Ok(())
    }

    /// Drops border blobs and refines centroids (see [`DetectorParams`]).
    fn refine<S: Source>(&self, src: &S, out: &mut Vec<Blob>) {
        let (w, h) = (self.width as u16, self.height as u16);
        if self.params.reject_border {
            out.retain(|b| {
                let [x0, y0, x1, y1] = b.bbox_px;
                x0 > 0 && y0 > 0 && x1 + 1 < w && y1 + 1 < h
            });
        }
        if self.params.subtract_background {
            let sat = self.params.saturation_level;
            for b in out.iter_mut() {
                if let Some(c) = background_centroid(src, b.bbox_px, (w, h), sat) {
                    b.centroid_px = c;
                }
            }
        }
    }

    /// Size filter: gives every root whose area is in range a slot in `acc`.
    fn select_blobs(&mut self) -> Result<(), VisionError> {
        let l = &self.labeller;
        let (lo, hi) = (self.params.min_area_px, self.params.max_area_px);
        self.slot.clear();
        self.acc.clear();
        for i in 0..l.runs.len() {
            let area = l.area[i];
            let is_root = l.parent[i] as usize == i;
            if is_root && (lo..=hi).contains(&area) {
                if self.acc.len() == self.params.max_blobs {
                    return Err(VisionError::TooManyBlobs {
                        limit: self.params.max_blobs,
                    });
                }
                self.slot.push(self.acc.len() as u32);
                self.acc.push(Acc { area, ..Acc::EMPTY });
            } else {
                self.slot.push(NO_SLOT);
            }
        }
        Ok(())
    }

    /// Second pass over the runs of the kept blobs: centroid sums, peak, clipping and colour votes.
    fn accumulate<S: Source>(&mut self, src: &S, colour: bool) {
        let (floor, sat) = (self.params.floor, self.params.saturation_level);
        let l = &self.labeller;
        for (i, run) in l.runs.iter().enumerate() {
            let s = self.slot[l.parent[i] as usize];
            if s == NO_SLOT {
                continue;
            }
            let a = &mut self.acc[s as usize];
            let y = usize::from(run.y);
            a.bbox = [
                a.bbox[0].min(run.x0),
                a.bbox[1].min(run.y),
                a.bbox[2].max(run.x1 - 1),
                a.bbox[3].max(run.y),
            ];
            for x in usize::from(run.x0)..usize::from(run.x1) {
                let rgb = src.rgb(x, y);
                let b = rgb[0].max(rgb[1]).max(rgb[2]);
                let clipped = src.clipped(x, y, sat);
                let w = u64::from(if clipped { 255 } else { b }.saturating_sub(floor)) + 1;
                a.sw += w;
                a.swx += w * x as u64;
                a.swy += w * y as u64;
                a.peak = a.peak.max(b);
                a.saturated += u32::from(clipped);
                if let Some(p) = self.palette.as_ref().filter(|_| colour && !clipped) {
                    match p.classify(rgb, 1.0) {
                        Some(c) => a.votes[usize::from(c)] += 1,
                        None if b >= p.min_brightness() => a.votes[MAX_CLASSES] += 1,
                        None => {}
                    }
                }
            }
        }
    }

    /// Turns the accumulators into blobs; in colour mode drops blobs without a clear colour.
    fn emit(&self, colour: bool, out: &mut Vec<Blob>) {
        for a in &self.acc {
            let centroid = Vector2::new(a.swx as f64 / a.sw as f64, a.swy as f64 / a.sw as f64);
            let (class, purity) = if colour {
                let total: u32 = a.votes.iter().sum();
                let (best, n) = a.votes[..MAX_CLASSES]
                    .iter()
                    .enumerate()
                    .max_by_key(|&(i, n)| (*n, std::cmp::Reverse(i)))
                    .map(|(i, n)| (i, *n))
                    .unwrap_or((0, 0));
                let purity = if total == 0 {
                    0.0
                } else {
                    n as f32 / total as f32
                };
                if n == 0 || purity < self.params.min_purity {
                    continue;
                }
                (Some(best as u16), purity)
            } else {
                (None, 1.0)
            };
            out.push(Blob {
                colour: class,
                centroid_px: centroid,
                area_px: a.area,
                peak: a.peak,
                saturated_px: a.saturated,
                purity,
                bbox_px: a.bbox,
            });
        }
    }
}

/// How far the refinement window reaches beyond a blob's bounding box,
/// pixels: far enough that the ring holds background, not the spot's tails.
const MARGIN_PX: usize = 3;

/// Brightness-weighted centroid over `bbox` grown by [`MARGIN_PX`], with the
/// background — a plane fitted by least squares to the window's border ring,
/// so a texture gradient under the spot cancels — subtracted from every
/// pixel (negative weights clamp to 0; clipped pixels weigh as 255). `None`
/// when the window leaves the image or nothing stands above the background.
fn background_centroid<S: Source>(
    src: &S,
    bbox: [u16; 4],
    size: (u16, u16),
    sat: u8,
) -> Option<Vector2<f64>> {
    let [x0, y0, x1, y1] = bbox.map(usize::from);
    let (x0, y0) = (x0.checked_sub(MARGIN_PX)?, y0.checked_sub(MARGIN_PX)?);
    let (x1, y1) = (x1 + MARGIN_PX, y1 + MARGIN_PX);
    if x1 >= usize::from(size.0) || y1 >= usize::from(size.1) {
        return None;
    }
    let level = |x: usize, y: usize| -> f64 {
        if src.clipped(x, y, sat) {
            255.0
        } else {
            let [r, g, b] = src.rgb(x, y);
            f64::from(r.max(g).max(b))
        }
    };
    // Normal equations of v ≈ a + b·x + c·y over the ring.
    let mut ata = nalgebra::Matrix3::<f64>::zeros();
    let mut atv = nalgebra::Vector3::<f64>::zeros();
    let mut add = |x: usize, y: usize| {
        let row = nalgebra::Vector3::new(1.0, x as f64, y as f64);
        ata += row * row.transpose();
        atv += row * level(x, y);
    };
    for x in x0..=x1 {
        add(x, y0);
        add(x, y1);
    }
    for y in y0 + 1..y1 {
        add(x0, y);
        add(x1, y);
    }
    let plane = ata.try_inverse()? * atv;
    let (mut sw, mut sx, mut sy) = (0.0, 0.0, 0.0);
    for y in y0..=y1 {
        for x in x0..=x1 {
            let bg = plane.x + plane.y * x as f64 + plane.z * y as f64;
            let wgt = (level(x, y) - bg).max(0.0);
            sw += wgt;
            sx += wgt * x as f64;
            sy += wgt * y as f64;
        }
    }
    (sw > 0.0).then(|| Vector2::new(sx / sw, sy / sw))
}

fn lut_index(rgb: [u8; 3]) -> usize {
    let q = |v: u8| usize::from(v >> (8 - LUT_BITS));
    (q(rgb[0]) << (2 * LUT_BITS)) | (q(rgb[1]) << LUT_BITS) | q(rgb[2])
}

/// Foreground table: for every quantised colour (at its bin centre), whether it is near a class.
fn build_lut(p: &Compiled) -> Vec<bool> {
    let n = 1usize << LUT_BITS;
    let step = 1u32 << (8 - LUT_BITS);
    let centre = |q: usize| (q as u32 * step + step / 2) as u8;
    let mut lut = vec![false; n * n * n];
    for r in 0..n {
        for g in 0..n {
            for b in 0..n {
                let rgb = [centre(r), centre(g), centre(b)];
                lut[lut_index(rgb)] = p.classify(rgb, LUT_GATE_SCALE).is_some();
            }
        }
    }
    lut
}

fn check_params(width: u32, height: u32, p: &DetectorParams) -> Result<(), VisionError> {
    let bad = |field, reason: &str| {
        Err(VisionError::InvalidParam {
            field,
            reason: reason.into(),
        })
    };
    if !(1..=65535).contains(&width) {
        return bad("width", "must be in 1..=65535");
    }
    if !(1..=65535).contains(&height) {
        return bad("height", "must be in 1..=65535");
    }
    if p.floor == 0 {
        return bad("floor", "must be at least 1");
    }
    if p.min_area_px == 0 || p.min_area_px > p.max_area_px {
        return bad("min_area_px", "must be in 1..=max_area_px");
    }
    if !(0.0..=1.0).contains(&p.min_purity) {
        return bad("min_purity", "must be in 0..=1");
    }
    if p.max_blobs == 0 {
        return bad("max_blobs", "must be at least 1");
    }
    Ok(())
}

#[cfg(test)]
mod tests;
