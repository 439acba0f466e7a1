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
            scharr(level, &mut p.smooth, &mut p.diff);
        }
    }
}

/// Index `i` mirrored into `0..n` without repeating the edge pixel (OpenCV `BORDER_REFLECT_101`).
#[inline(always)]
pub(super) fn reflect101(i: isize, n: usize) -> usize {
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
