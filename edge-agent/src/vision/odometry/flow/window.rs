//! The integration window of one point: OpenCV's fixed-point template (intensity as 32 × DN,
//! Scharr gradients, `i16`, sampled once per level) and the per-iteration mismatch against the
//! next image, through the loops of [`super::kernels`].

use super::kernels::{Kernels, LANES, Src, W_BITS, Weights};
use super::pyramid::{Level, reflect101};

/// The template window of one point at one level, padded to whole [`LANES`]-wide blocks with
/// zero-gradient columns, plus border copies of source regions that reach outside a level.
/// Allocated once per tracker.
#[derive(Debug, Clone)]
pub(super) struct Patch {
    /// Window side, pixels.
    win: usize,
    /// Padded row length of the template (a multiple of [`LANES`]).
    stride: usize,
    /// Intensities (32 × DN), `win` rows of `stride` values.
    i: Vec<i16>,
    /// Scharr x gradient (32 × DN/px); zero in the padding columns.
    gx: Vec<i16>,
    /// Scharr y gradient (32 × DN/px); zero in the padding columns.
    gy: Vec<i16>,
    /// Border copies (`win + 1` rows of `stride + 1` samples) of the image and its derivatives,
    /// for windows that reach outside a level.
    reg: Vec<u8>,
    reg_dx: Vec<i16>,
    reg_dy: Vec<i16>,
}

/// Integer top-left corner of a sampling window and its bilinear weights `[w00, w01, w10, w11]`
/// in units of 2⁻¹⁴ (OpenCV's `iw00 … iw11`).
#[derive(Debug, Clone, Copy)]
pub(super) struct Origin {
    x: isize,
    y: isize,
    w: Weights,
}

impl Patch {
    /// Buffers for a `win × win` window.
    pub(super) fn new(win: usize) -> Self {
        let stride = win.div_ceil(LANES) * LANES;
        let (n, region) = (win * stride, (win + 1) * (stride + 1));
        Self {
            win,
            stride,
            i: vec![0; n],
            gx: vec![0; n],
            gy: vec![0; n],
            reg: vec![0; region],
            reg_dx: vec![0; region],
            reg_dy: vec![0; region],
        }
    }

    /// Integer corner and fixed-point bilinear weights of a window whose top-left sample is at
    /// `pos` (pixels), or `None` if the window is outside OpenCV's search bounds (the corner
    /// farther than one window beyond the top or left edge, or past the bottom or right edge).
    #[inline(always)]
    pub(super) fn window_origin(&self, level: &Level, pos: [f32; 2]) -> Option<Origin> {
        let (fx, fy) = (pos[0].floor(), pos[1].floor());
        let win = self.win as f32;
        let ok = |f: f32, n: usize| f >= -win && f < n as f32;
        if !(ok(fx, level.width()) && ok(fy, level.height())) {
            return None;
        }
        let (a, b) = (pos[0] - fx, pos[1] - fy);
        let one = (1u32 << W_BITS) as f32;
        let q = |v: f32| (v * one).round_ties_even() as i32;
        let (w00, w01, w10) = (q((1.0 - a) * (1.0 - b)), q(a * (1.0 - b)), q((1.0 - a) * b));
        let w = [w00, w01, w10, (1 << W_BITS) - w00 - w01 - w10];
        let (x, y) = (fx as isize, fy as isize);
        Some(Origin { x, y, w })
    }

    /// Samples the template and its gradients at `o` in `prev`; returns the gradient matrix
    /// `[Σgx², Σgx·gy, Σgy²]` in Scharr units² (unscaled).
    #[inline(always)]
    pub(super) fn extract_template<K: Kernels>(
        &mut self,
        k: K,
        prev: &Level,
        o: Origin,
    ) -> [f32; 3] {
        let (win, stride) = (self.win, self.stride);
        let image = window_src(
            prev.image(),
            prev,
            o,
            win,
            stride,
            &mut self.reg,
            Border::Reflect,
        );
        k.sample_image(image, o.w, win, stride, &mut self.i);
        let dx = window_src(
            prev.dx(),
            prev,
            o,
            win,
            stride,
            &mut self.reg_dx,
            Border::Zero,
        );
        k.sample_deriv(dx, o.w, win, stride, &mut self.gx);
        let dy = window_src(
            prev.dy(),
            prev,
            o,
            win,
            stride,
            &mut self.reg_dy,
            Border::Zero,
        );
        k.sample_deriv(dy, o.w, win, stride, &mut self.gy);
        for g in [&mut self.gx, &mut self.gy] {
            for row in g.chunks_exact_mut(stride) {
                row[win..].fill(0);
            }
        }
        k.gram(&self.gx, &self.gy).map(|a| a as f32)
    }

    /// `[Σ d·gx, Σ d·gy]` with `d = J(window at o) − template` (32 × DN × Scharr units).
    #[inline(always)]
    pub(super) fn mismatch<K: Kernels>(&mut self, k: K, next: &Level, o: Origin) -> [f32; 2] {
        let (win, stride) = (self.win, self.stride);
        let src = window_src(
            next.image(),
            next,
            o,
            win,
            stride,
            &mut self.reg,
            Border::Reflect,
        );
        k.mismatch(src, o.w, &self.i, &self.gx, &self.gy, win, stride)
            .map(|b| b as f32)
    }

    /// Mean absolute difference (DN) between the template and `next` around `q` (OpenCV `err`),
    /// or infinity if the window is outside the search bounds.
    #[inline(always)]
    pub(super) fn residual<K: Kernels>(&mut self, k: K, next: &Level, q: [f32; 2]) -> f32 {
        let half = (self.win - 1) as f32 * 0.5;
        let Some(o) = self.window_origin(next, [q[0] - half, q[1] - half]) else {
            return f32::INFINITY;
        };
        let (win, stride) = (self.win, self.stride);
        let src = window_src(
            next.image(),
            next,
            o,
            win,
            stride,
            &mut self.reg,
            Border::Reflect,
        );
        let sum = k.abs_diff(src, o.w, &self.i, win, win, stride);
        sum as f32 / (32 * win * win) as f32
    }
}

/// The samples of `plane` (of `level`) under a window at `o`: `win + 1` rows of `stride + 1`
/// readable samples. The plane itself when every sample the window uses lies inside the level
/// (the padding columns may read on into the next row); otherwise a copy in `reg` with the
/// outside filled as `border` says.
#[inline(always)]
fn window_src<'a, T: Copy + Default>(
    plane: &'a [T],
    level: &Level,
    o: Origin,
    win: usize,
    stride: usize,
    reg: &'a mut [T],
    border: Border,
) -> Src<'a, T> {
    let (w, h) = (level.width(), level.height());
    let (rows, cols) = (win + 1, stride + 1);
    let zero = border == Border::Zero;
    if let (Ok(x), Ok(y)) = (usize::try_from(o.x), usize::try_from(o.y)) {
        let start = y * w + x;
        // The window uses columns x..=x + win and rows y..=y + win.
        if x + rows <= w && y + rows <= h && start + (rows - 1) * w + cols <= plane.len() {
            return Src {
                data: plane,
                step: w,
                start,
            };
        }
    }
    for (r, row) in reg.chunks_exact_mut(cols).enumerate() {
        let y = o.y + r as isize;
        if zero && !(0..h as isize).contains(&y) {
            row.fill(T::default());
            continue;
        }
        let line = &plane[reflect101(y, h) * w..][..w];
        for (c, d) in row.iter_mut().enumerate() {
            let x = o.x + c as isize;
            let outside = !(0..w as isize).contains(&x);
            *d = if zero && outside {
                T::default()
            } else {
                line[reflect101(x, w)]
            };
        }
    }
    Src {
        data: reg,
        step: cols,
        start: 0,
    }
}

/// How samples outside a level are filled: mirrored image (`BORDER_REFLECT_101`) or zero
/// derivatives (`BORDER_CONSTANT`), as in OpenCV's padded pyramid.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Border {
    Reflect,
    Zero,
}
