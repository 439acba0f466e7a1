//! Tests of the Harris corners: the kernel's own rules in [`harris`], the golden fixtures of OpenCV
//! in [`opencv`].

mod harris;
mod opencv;

use super::{Corner, CornerDetector, GrayView, HarrisParams};

/// The corners of `img` from a fresh detector.
fn detect(img: &GrayView, mask: Option<&[u8]>, p: &HarrisParams) -> Vec<Corner> {
    let mut d = CornerDetector::new(img.width, img.height).unwrap();
    let mut out = Vec::new();
    d.detect(img, mask, p, &mut out).unwrap();
    out
}
