//! Pixel sources for the detector: 8-bit RGB, 8-bit gray, and the difference of two RGB frames.
//! Monomorphised into the detector so that each input kind gets its own tight loop.

/// Pixels in a chunk scanned for the quick "anything bright here?" test.
const CHUNK_PX: usize = 16;

/// Read access to one frame, row-major, width `w`.
pub(super) trait Source {
    /// Writes the brightness (largest channel) of every pixel of row `y` into `out` (length `w`),
    /// writing 0 for whole chunks with nothing at or above `floor`. Returns whether any pixel of the
    /// row reaches `floor`.
    fn row_brightness(&self, y: usize, floor: u8, out: &mut [u8]) -> bool;
    /// The (r, g, b) of pixel (x, y).
    fn rgb(&self, x: usize, y: usize) -> [u8; 3];
    /// Whether any channel of pixel (x, y) was clipped by the sensor (≥ `level` in the captured frame;
    /// for a difference, in the lit frame).
    fn clipped(&self, x: usize, y: usize, level: u8) -> bool;
}

/// Interleaved 8-bit RGB.
pub(super) struct Rgb<'a> {
    pub data: &'a [u8],
    pub width: usize,
}

/// 8-bit gray; its "rgb" is (g, g, g).
pub(super) struct Gray<'a> {
    pub data: &'a [u8],
    pub width: usize,
}

/// `lit − dark` per channel, saturating at 0: LEDs lit minus LEDs dark.
pub(super) struct Difference<'a> {
    pub lit: &'a [u8],
    pub dark: &'a [u8],
    pub width: usize,
}

fn max3(p: &[u8]) -> u8 {
    p[0].max(p[1]).max(p[2])
}

impl Source for Rgb<'_> {
    fn row_brightness(&self, y: usize, floor: u8, out: &mut [u8]) -> bool {
        let row = &self.data[y * self.width * 3..(y + 1) * self.width * 3];
        let mut any = false;
        for (chunk, o) in row.chunks(CHUNK_PX * 3).zip(out.chunks_mut(CHUNK_PX)) {
            if chunk.iter().fold(0u8, |a, &b| a.max(b)) < floor {
                o.fill(0);
                continue;
            }
            any = true;
            for (p, ob) in chunk.chunks_exact(3).zip(o.iter_mut()) {
                *ob = max3(p);
            }
        }
        any
    }

    fn rgb(&self, x: usize, y: usize) -> [u8; 3] {
        let i = (y * self.width + x) * 3;
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }

    fn clipped(&self, x: usize, y: usize, level: u8) -> bool {
        max3(&self.rgb(x, y)) >= level
    }
}

impl Source for Gray<'_> {
    fn row_brightness(&self, y: usize, floor: u8, out: &mut [u8]) -> bool {
        let row = &self.data[y * self.width..(y + 1) * self.width];
        out.copy_from_slice(row);
        row.iter().fold(0u8, |a, &b| a.max(b)) >= floor
    }

    fn rgb(&self, x: usize, y: usize) -> [u8; 3] {
        let g = self.data[y * self.width + x];
        [g, g, g]
    }

    fn clipped(&self, x: usize, y: usize, level: u8) -> bool {
        self.data[y * self.width + x] >= level
    }
}

impl Source for Difference<'_> {
    fn row_brightness(&self, y: usize, floor: u8, out: &mut [u8]) -> bool {
        let range = y * self.width * 3..(y + 1) * self.width * 3;
        let (lit, dark) = (&self.lit[range.clone()], &self.dark[range]);
        let mut any = false;
        let chunks = lit.chunks(CHUNK_PX * 3).zip(dark.chunks(CHUNK_PX * 3));
        for ((l, d), o) in chunks.zip(out.chunks_mut(CHUNK_PX)) {
            let m = l
                .iter()
                .zip(d)
                .fold(0u8, |a, (&l, &d)| a.max(l.saturating_sub(d)));
            if m < floor {
                o.fill(0);
                continue;
            }
            any = true;
            for ((lp, dp), ob) in l.chunks_exact(3).zip(d.chunks_exact(3)).zip(o.iter_mut()) {
                *ob = lp[0]
                    .saturating_sub(dp[0])
                    .max(lp[1].saturating_sub(dp[1]))
                    .max(lp[2].saturating_sub(dp[2]));
            }
        }
        any
    }

    fn rgb(&self, x: usize, y: usize) -> [u8; 3] {
        let i = (y * self.width + x) * 3;
        [
            self.lit[i].saturating_sub(self.dark[i]),
            self.lit[i + 1].saturating_sub(self.dark[i + 1]),
            self.lit[i + 2].saturating_sub(self.dark[i + 2]),
        ]
    }

    fn clipped(&self, x: usize, y: usize, level: u8) -> bool {
        let i = (y * self.width + x) * 3;
        max3(&self.lit[i..i + 3]) >= level
    }
}
