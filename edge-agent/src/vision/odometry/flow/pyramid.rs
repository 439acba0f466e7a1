//! Image pyramid with Scharr derivatives for the Lucas–Kanade tracker in [`super`] (`flow`).
//!
//! Level 0 is the input image; level `i + 1` is OpenCV's `pyrDown` of level `i` (5×5 Gaussian
//! `[1 4 6 4 1]/16` applied separably, `BORDER_REFLECT_101`, every other row and column kept,
//! size `((w + 1) / 2, (h + 1) / 2)`), bit-exact with OpenCV. Each level also stores the 3×3
//! Scharr derivatives that `calcOpticalFlowPyrLK` uses (`[3 10 3]` smoothing across, `[-1 0 1]`
//! along, `BORDER_REFLECT_101`), on OpenCV's int16 scale: 32 × the intensity gradient in DN/px.

use super::{FlowError, GrayView};

/// One pyramid level: a grey image and its Scharr derivatives, all row-major with stride = width.
#[derive(Debug, Clone, Default)]
pub struct Level {
    width: usize,
    height: usize,
    image: Vec<u8>,
    /// The image as `f32`, for the tracker's inner loop.
    image_f32: Vec<f32>,
    dx: Vec<i16>,
    dy: Vec<i16>,
}

impl Level {
    fn with_size(width: usize, height: usize) -> Self {
        let n = width * height;
        Self {
            width,
            height,
            image: vec![0; n],
            image_f32: vec![0.0; n],
            dx: vec![0; n],
            dy: vec![0; n],
        }
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Grey values (DN), row-major.
    pub fn image(&self) -> &[u8] {
        &self.image
    }

    /// Scharr x derivative (32 × DN/px), row-major.
    pub fn dx(&self) -> &[i16] {
        &self.dx
    }

    /// Scharr y derivative (32 × DN/px), row-major.
    pub fn dy(&self) -> &[i16] {
        &self.dy
    }
}

/// A Gaussian pyramid of one frame with per-level Scharr derivatives.
///
/// Allocate once with [`Pyramid::new`] and call [`Pyramid::build`] for every frame: the buffers
/// are reused, so building allocates nothing.
#[derive(Debug, Clone)]
pub struct Pyramid {
    levels: Vec<Level>,
    built: bool,
    /// Vertical-pass scratch of `pyrDown` (one row plus a 2-pixel border each side).
    col: Vec<u16>,
    /// Vertical-pass scratch of the Scharr filter (one row plus a 1-pixel border each side).
    smooth: Vec<i16>,
    diff: Vec<i16>,
}

impl Pyramid {
    /// A pyramid for `width × height` frames with `levels` levels (level 0 is the full image).
    pub fn new(width: usize, height: usize, levels: usize) -> Result<Self, FlowError> {
        if width == 0 || height == 0 {
            return Err(FlowError::InvalidParam {
                field: "width/height",
                rule: "must both be at least 1 pixel",
            });
        }
        if levels == 0 {
            return Err(FlowError::InvalidParam {
                field: "levels",
                rule: "must be at least 1 (level 0 is the image itself)",
            });
        }
        let mut sizes = Vec::with_capacity(levels);
        let (mut w, mut h) = (width, height);
        for _ in 0..levels {
            sizes.push(Level::with_size(w, h));
            (w, h) = (w.div_ceil(2), h.div_ceil(2));
        }
        Ok(Self {
            levels: sizes,
            built: false,
            col: vec![0; width + 4],
            smooth: vec![0; width + 2],
            diff: vec![0; width + 2],
        })
    }

    /// Width of level 0 in pixels.
    pub fn width(&self) -> usize {
        self.levels[0].width
    }

    /// Height of level 0 in pixels.
    pub fn height(&self) -> usize {
        self.levels[0].height
    }

    /// The levels, finest (the image) first.
    pub fn levels(&self) -> &[Level] {
        &self.levels
    }

    /// Whether [`Pyramid::build`] has succeeded at least once.
    pub fn is_built(&self) -> bool {
        self.built
    }

    /// Fills every level and its derivatives from `image`, which must be the size given to `new`.
    pub fn build(&mut self, image: &GrayView<'_>) -> Result<(), FlowError> {
        let (w, h) = (self.width(), self.height());
        if image.width != w || image.height != h {
            return Err(FlowError::ImageSize {
                field: "image",
                expected: (w, h),
                actual: (image.width, image.height),
            });
        }
        if image.data.len() != w * h {
            return Err(FlowError::BufferSize {
                field: "image.data",
                expected: w * h,
                actual: image.data.len(),
            });
        }
        self.built = false;
        self.levels[0].image.copy_from_slice(image.data);
        pulp::Arch::new().dispatch(BuildOp(self));
        self.built = true;
        Ok(())
    }
}

/// The level loops of [`Pyramid::build`], run through [`pulp::Arch::dispatch`] so that the
/// integer filters (inlined into it) use the widest vectors the CPU has; integer arithmetic, so
/// the levels are the same bits on every path.
struct BuildOp<'a>(&'a mut Pyramid);

impl pulp::NullaryFnOnce for BuildOp<'_> {
    type Output = ();

    #[inline(always)]
    fn call(self) {
        let p = self.0;
        for i in 1..p.levels.len() {
            let (fine, coarse) = p.levels.split_at_mut(i);
            pyr_down(&fine[i - 1], &mut coarse[0], &mut p.col);
        }
        for level in &mut p.levels {
            for (f, &v) in level.image_f32.iter_mut().zip(&level.image) {
                *f = f32::from(v);
            }
            scharr(level, &mut p.smooth, &mut p.diff);
        }
    }
}

/// Index `i` mirrored into `0..n` without repeating the edge pixel (OpenCV `BORDER_REFLECT_101`).
#[inline(always)]
fn reflect101(i: isize, n: usize) -> usize {
    let m = n as isize;
    if (0..m).contains(&i) {
        return i as usize;
    }
    if n == 1 {
        return 0;
    }
    if (-m + 1..0).contains(&i) {
        return (-i) as usize;
    }
    if (m..2 * m - 1).contains(&i) {
        return (2 * m - 2 - i) as usize;
    }
    let period = 2 * (m - 1);
    let r = i.rem_euclid(period);
    (if r >= m { period - r } else { r }) as usize
}

/// OpenCV `pyrDown` of `src` into `dst` (sizes already set), exact integer arithmetic.
#[inline(always)]
fn pyr_down(src: &Level, dst: &mut Level, col: &mut [u16]) {
    let (w, h) = (src.width, src.height);
    let row = |y: isize| {
        let y = reflect101(y, h);
        &src.image[y * w..(y + 1) * w]
    };
    for (y, out) in dst.image.chunks_exact_mut(dst.width).enumerate() {
        let y2 = 2 * y as isize;
        let (s0, s1, s2, s3, s4) = (row(y2 - 2), row(y2 - 1), row(y2), row(y2 + 1), row(y2 + 2));
        let body = &mut col[2..w + 2];
        for (c, ((((&a, &b), &m), &d), &e)) in body
            .iter_mut()
            .zip(s0.iter().zip(s1).zip(s2).zip(s3).zip(s4))
        {
            *c = u16::from(a) + u16::from(e) + 4 * (u16::from(b) + u16::from(d)) + 6 * u16::from(m);
        }
        for (k, i) in [
            (0, -2),
            (1, -1),
            (w + 2, w as isize),
            (w + 3, w as isize + 1),
        ] {
            col[k] = col[2 + reflect101(i, w)];
        }
        // out[x] = (c[2x] + 4 c[2x+1] + 6 c[2x+2] + 4 c[2x+3] + c[2x+4] + 128) >> 8 on the padded row.
        for (o, c) in out.iter_mut().zip(col.windows(5).step_by(2)) {
            let s = c[0] + c[4] + 4 * (c[1] + c[3]) + 6 * c[2] + 128;
            *o = (s >> 8) as u8;
        }
    }
}

/// OpenCV's `calcScharrDeriv` of `level.image` into `level.dx` and `level.dy`.
#[inline(always)]
fn scharr(level: &mut Level, smooth: &mut [i16], diff: &mut [i16]) {
    let (w, h) = (level.width, level.height);
    let img = &level.image;
    let rows = level
        .dx
        .chunks_exact_mut(w)
        .zip(level.dy.chunks_exact_mut(w));
    for (y, (dx, dy)) in rows.enumerate() {
        let r0 = &img[reflect101(y as isize - 1, h) * w..][..w];
        let r1 = &img[y * w..][..w];
        let r2 = &img[reflect101(y as isize + 1, h) * w..][..w];
        let cols = smooth[1..w + 1].iter_mut().zip(diff[1..w + 1].iter_mut());
        for ((s, d), ((&a, &b), &c)) in cols.zip(r0.iter().zip(r1).zip(r2)) {
            let (a, b, c) = (i16::from(a), i16::from(b), i16::from(c));
            *s = 3 * (a + c) + 10 * b;
            *d = c - a;
        }
        for (k, i) in [(0, -1), (w + 1, w as isize)] {
            smooth[k] = smooth[1 + reflect101(i, w)];
            diff[k] = diff[1 + reflect101(i, w)];
        }
        for (o, (&l, &r)) in dx.iter_mut().zip(smooth.iter().zip(&smooth[2..])) {
            *o = r - l;
        }
        let taps = diff.iter().zip(&diff[1..]).zip(&diff[2..]);
        for (o, ((&l, &m), &r)) in dy.iter_mut().zip(taps) {
            *o = 3 * (l + r) + 10 * m;
        }
    }
}

/// Lanes of the inner loops: templates are padded to a multiple of this many columns.
const LANES: usize = 8;

/// The template window of one point at one level (padded with zero-gradient columns so the
/// inner loops run over whole [`LANES`]-wide chunks), plus `f32` copies of the source region
/// under a window. Allocated once per tracker.
#[derive(Debug, Clone)]
pub(super) struct Patch {
    /// Window side, pixels.
    win: usize,
    /// Padded row length of the template (a multiple of [`LANES`]).
    stride: usize,
    /// Intensities (DN), `win` rows of `stride` values.
    i: Vec<f32>,
    /// Scharr x gradient (32 × DN/px); zero in the padding columns.
    gx: Vec<f32>,
    /// Scharr y gradient (32 × DN/px); zero in the padding columns.
    gy: Vec<f32>,
    /// Source region under a window (`win + 1` rows of `stride + 1` samples) of the image and
    /// of the two derivatives.
    reg: Vec<f32>,
    reg_dx: Vec<f32>,
    reg_dy: Vec<f32>,
    /// One interpolated row.
    row: Vec<f32>,
}

impl Patch {
    /// Buffers for a `win × win` window.
    pub(super) fn new(win: usize) -> Self {
        let stride = win.div_ceil(LANES) * LANES;
        let (n, region) = (win * stride, (win + 1) * (stride + 1));
        Self {
            win,
            stride,
            i: vec![0.0; n],
            gx: vec![0.0; n],
            gy: vec![0.0; n],
            reg: vec![0.0; region],
            reg_dx: vec![0.0; region],
            reg_dy: vec![0.0; region],
            row: vec![0.0; stride],
        }
    }

    /// Integer corner and bilinear weights of a window whose top-left sample is at `pos`, or
    /// `None` if the window is outside OpenCV's search bounds (the corner farther than one window
    /// beyond the top or left edge, or past the bottom or right edge).
    #[inline(always)]
    pub(super) fn window_origin(&self, level: &Level, pos: [f32; 2]) -> Option<Origin> {
        let (fx, fy) = (pos[0].floor(), pos[1].floor());
        let win = self.win as f32;
        let ok = |f: f32, n: usize| f >= -win && f < n as f32;
        if !(ok(fx, level.width()) && ok(fy, level.height())) {
            return None;
        }
        let (a, b) = (pos[0] - fx, pos[1] - fy);
        let w = [(1.0 - a) * (1.0 - b), a * (1.0 - b), (1.0 - a) * b, a * b];
        let (x, y) = (fx as isize, fy as isize);
        Some(Origin { x, y, w })
    }

    /// Samples the template and its gradients at `o` in `prev`; returns the gradient matrix
    /// `[Σgx², Σgx·gy, Σgy²]` on the Scharr scale (unscaled).
    #[inline(always)]
    pub(super) fn extract_template(&mut self, prev: &Level, o: Origin) -> [f32; 3] {
        let (win, stride, cols) = (self.win, self.stride, self.stride + 1);
        load_region(
            &prev.image_f32,
            prev,
            o,
            cols,
            &mut self.reg,
            Border::Reflect,
        );
        load_region(prev.dx(), prev, o, cols, &mut self.reg_dx, Border::Zero);
        load_region(prev.dy(), prev, o, cols, &mut self.reg_dy, Border::Zero);
        let planes = [
            (&self.reg, &mut self.i),
            (&self.reg_dx, &mut self.gx),
            (&self.reg_dy, &mut self.gy),
        ];
        for (src, dst) in planes {
            for (y, out) in dst.chunks_exact_mut(stride).enumerate() {
                let (r0, r1) = (&src[y * cols..][..cols], &src[(y + 1) * cols..][..cols]);
                bilerp_row(r0, r1, o.w, &mut out[..win]);
            }
        }
        let (mut a11, mut a12, mut a22) = ([0.0f32; LANES], [0.0f32; LANES], [0.0f32; LANES]);
        for (cx, cy) in self.gx.chunks_exact(LANES).zip(self.gy.chunks_exact(LANES)) {
            for l in 0..LANES {
                a11[l] += cx[l] * cx[l];
                a12[l] += cx[l] * cy[l];
                a22[l] += cy[l] * cy[l];
            }
        }
        [a11, a12, a22].map(|a| a.iter().sum())
    }

    /// `[Σ d·gx, Σ d·gy]` with `d = J(window at o) − template` (DN × Scharr units).
    #[inline(always)]
    pub(super) fn mismatch(&mut self, next: &Level, o: Origin) -> [f32; 2] {
        let (stride, cols) = (self.stride, self.stride + 1);
        let (src, s, start) = image_window(next, o, self.win + 1, cols, &mut self.reg);
        let w = o.w;
        let (mut bx, mut by) = ([0.0f32; LANES], [0.0f32; LANES]);
        let tpl = self
            .i
            .chunks_exact(stride)
            .zip(self.gx.chunks_exact(stride));
        for (y, ((ti, tx), ty)) in tpl.zip(self.gy.chunks_exact(stride)).enumerate() {
            let (r0, r1) = (
                &src[start + y * s..][..cols],
                &src[start + (y + 1) * s..][..cols],
            );
            let chunks = ti.chunks_exact(LANES).zip(tx.chunks_exact(LANES));
            for (k, ((ci, cx), cy)) in chunks.zip(ty.chunks_exact(LANES)).enumerate() {
                let c = k * LANES;
                let (p00, p01) = (&r0[c..c + LANES], &r0[c + 1..c + 1 + LANES]);
                let (p10, p11) = (&r1[c..c + LANES], &r1[c + 1..c + 1 + LANES]);
                for l in 0..LANES {
                    let v = w[0] * p00[l] + w[1] * p01[l] + w[2] * p10[l] + w[3] * p11[l];
                    let d = v - ci[l];
                    bx[l] += d * cx[l];
                    by[l] += d * cy[l];
                }
            }
        }
        [bx.iter().sum(), by.iter().sum()]
    }

    /// Mean absolute difference (DN) between the template and `next` around `q` (OpenCV `err`).
    #[inline(always)]
    pub(super) fn residual(&mut self, next: &Level, q: [f32; 2]) -> f32 {
        let half = (self.win - 1) as f32 * 0.5;
        let Some(o) = self.window_origin(next, [q[0] - half, q[1] - half]) else {
            return f32::INFINITY;
        };
        let (win, stride, cols) = (self.win, self.stride, self.stride + 1);
        load_region(next.image(), next, o, cols, &mut self.reg, Border::Reflect);
        let mut sum = 0.0f32;
        for (y, t) in self.i.chunks_exact(stride).enumerate() {
            let (r0, r1) = (
                &self.reg[y * cols..][..cols],
                &self.reg[(y + 1) * cols..][..cols],
            );
            bilerp_row(r0, r1, o.w, &mut self.row[..win]);
            sum += self.row[..win]
                .iter()
                .zip(t)
                .map(|(v, t)| (v - t).abs())
                .sum::<f32>();
        }
        sum / (win * win) as f32
    }
}

/// Integer top-left corner of a sampling window and its bilinear weights `[w00, w01, w10, w11]`.
#[derive(Debug, Clone, Copy)]
pub(super) struct Origin {
    x: isize,
    y: isize,
    w: [f32; 4],
}

/// The `rows × cols` image samples of `level` from corner `o` as (slice, row stride, start):
/// the level's own `f32` plane if the window lies inside it, else a border copy in `reg`.
#[inline(always)]
fn image_window<'a>(
    level: &'a Level,
    o: Origin,
    rows: usize,
    cols: usize,
    reg: &'a mut [f32],
) -> (&'a [f32], usize, usize) {
    let (w, h) = (level.width(), level.height());
    match (usize::try_from(o.x), usize::try_from(o.y)) {
        (Ok(x), Ok(y)) if x + cols <= w && y + rows <= h => (&level.image_f32, w, y * w + x),
        _ => {
            load_region(&level.image_f32, level, o, cols, reg, Border::Reflect);
            (reg, cols, 0)
        }
    }
}

/// How samples outside the image are filled: mirrored image (`BORDER_REFLECT_101`) or zero
/// derivatives (`BORDER_CONSTANT`), as in OpenCV's padded pyramid.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Border {
    Reflect,
    Zero,
}

/// Copies rows of `cols` samples of `src` (a plane of `level`) from corner `o` into `dst` as
/// `f32`, filling samples outside the image according to `border`.
#[inline(always)]
fn load_region<T: Copy + Into<f32>>(
    src: &[T],
    level: &Level,
    o: Origin,
    cols: usize,
    dst: &mut [f32],
    border: Border,
) {
    let (w, h) = (level.width(), level.height());
    let zero = border == Border::Zero;
    let x0 = usize::try_from(o.x).ok().filter(|&x| x + cols <= w);
    for (r, row) in dst.chunks_exact_mut(cols).enumerate() {
        let y = o.y + r as isize;
        if zero && (y < 0 || y >= h as isize) {
            row.fill(0.0);
            continue;
        }
        let line = &src[reflect101(y, h) * w..][..w];
        if let Some(x0) = x0 {
            for (d, &s) in row.iter_mut().zip(&line[x0..x0 + cols]) {
                *d = s.into();
            }
            continue;
        }
        for (c, d) in row.iter_mut().enumerate() {
            let x = o.x + c as isize;
            let outside = x < 0 || x >= w as isize;
            *d = if zero && outside {
                0.0
            } else {
                line[reflect101(x, w)].into()
            };
        }
    }
}

/// Bilinear samples `out[x] = w00·r0[x] + w01·r0[x+1] + w10·r1[x] + w11·r1[x+1]`.
#[inline(always)]
fn bilerp_row(r0: &[f32], r1: &[f32], w: [f32; 4], out: &mut [f32]) {
    let n = out.len();
    let taps = r0[..n]
        .iter()
        .zip(&r0[1..=n])
        .zip(r1[..n].iter().zip(&r1[1..=n]));
    for (o, ((&a, &b), (&c, &d))) in out.iter_mut().zip(taps) {
        *o = w[0] * a + w[1] * b + w[2] * c + w[3] * d;
    }
}
