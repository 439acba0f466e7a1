//! Sparse optical flow: pyramidal Lucas–Kanade point tracking (Bouguet's algorithm), following
//! OpenCV's `calcOpticalFlowPyrLK` (flags = 0) closely enough to reproduce its tracks to a few
//! hundredths of a pixel.
//!
//! Build one [`Pyramid`] per frame, then track points from the previous frame's pyramid into the
//! next one with [`LkTracker::track`], or with [`LkTracker::track_checked`], which also tracks
//! back and rejects tracks that do not return to where they started.
//!
//! Pixel convention: origin at the centre of the top-left pixel, x right, y down (OpenCV's).
//!
//! Arithmetic as OpenCV's (`LKTrackerInvoker`): 14-bit fixed-point bilinear weights, the template
//! sampled once per level as 32 × DN and its Scharr gradients in whole Scharr units (`i16`), the
//! per-iteration mismatch summed in exact integers ([`kernels`]: AVX2 when the CPU has it, the
//! same integers otherwise). The pyramid and Scharr derivatives are bit-exact, so tracks differ
//! from OpenCV's only where its sums are rounded to `f32` (see `flow/tests/opencv.rs` for the
//! measured agreement).

mod error;
mod kernels;
mod pyramid;
mod window;

pub use error::FlowError;
use kernels::{Kernels, Scalar};
pub use pyramid::{Level, Pyramid};
use window::Patch;

pub use crate::vision::gray::GrayView;

/// Tracker settings. The defaults equal OpenCV's `calcOpticalFlowPyrLK` defaults with
/// `winSize = 21×21`, `maxLevel = 3`, `criteria = (COUNT | EPS, 30, 0.01)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LkParams {
    /// Side of the square integration window, pixels (OpenCV `winSize`); at least 3.
    pub window_px: usize,
    /// Pyramid levels used, including the full-resolution one (OpenCV `maxLevel + 1`). Coarse
    /// levels not larger than the window in both directions are skipped, as OpenCV does.
    pub levels: usize,
    /// Iterations per level at most (OpenCV `criteria.maxCount`); 1..=100.
    pub max_iterations: usize,
    /// An iteration stops when its update is at most this long, pixels (OpenCV `criteria.epsilon`).
    pub epsilon_px: f32,
    /// Minimum of the smaller eigenvalue of the gradient matrix divided by the window area, with
    /// gradients on OpenCV's Scharr scale and the matrix scaled by 2⁻²⁰ (OpenCV `minEigThreshold`).
    pub min_eigen: f32,
    /// [`LkTracker::track_checked`] rejects tracks that come back farther than this, pixels.
    pub fb_threshold_px: f32,
    /// If set, tracks whose [`Track::error`] exceeds it (DN) are rejected.
    pub max_error: Option<f32>,
    /// Reject tracks whose finest level ran out of iterations (OpenCV keeps them).
    pub reject_unconverged: bool,
}

impl Default for LkParams {
    fn default() -> Self {
        Self {
            window_px: 21,
            levels: 4,
            max_iterations: 30,
            epsilon_px: 0.01,
            min_eigen: 1e-4,
            fb_threshold_px: 1.0,
            max_error: None,
            reject_unconverged: false,
        }
    }
}

impl LkParams {
    /// Checks every field against its rule.
    pub fn validate(&self) -> Result<(), FlowError> {
        let bad = |field, rule| Err(FlowError::InvalidParam { field, rule });
        if !(3..=255).contains(&self.window_px) {
            return bad("window_px", "must be in 3..=255 pixels");
        }
        if !(1..=16).contains(&self.levels) {
            return bad("levels", "must be in 1..=16");
        }
        if !(1..=100).contains(&self.max_iterations) {
            return bad("max_iterations", "must be in 1..=100");
        }
        if !(self.epsilon_px.is_finite() && self.epsilon_px >= 0.0) {
            return bad("epsilon_px", "must be finite and non-negative");
        }
        if !(self.min_eigen.is_finite() && self.min_eigen >= 0.0) {
            return bad("min_eigen", "must be finite and non-negative");
        }
        if !(self.fb_threshold_px.is_finite() && self.fb_threshold_px > 0.0) {
            return bad("fb_threshold_px", "must be finite and positive");
        }
        if self.max_error.is_some_and(|e| !(e.is_finite() && e > 0.0)) {
            return bad("max_error", "must be finite and positive when set");
        }
        Ok(())
    }
}

/// Outcome of tracking one point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrackStatus {
    /// Tracked (OpenCV status 1).
    Tracked,
    /// The point, or its window during the search, left the image.
    LostOutside,
    /// The window's gradient matrix is too weak or singular (below [`LkParams::min_eigen`]).
    LostSmallEigen,
    /// The finest level ran out of iterations (only with [`LkParams::reject_unconverged`]).
    LostNoConvergence,
    /// [`Track::error`] exceeded [`LkParams::max_error`].
    LostLargeError,
    /// Tracking back from the result missed the start by more than [`LkParams::fb_threshold_px`].
    LostForwardBackward,
}

/// One tracked point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Track {
    /// Position in the next frame, pixels (the last estimate even when lost).
    pub point: [f32; 2],
    /// Whether the track is usable.
    pub status: TrackStatus,
    /// Mean absolute intensity difference over the window, DN (OpenCV's `err` with flags = 0);
    /// 0 when the point was lost before it could be measured.
    pub error: f32,
    /// Distance between the start and the back-tracked point, pixels ([`LkTracker::track_checked`]
    /// only, when the backward track succeeded).
    pub fb_distance_px: Option<f32>,
}

/// OpenCV's `FLT_SCALE`: sums of Scharr products are scaled by 2⁻²⁰.
const FLT_SCALE: f32 = 1.0 / (1 << 20) as f32;

/// How the iteration at one level ended.
#[derive(Debug, Clone, Copy, PartialEq)]
enum LevelEnd {
    Converged,
    MaxIterations,
    Outside,
    SmallEigen,
}

/// Pyramidal Lucas–Kanade tracker with reusable scratch buffers.
#[derive(Debug, Clone)]
pub struct LkTracker {
    params: LkParams,
    win: usize,
    patch: Patch,
    /// Backward pass of `track_checked`: start points, their indices, results.
    back_pts: Vec<[f32; 2]>,
    back_idx: Vec<usize>,
    back: Vec<Track>,
}

impl LkTracker {
    /// A tracker with validated `params`.
    pub fn new(params: LkParams) -> Result<Self, FlowError> {
        params.validate()?;
        let win = params.window_px;
        Ok(Self {
            params,
            win,
            patch: Patch::new(win),
            back_pts: Vec::new(),
            back_idx: Vec::new(),
            back: Vec::new(),
        })
    }

    /// The parameters.
    pub fn params(&self) -> &LkParams {
        &self.params
    }

    /// Tracks `points` (pixels in `prev`) into `next`; `guesses` (pixels in `next`, one per point)
    /// seed the search instead of the points themselves (OpenCV `OPTFLOW_USE_INITIAL_FLOW`).
    /// `out` is cleared and receives one [`Track`] per point, in order.
    pub fn track(
        &mut self,
        prev: &Pyramid,
        next: &Pyramid,
        points: &[[f32; 2]],
        guesses: Option<&[[f32; 2]]>,
        out: &mut Vec<Track>,
    ) -> Result<(), FlowError> {
        let levels = self.check_inputs(prev, next, points, guesses)?;
        out.clear();
        out.reserve(points.len());
        let job = TrackJob {
            tracker: self,
            pyramids: (prev, next),
            levels,
            points,
            guesses,
            out,
        };
        #[cfg(target_arch = "x86_64")]
        if let Some(simd) = pulp::x86::V3::try_new() {
            let kernels = kernels::avx2::Avx2(simd);
            simd.vectorize(TrackOp { kernels, job });
            return Ok(());
        }
        pulp::Arch::new().dispatch(TrackOp {
            kernels: Scalar,
            job,
        });
        Ok(())
    }

    /// Like [`LkTracker::track`], then tracks every tracked point back from `next` into `prev`
    /// and marks it [`TrackStatus::LostForwardBackward`] if the backward track fails or ends more
    /// than [`LkParams::fb_threshold_px`] from the original point.
    pub fn track_checked(
        &mut self,
        prev: &Pyramid,
        next: &Pyramid,
        points: &[[f32; 2]],
        guesses: Option<&[[f32; 2]]>,
        out: &mut Vec<Track>,
    ) -> Result<(), FlowError> {
        self.track(prev, next, points, guesses, out)?;
        let (mut pts, mut idx, mut back) = (
            std::mem::take(&mut self.back_pts),
            std::mem::take(&mut self.back_idx),
            std::mem::take(&mut self.back),
        );
        pts.clear();
        idx.clear();
        for (k, t) in out.iter().enumerate() {
            if t.status == TrackStatus::Tracked {
                pts.push(t.point);
                idx.push(k);
            }
        }
        let result = self.track(next, prev, &pts, None, &mut back);
        if result.is_ok() {
            for (&k, b) in idx.iter().zip(&back) {
                let (t, p) = (&mut out[k], points[k]);
                if b.status == TrackStatus::Tracked {
                    let d = (b.point[0] - p[0]).hypot(b.point[1] - p[1]);
                    t.fb_distance_px = Some(d);
                    if d <= self.params.fb_threshold_px {
                        continue;
                    }
                }
                t.status = TrackStatus::LostForwardBackward;
            }
        }
        (self.back_pts, self.back_idx, self.back) = (pts, idx, back);
        result
    }

    /// Checks the inputs; returns the number of levels to use.
    fn check_inputs(
        &self,
        prev: &Pyramid,
        next: &Pyramid,
        points: &[[f32; 2]],
        guesses: Option<&[[f32; 2]]>,
    ) -> Result<usize, FlowError> {
        for (field, p) in [("prev", prev), ("next", next)] {
            if !p.is_built() {
                return Err(FlowError::Pyramid {
                    field,
                    rule: "must be built before tracking",
                });
            }
        }
        let size = |p: &Pyramid| (p.width(), p.height());
        if size(prev) != size(next) {
            let (expected, actual) = (size(prev), size(next));
            return Err(FlowError::ImageSize {
                field: "next",
                expected,
                actual,
            });
        }
        if prev.levels().len() != next.levels().len() {
            let rule = "must have as many levels as prev";
            return Err(FlowError::Pyramid {
                field: "next",
                rule,
            });
        }
        if let Some(g) = guesses.filter(|g| g.len() != points.len()) {
            let (expected, actual) = (points.len(), g.len());
            return Err(FlowError::BufferSize {
                field: "guesses",
                expected,
                actual,
            });
        }
        let mut levels = self.params.levels.min(prev.levels().len());
        let fits = |l: &Level| l.width() > self.win && l.height() > self.win;
        while levels > 1 && !fits(&prev.levels()[levels - 1]) {
            levels -= 1;
        }
        Ok(levels)
    }

    /// Tracks one point through the pyramid, coarse to fine.
    #[inline(always)]
    fn track_point<K: Kernels>(
        &mut self,
        k: K,
        prev: &Pyramid,
        next: &Pyramid,
        levels: usize,
        p: [f32; 2],
        guess: [f32; 2],
    ) -> Track {
        let lost = |status| Track {
            point: guess,
            status,
            error: 0.0,
            fb_distance_px: None,
        };
        let l0 = &prev.levels()[0];
        if !inside(p, l0) {
            return lost(TrackStatus::LostOutside);
        }
        let top = levels - 1;
        let s = 1.0 / (1u32 << top) as f32;
        let mut q = [guess[0] * s, guess[1] * s];
        let mut end = LevelEnd::Converged;
        for level in (0..levels).rev() {
            let s = 1.0 / (1u32 << level) as f32;
            if level != top {
                q = [q[0] * 2.0, q[1] * 2.0];
            }
            let (pl, nl) = (&prev.levels()[level], &next.levels()[level]);
            end = self.refine_level(k, pl, nl, [p[0] * s, p[1] * s], &mut q);
        }
        let status = match end {
            LevelEnd::Outside => TrackStatus::LostOutside,
            LevelEnd::SmallEigen => TrackStatus::LostSmallEigen,
            _ if !inside(q, l0) => TrackStatus::LostOutside,
            LevelEnd::MaxIterations if self.params.reject_unconverged => {
                TrackStatus::LostNoConvergence
            }
            _ => TrackStatus::Tracked,
        };
        if status != TrackStatus::Tracked {
            return Track {
                point: q,
                ..lost(status)
            };
        }
        let error = self.patch.residual(k, &next.levels()[0], q);
        let status = match self.params.max_error {
            Some(max) if error > max => TrackStatus::LostLargeError,
            _ => TrackStatus::Tracked,
        };
        Track {
            point: q,
            status,
            error,
            fb_distance_px: None,
        }
    }

    /// Gauss–Newton iterations at one level: `prev_pt` in `prev`, `q` the estimate in `next`
    /// (updated in place, also when the level fails, as OpenCV does).
    #[inline(always)]
    fn refine_level<K: Kernels>(
        &mut self,
        k: K,
        prev: &Level,
        next: &Level,
        prev_pt: [f32; 2],
        q: &mut [f32; 2],
    ) -> LevelEnd {
        let half = (self.win - 1) as f32 * 0.5;
        let Some(origin) = self
            .patch
            .window_origin(prev, [prev_pt[0] - half, prev_pt[1] - half])
        else {
            return LevelEnd::Outside;
        };
        let [a11, a12, a22] = self
            .patch
            .extract_template(k, prev, origin)
            .map(|a| a * FLT_SCALE);
        let det = a11 * a22 - a12 * a12;
        let area = (self.win * self.win) as f32;
        let min_eig =
            (a22 + a11 - ((a11 - a22) * (a11 - a22) + 4.0 * a12 * a12).sqrt()) / (2.0 * area);
        if min_eig < self.params.min_eigen || det < f32::EPSILON {
            return LevelEnd::SmallEigen;
        }
        let inv_det = 1.0 / det;
        let eps2 = self.params.epsilon_px * self.params.epsilon_px;
        let mut pos = [q[0] - half, q[1] - half];
        let mut prev_delta = [0.0f32; 2];
        for j in 0..self.params.max_iterations {
            let Some(o) = self.patch.window_origin(next, pos) else {
                return LevelEnd::Outside;
            };
            let [b1, b2] = self.patch.mismatch(k, next, o).map(|b| b * FLT_SCALE);
            let delta = [
                (a12 * b2 - a22 * b1) * inv_det,
                (a12 * b1 - a11 * b2) * inv_det,
            ];
            pos = [pos[0] + delta[0], pos[1] + delta[1]];
            *q = [pos[0] + half, pos[1] + half];
            if delta[0] * delta[0] + delta[1] * delta[1] <= eps2 {
                return LevelEnd::Converged;
            }
            let osc = |k: usize| (delta[k] + prev_delta[k]).abs() < 0.01;
            if j > 0 && osc(0) && osc(1) {
                // Oscillating between two positions: take the midpoint (as OpenCV does).
                *q = [q[0] - delta[0] * 0.5, q[1] - delta[1] * 0.5];
                return LevelEnd::Converged;
            }
            prev_delta = delta;
        }
        LevelEnd::MaxIterations
    }
}

/// The point loop of [`LkTracker::track`] with the window loops `K`, run inside [`pulp`]'s
/// dispatch so that they (inlined into it) are compiled for the CPU's vector extension.
struct TrackOp<'a, K> {
    kernels: K,
    job: TrackJob<'a>,
}

/// The inputs and output of one [`LkTracker::track`] call.
struct TrackJob<'a> {
    tracker: &'a mut LkTracker,
    pyramids: (&'a Pyramid, &'a Pyramid),
    levels: usize,
    points: &'a [[f32; 2]],
    guesses: Option<&'a [[f32; 2]]>,
    out: &'a mut Vec<Track>,
}

impl<K: Kernels> pulp::NullaryFnOnce for TrackOp<'_, K> {
    type Output = ();

    #[inline(always)]
    fn call(self) {
        let TrackOp { kernels, job } = self;
        let (prev, next) = job.pyramids;
        for (i, &p) in job.points.iter().enumerate() {
            let guess = job.guesses.map_or(p, |g| g[i]);
            let t = job
                .tracker
                .track_point(kernels, prev, next, job.levels, p, guess);
            job.out.push(t);
        }
    }
}

/// Whether `p` lies within the pixel centres of `level` (`0 ≤ x ≤ w − 1`, `0 ≤ y ≤ h − 1`);
/// false for non-finite coordinates.
#[inline(always)]
fn inside(p: [f32; 2], level: &Level) -> bool {
    let ok = |v: f32, n: usize| v >= 0.0 && v <= (n - 1) as f32;
    ok(p[0], level.width()) && ok(p[1], level.height())
}

#[cfg(test)]
mod tests;
