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

/// [`Source::row_brightness`] of interleaved RGB, one chunk of [`CHUNK_PX`] pixels at a time.
fn rgb_row_brightness(row: &[u8], floor: u8, out: &mut [u8]) -> bool {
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

impl Source for Rgb<'_> {
    fn row_brightness(&self, y: usize, floor: u8, out: &mut [u8]) -> bool {
        let row = &self.data[y * self.width * 3..(y + 1) * self.width * 3];
        let (done, mut any) = simd::rgb_row_brightness(row, floor, out);
        any |= rgb_row_brightness(&row[3 * done..], floor, &mut out[done..]);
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

#[cfg(target_arch = "x86_64")]
mod simd {
    //! The dark-pixel skip of RGB rows with AVX2 (through `pulp`'s safe, run-time-dispatched
    //! intrinsics): 32 pixels (96 bytes) are tested at once for any byte at or above the floor.
    use core::arch::x86_64::__m256i;
    use pulp::x86::V3;

    /// Pixels per block.
    const BLOCK: usize = 32;

    struct Op<'a> {
        simd: V3,
        row: &'a [u8],
        floor: u8,
        out: &'a mut [u8],
    }

    #[inline(always)]
    fn load(s: &[u8]) -> __m256i {
        let a: [u8; 32] = s[..32].try_into().expect("32 bytes");
        pulp::cast(a)
    }

    impl pulp::NullaryFnOnce for Op<'_> {
        type Output = (usize, bool);

        #[inline(always)]
        fn call(self) -> (usize, bool) {
            let Op {
                simd,
                row,
                floor,
                out,
            } = self;
            let av = simd.avx2;
            let f = simd.avx._mm256_set1_epi8(floor as i8);
            let (mut done, mut any) = (0, false);
            for (b, o) in row.chunks_exact(3 * BLOCK).zip(out.chunks_exact_mut(BLOCK)) {
                let m =
                    av._mm256_max_epu8(load(b), av._mm256_max_epu8(load(&b[32..]), load(&b[64..])));
                // bytes ≥ floor are those where max(m, floor) == m
                let ge = av._mm256_cmpeq_epi8(av._mm256_max_epu8(m, f), m);
                if av._mm256_movemask_epi8(ge) == 0 {
                    o.fill(0);
                } else {
                    any = true;
                    for (p, ob) in b.chunks_exact(3).zip(o.iter_mut()) {
                        *ob = p[0].max(p[1]).max(p[2]);
                    }
                }
                done += BLOCK;
            }
            (done, any)
        }
    }

    /// The leading whole blocks of [`super::Source::row_brightness`] for an RGB row when the CPU has
    /// AVX2: (pixels done, whether any reached `floor`); (0, false) without AVX2.
    pub(super) fn rgb_row_brightness(row: &[u8], floor: u8, out: &mut [u8]) -> (usize, bool) {
        V3::try_new().map_or((0, false), |simd| {
            simd.vectorize(Op {
                simd,
                row,
                floor,
                out,
            })
        })
    }
}

#[cfg(not(target_arch = "x86_64"))]
mod simd {
    /// No vector path on this architecture: nothing done.
    pub(super) fn rgb_row_brightness(_row: &[u8], _floor: u8, _out: &mut [u8]) -> (usize, bool) {
        (0, false)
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Pixels at or above `floor`, with their brightness (dark pixels may read 0 or their value).
    fn bright(out: &[u8], floor: u8) -> Vec<(usize, u8)> {
        (0..out.len())
            .filter(|&x| out[x] >= floor)
            .map(|x| (x, out[x]))
            .collect()
    }

    #[test]
    fn row_scan_by_hand() {
        // 40 pixels: a 32-pixel block and 8 pixels after it.
        let mut data = vec![10u8; 40 * 3];
        data[5 * 3..5 * 3 + 3].copy_from_slice(&[64, 0, 0]); // exactly the floor
        data[33 * 3..33 * 3 + 3].copy_from_slice(&[10, 200, 30]); // in the tail
        let src = Rgb {
            data: &data,
            width: 40,
        };
        let mut out = vec![0u8; 40];
        assert!(src.row_brightness(0, 64, &mut out));
        assert_eq!(bright(&out, 64), vec![(5, 64), (33, 200)]);
        assert!(!src.row_brightness(0, 201, &mut out));
        assert!(bright(&out, 201).is_empty());
    }

    #[test]
    fn vector_scan_matches_chunk_scan() {
        let mut s = 99u32;
        let mut next = || {
            s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (s >> 24) as u8
        };
        for width in [1, 31, 32, 33, 95, 96, 97, 640] {
            // Mostly dark rows with a few bright pixels, so both skipped and scanned blocks occur.
            let data: Vec<u8> = (0..3 * width)
                .map(|_| {
                    let v = next();
                    if v > 240 { v } else { v / 8 }
                })
                .collect();
            let src = Rgb { data: &data, width };
            for floor in [1, 30, 64, 241, 255] {
                let (mut a, mut b) = (vec![7u8; width], vec![7u8; width]);
                let any = src.row_brightness(0, floor, &mut a);
                let any_chunks = rgb_row_brightness(&data, floor, &mut b);
                assert_eq!(any, any_chunks, "width {width}, floor {floor}");
                assert_eq!(
                    bright(&a, floor),
                    bright(&b, floor),
                    "width {width}, floor {floor}"
                );
            }
        }
    }
}
