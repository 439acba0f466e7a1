//! 8-bit grey frames: a borrowed view, and the RGB → grey conversion the corner and flow kernels use.

/// A borrowed 8-bit grey image, row-major with stride `width`. Pixel convention as in
/// [`crate::vision`]: origin at the centre of the top-left pixel, x right, y down.
#[derive(Debug, Clone, Copy)]
pub struct GrayView<'a> {
    /// `width × height` intensities, DN.
    pub data: &'a [u8],
    /// Width, px.
    pub width: usize,
    /// Height, px.
    pub height: usize,
}

/// Converts interleaved 8-bit RGB to grey with OpenCV's fixed-point BT.601 weights
/// (`Y = (9798 R + 19235 G + 3735 B + 16384) >> 15`, as `cv::cvtColor(…, COLOR_RGB2GRAY)` in
/// OpenCV 5), so grey frames are bit-identical to the ones OpenCV's kernels see (the fixtures'
/// generators check this by hash). `out` is resized to `rgb.len() / 3`.
pub fn rgb_to_gray(rgb: &[u8], out: &mut Vec<u8>) {
    out.resize(rgb.len() / 3, 0);
    for (y, p) in out.iter_mut().zip(rgb.chunks_exact(3)) {
        let v = 9798 * u32::from(p[0]) + 19235 * u32::from(p[1]) + 3735 * u32::from(p[2]) + 16384;
        *y = (v >> 15) as u8;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_by_hand() {
        let mut out = Vec::new();
        rgb_to_gray(
            &[255, 255, 255, 255, 0, 0, 0, 255, 0, 0, 0, 255, 10, 20, 30],
            &mut out,
        );
        // white stays 255 ((32768·255 + 16384) >> 15); R: (9798·255 + 16384) >> 15 = 76;
        // G: 150; B: 29; (97980 + 384700 + 112050 + 16384) >> 15 = 18
        assert_eq!(out, vec![255, 76, 150, 29, 18]);
    }
}
