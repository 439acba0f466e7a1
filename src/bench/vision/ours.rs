//! Asterism's side of `asterism bench vision`: its vision kernels on a [`FrameSet`], one
//! operation on one frame per call, so that the bench can alternate blocks of repetitions with
//! the OpenCV peer's ([`super::peer`]).

use cpu_time::ThreadTime;
use std::hint::black_box;

use asterism_edge::vision::gray::{GrayView, rgb_to_gray};
use asterism_edge::vision::odometry::corners::{Corner, CornerDetector, HarrisParams};
use asterism_edge::vision::odometry::flow::{LkParams, LkTracker, Pyramid, Track};
use asterism_edge::vision::odometry::{VisualOdometry, VoParams};
use asterism_edge::vision::words::{BinaryFeature, OrbExtractor, OrbParams};
use asterism_edge::vision::{LedBearing, Pipeline};

use super::Op;
use super::frames::FrameSet;

/// Asterism's kernels, their buffers and the per-frame inputs (grey frames, tracked points).
pub struct Ours<'a> {
    set: &'a FrameSet,
    pipeline: Pipeline,
    bearings: Vec<LedBearing>,
    detector: CornerDetector,
    harris: HarrisParams,
    tracker: LkTracker,
    pyr: [Pyramid; 2],
    greys: Vec<Vec<u8>>,
    /// Exactly `points` tracking points per frame (its corners, repeated as the peer pads).
    points: Vec<Vec<[f32; 2]>>,
    corners: Vec<Corner>,
    orb: OrbExtractor,
    features: Vec<BinaryFeature>,
    tracks: Vec<Track>,
    scratch: Vec<u8>,
    rgb_image: image::RgbImage,
    /// LED blobs found per frame.
    pub led_blobs: Vec<usize>,
}

/// Exactly `n` tracking points: the corners, repeated when there are fewer (as the peer pads).
fn points(corners: &[Corner], n: usize) -> Vec<[f32; 2]> {
    if corners.is_empty() {
        return Vec::new();
    }
    (0..n)
        .map(|i| corners[i % corners.len()])
        .map(|c| [c.x, c.y])
        .collect()
}

impl<'a> Ours<'a> {
    /// Prepares every kernel for `set` with `n_points` points, a `window`-px window and `levels`
    /// levels (untimed: grey frames, corners, LED blob counts).
    pub fn new(
        set: &'a FrameSet,
        n_points: usize,
        window: usize,
        levels: usize,
    ) -> anyhow::Result<Self> {
        let (w, h) = set.size;
        let harris = HarrisParams {
            max_corners: n_points,
            ..HarrisParams::default()
        };
        let lk = LkParams {
            window_px: window,
            levels,
            ..LkParams::default()
        };
        let greys: Vec<Vec<u8>> = set
            .rgb
            .iter()
            .map(|f| {
                let mut g = Vec::new();
                rgb_to_gray(f, &mut g);
                g
            })
            .collect();
        let mut detector = CornerDetector::new(w, h)?;
        let mut corners = Vec::new();
        let mut pts = Vec::new();
        for g in &greys {
            let view = GrayView {
                data: g,
                width: w,
                height: h,
            };
            detector.detect(&view, None, &harris, &mut corners)?;
            pts.push(points(&corners, n_points));
        }
        let mut pipeline = set.pipeline()?;
        let mut bearings = Vec::new();
        let mut led_blobs = Vec::new();
        for f in &set.rgb {
            pipeline.process(f, &mut bearings)?;
            led_blobs.push(bearings.len());
        }
        Ok(Self {
            set,
            pipeline,
            bearings,
            detector,
            harris,
            tracker: LkTracker::new(lk)?,
            pyr: [Pyramid::new(w, h, levels)?, Pyramid::new(w, h, levels)?],
            greys,
            points: pts,
            corners,
            orb: OrbExtractor::new(w, h, OrbParams::default())?,
            features: Vec::new(),
            tracks: Vec::new(),
            scratch: Vec::new(),
            rgb_image: image::RgbImage::new(w as u32, h as u32),
            led_blobs,
        })
    }

    fn view(&self, i: usize) -> GrayView<'_> {
        GrayView {
            data: &self.greys[i],
            width: self.set.size.0,
            height: self.set.size.1,
        }
    }

    /// `warmup` untimed and `repeat` timed runs of `op` on frame `i`; the timed runs' times, ms.
    pub fn time(
        &mut self,
        op: Op,
        i: usize,
        repeat: usize,
        warmup: usize,
    ) -> anyhow::Result<Vec<f64>> {
        if matches!(op, Op::VoStep | Op::EdgeFrame) {
            return self.time_vo(op == Op::EdgeFrame, i, repeat, warmup);
        }
        if op == Op::GreyImageCrate {
            self.rgb_image.copy_from_slice(&self.set.rgb[i]);
        }
        let mut out = Vec::with_capacity(repeat);
        for r in 0..warmup + repeat {
            let t0 = ThreadTime::now();
            self.run(op, i)?;
            let dt = t0.elapsed().as_secs_f64() * 1e3;
            if r >= warmup {
                out.push(dt);
            }
        }
        Ok(out)
    }

    /// One run of a stateless `op` on frame `i` (tracking ops: from frame `i` into `i + 1`).
    fn run(&mut self, op: Op, i: usize) -> anyhow::Result<()> {
        let (w, h) = self.set.size;
        let f = &self.set.rgb[i];
        match op {
            Op::LedDetection => self.pipeline.process(f, &mut self.bearings)?,
            Op::Grey => rgb_to_gray(black_box(f), &mut self.scratch),
            Op::GreyImageCrate => {
                black_box(image::imageops::grayscale(black_box(&self.rgb_image)));
            }
            Op::Corners => {
                let g = GrayView {
                    data: &self.greys[i],
                    width: w,
                    height: h,
                };
                self.detector
                    .detect(&g, None, &self.harris, &mut self.corners)?;
            }
            Op::Pyramid => {
                let g = GrayView {
                    data: &self.greys[i],
                    width: w,
                    height: h,
                };
                self.pyr[0].build(&g)?;
            }
            Op::BinaryFeatures => self.orb.extract_gray(&self.greys[i], &mut self.features)?,
            Op::Tracking | Op::TrackingPrebuilt | Op::TrackingPerFrame => self.track(op, i)?,
            Op::VoStep | Op::EdgeFrame => unreachable!("timed by time_vo"),
        }
        Ok(())
    }

    /// The tracking ops from frame `i` into `i + 1`: both pyramids and LK, the new pyramid and
    /// LK, or LK between the prebuilt pyramids.
    fn track(&mut self, op: Op, i: usize) -> anyhow::Result<()> {
        let (w, h) = self.set.size;
        let view = |k: usize| GrayView {
            data: &self.greys[k],
            width: w,
            height: h,
        };
        let [p0, p1] = &mut self.pyr;
        if op == Op::TrackingPrebuilt {
            if !(p0.is_built() && p1.is_built()) {
                anyhow::bail!("prebuilt pyramids missing");
            }
        } else {
            if op == Op::Tracking {
                p0.build(&view(i))?;
            }
            p1.build(&view(i + 1))?;
        }
        self.tracker
            .track(p0, p1, &self.points[i], None, &mut self.tracks)?;
        Ok(())
    }

    /// Builds the two pyramids of frames `i` and `i + 1` (untimed; before `TrackingPrebuilt` and
    /// `TrackingPerFrame`, which use the first).
    pub fn prepare_tracking(&mut self, i: usize) -> anyhow::Result<()> {
        let (w, h) = self.set.size;
        for (k, p) in self.pyr.iter_mut().enumerate() {
            p.build(&GrayView {
                data: &self.greys[i + k],
                width: w,
                height: h,
            })?;
        }
        Ok(())
    }

    /// The visual-odometry step into frame `i ≥ 1` from a state that has seen frame `i − 1`
    /// (each run restarts from a fresh state, untimed); with `edge`, the whole edge frame: grey
    /// conversion, LED pipeline, the step and the binary place-recognition features.
    fn time_vo(
        &mut self,
        edge: bool,
        i: usize,
        repeat: usize,
        warmup: usize,
    ) -> anyhow::Result<Vec<f64>> {
        anyhow::ensure!(i >= 1, "the visual-odometry step needs a previous frame");
        let (w, h) = self.set.size;
        let dt = 1.0 / 30.0;
        let mut out = Vec::with_capacity(repeat);
        for r in 0..warmup + repeat {
            let mut vo = VisualOdometry::new(
                self.set.model.clone(),
                self.set.mounting,
                VoParams::default(),
            )?;
            vo.step(&self.view(i - 1), (i - 1) as f64 * dt)?;
            let t0 = ThreadTime::now();
            if edge {
                rgb_to_gray(&self.set.rgb[i], &mut self.scratch);
                self.pipeline
                    .process(&self.set.rgb[i], &mut self.bearings)?;
                let g = GrayView {
                    data: &self.scratch,
                    width: w,
                    height: h,
                };
                vo.step(&g, i as f64 * dt)?;
                self.orb.extract_gray(&self.scratch, &mut self.features)?;
            } else {
                vo.step(&self.view(i), i as f64 * dt)?;
            }
            let ms = t0.elapsed().as_secs_f64() * 1e3;
            if r >= warmup {
                out.push(ms);
            }
        }
        Ok(out)
    }
}
