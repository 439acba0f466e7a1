//! Times Asterism's own vision kernels on a [`FrameSet`], single-threaded: every operation runs
//! `repeat` times per frame after warm-up, and each frame contributes its median.

use std::hint::black_box;
use std::time::Instant;

use asterism_edge::vision::LedBearing;
use asterism_edge::vision::gray::{GrayView, rgb_to_gray};
use asterism_edge::vision::odometry::corners::{Corner, CornerDetector, HarrisParams};
use asterism_edge::vision::odometry::flow::{LkParams, LkTracker, Pyramid, Track};
use asterism_edge::vision::odometry::{VisualOdometry, VoParams};
use asterism_edge::vision::words::{OrbExtractor, OrbParams};

use super::frames::FrameSet;

/// Untimed calls before timing.
const WARM_UP: usize = 3;

/// Per-frame medians (ms) of each operation, in frame order.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct OurTimes {
    /// Frame (RGB) to LED bearings: detection, undistortion, mounting.
    pub led_detection: Vec<f64>,
    /// RGB to grey.
    pub grey: Vec<f64>,
    /// Harris corners (goodFeaturesToTrack's settings, 300 corners).
    pub corners: Vec<f64>,
    /// One frame's pyramid with its Scharr derivatives.
    pub pyramid: Vec<f64>,
    /// Lucas–Kanade of 300 points between two prebuilt pyramids.
    pub tracking_prebuilt: Vec<f64>,
    /// Both pyramids plus tracking: what one `calcOpticalFlowPyrLK` call on plain images does.
    pub tracking: Vec<f64>,
    /// The new frame's pyramid plus tracking from the previous frame's: the tracking cost per frame
    /// of a visual odometry that keeps each pyramid for the next frame.
    pub tracking_per_frame: Vec<f64>,
    /// The whole visual-odometry step (grey frame to pose).
    pub vo_step: Vec<f64>,
    /// The binary place-recognition features of a grey frame (`OrbExtractor::extract_gray`).
    pub binary_features: Vec<f64>,
    /// LED blobs found per frame.
    pub led_blobs: Vec<usize>,
    /// Corners found per frame.
    pub corners_found: Vec<usize>,
}

/// Median of `repeat` timed runs of `f` (ms) after [`WARM_UP`] untimed ones.
fn time<F: FnMut()>(repeat: usize, mut f: F) -> f64 {
    for _ in 0..WARM_UP {
        f();
    }
    let mut t: Vec<f64> = (0..repeat)
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[t.len() / 2]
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

/// Times every operation on `set` with `points` points, a `window`-px window and `levels` levels.
pub fn run(
    set: &FrameSet,
    repeat: usize,
    n_points: usize,
    window: usize,
    levels: usize,
) -> anyhow::Result<OurTimes> {
    let (w, h) = set.size;
    let mut out = OurTimes::default();
    let mut pipeline = set.pipeline()?;
    let mut bearings: Vec<LedBearing> = Vec::new();
    let mut detector = CornerDetector::new(w, h)?;
    let harris = HarrisParams {
        max_corners: n_points,
        ..HarrisParams::default()
    };
    let lk = LkParams {
        window_px: window,
        levels,
        ..LkParams::default()
    };
    let mut tracker = LkTracker::new(lk)?;
    let mut pyr = [Pyramid::new(w, h, levels)?, Pyramid::new(w, h, levels)?];
    let greys: Vec<Vec<u8>> = set
        .rgb
        .iter()
        .map(|f| {
            let mut g = Vec::new();
            rgb_to_gray(f, &mut g);
            g
        })
        .collect();
    let mut corners = Vec::new();
    let mut orb = OrbExtractor::new(w, h, OrbParams::default())?;
    let mut features = Vec::new();
    let mut tracks: Vec<Track> = Vec::new();
    let mut scratch = Vec::new();
    for (i, f) in set.rgb.iter().enumerate() {
        out.led_detection.push(time(repeat, || {
            pipeline
                .process(f, &mut bearings)
                .expect("frame size checked");
        }));
        out.led_blobs.push(bearings.len());
        out.grey
            .push(time(repeat, || rgb_to_gray(black_box(f), &mut scratch)));
        let g = GrayView {
            data: &greys[i],
            width: w,
            height: h,
        };
        out.corners.push(time(repeat, || {
            detector
                .detect(&g, None, &harris, &mut corners)
                .expect("sizes checked");
        }));
        out.corners_found.push(corners.len());
        out.pyramid
            .push(time(repeat, || pyr[0].build(&g).expect("sizes checked")));
        out.binary_features.push(time(repeat, || {
            orb.extract_gray(&greys[i], &mut features)
                .expect("sizes checked");
        }));
        let Some(next) = greys.get(i + 1) else {
            continue;
        };
        let pts = points(&corners, n_points);
        let gn = GrayView {
            data: next,
            width: w,
            height: h,
        };
        pyr[1].build(&gn)?;
        let [p0, p1] = &mut pyr;
        out.tracking_prebuilt.push(time(repeat, || {
            tracker
                .track(p0, p1, &pts, None, &mut tracks)
                .expect("sizes checked");
        }));
        out.tracking_per_frame.push(time(repeat, || {
            p1.build(&gn).expect("sizes checked");
            tracker
                .track(p0, p1, &pts, None, &mut tracks)
                .expect("sizes checked");
        }));
        out.tracking.push(time(repeat, || {
            p0.build(&g).expect("sizes checked");
            p1.build(&gn).expect("sizes checked");
            tracker
                .track(p0, p1, &pts, None, &mut tracks)
                .expect("sizes checked");
        }));
    }
    out.vo_step = vo_steps(set, &greys, repeat)?;
    Ok(out)
}

/// The visual-odometry step into each frame after the first, from a state that has seen the
/// previous frames (each repeat restarts from a copy of the state before the step).
fn vo_steps(set: &FrameSet, greys: &[Vec<u8>], repeat: usize) -> anyhow::Result<Vec<f64>> {
    let (w, h) = set.size;
    let params = VoParams::default();
    let mut out = Vec::new();
    let dt = 1.0 / 30.0;
    for i in 1..greys.len() {
        let mut times = Vec::with_capacity(repeat);
        for r in 0..repeat + WARM_UP {
            let mut vo = VisualOdometry::new(set.model.clone(), set.mounting, params)?;
            vo.step(
                &GrayView {
                    data: &greys[i - 1],
                    width: w,
                    height: h,
                },
                (i - 1) as f64 * dt,
            )?;
            let t0 = Instant::now();
            vo.step(
                &GrayView {
                    data: &greys[i],
                    width: w,
                    height: h,
                },
                i as f64 * dt,
            )?;
            if r >= WARM_UP {
                times.push(t0.elapsed().as_secs_f64() * 1e3);
            }
        }
        times.sort_by(f64::total_cmp);
        out.push(times[times.len() / 2]);
    }
    Ok(out)
}
