//! The feature extractor: attention windows on a grid, saliency, non-maximum suppression and the
//! most salient windows' descriptors.

use super::window::{Planes, describe};
use super::{DESCRIPTOR_DIM, Feature, WordParams, WordsError};

/// One grid window's saliency and descriptor, before selection.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    saliency: f32,
    descriptor: [f32; DESCRIPTOR_DIM],
}

/// Extracts [`Feature`]s from RGB8 frames of one fixed size. Every buffer is allocated in
/// [`FeatureExtractor::new`]; [`FeatureExtractor::extract`] allocates nothing except when `out`
/// has to grow.
#[derive(Debug, Clone)]
pub struct FeatureExtractor {
    width: usize,
    height: usize,
    params: WordParams,
    /// Grid columns and rows of windows.
    cols: usize,
    rows: usize,
    planes: Planes,
    /// One candidate per grid window, raster order.
    candidates: Vec<Candidate>,
    /// Indices of the candidates that survive the threshold and the suppression.
    order: Vec<usize>,
}

impl FeatureExtractor {
    /// An extractor for `width × height` frames (px) with `params`. Fails when a size is zero, the
    /// window is smaller than 4 px or larger than the frame, the stride is zero, `max_windows` is zero
    /// or `min_saliency` is not a finite number; the error names the field.
    pub fn new(width: usize, height: usize, params: WordParams) -> Result<Self, WordsError> {
        let bad = |field: &'static str, rule: &str| {
            Err(WordsError::InvalidParam {
                field,
                rule: rule.to_string(),
            })
        };
        if width == 0 || height == 0 {
            return bad("width", "width and height must be at least 1 px");
        }
        if params.window_px < 4 || params.window_px > width.min(height) {
            return bad(
                "window_px",
                &format!(
                    "must be within 4..={} (the smaller image side)",
                    width.min(height)
                ),
            );
        }
        if params.stride_px == 0 {
            return bad("stride_px", "must be at least 1 px");
        }
        if params.max_windows == 0 {
            return bad("max_windows", "must be at least 1");
        }
        if !params.min_saliency.is_finite() {
            return bad("min_saliency", "must be finite");
        }
        let cols = (width - params.window_px) / params.stride_px + 1;
        let rows = (height - params.window_px) / params.stride_px + 1;
        Ok(Self {
            width,
            height,
            params,
            cols,
            rows,
            planes: Planes::new(width, height, params.window_px),
            candidates: Vec::with_capacity(cols * rows),
            order: Vec::with_capacity(cols * rows),
        })
    }

    /// The parameters this extractor was built with.
    pub fn params(&self) -> &WordParams {
        &self.params
    }

    /// The frame size (width, height) in pixels.
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// Number of grid windows per frame (columns, rows).
    pub fn grid(&self) -> (usize, usize) {
        (self.cols, self.rows)
    }

    /// Replaces `out` with the features of one interleaved RGB8 frame (`width·height·3` bytes), the
    /// most salient first (ties: raster order). Fails, leaving `out` untouched, when `rgb` has the
    /// wrong length.
    pub fn extract(&mut self, rgb: &[u8], out: &mut Vec<Feature>) -> Result<(), WordsError> {
        let expected = self.width * self.height * 3;
        if rgb.len() != expected {
            return Err(WordsError::BufferSize {
                field: "rgb",
                expected,
                got: rgb.len(),
            });
        }
        self.planes.fill(rgb);
        self.candidates.clear();
        let (w, s) = (self.params.window_px, self.params.stride_px);
        for row in 0..self.rows {
            for col in 0..self.cols {
                let (saliency, descriptor) = describe(&self.planes, rgb, col * s, row * s, w);
                self.candidates.push(Candidate {
                    saliency,
                    descriptor,
                });
            }
        }
        self.select();
        out.clear();
        let centre = (w - 1) as f32 / 2.0;
        for &i in &self.order {
            let c = &self.candidates[i];
            out.push(Feature {
                x_px: ((i % self.cols) * s) as f32 + centre,
                y_px: ((i / self.cols) * s) as f32 + centre,
                saliency: c.saliency,
                descriptor: c.descriptor,
            });
        }
        Ok(())
    }

    /// Fills `order` with the windows at or above `min_saliency` that are grid-local maxima, most
    /// salient first, at most `max_windows`.
    fn select(&mut self) {
        self.order.clear();
        for i in 0..self.candidates.len() {
            if self.candidates[i].saliency >= self.params.min_saliency && self.is_local_max(i) {
                self.order.push(i);
            }
        }
        let candidates = &self.candidates;
        self.order.sort_unstable_by(|&a, &b| {
            candidates[b]
                .saliency
                .total_cmp(&candidates[a].saliency)
                .then(a.cmp(&b))
        });
        self.order.truncate(self.params.max_windows);
    }

    /// Whether no 8-neighbour of window `i` on the grid is more salient; an equally salient
    /// neighbour earlier in raster order wins the tie.
    fn is_local_max(&self, i: usize) -> bool {
        let (col, row) = ((i % self.cols) as isize, (i / self.cols) as isize);
        let me = self.candidates[i].saliency;
        for dr in -1..=1isize {
            for dc in -1..=1isize {
                let (r, c) = (row + dr, col + dc);
                if (dr, dc) == (0, 0)
                    || r < 0
                    || c < 0
                    || r >= self.rows as isize
                    || c >= self.cols as isize
                {
                    continue;
                }
                let j = r as usize * self.cols + c as usize;
                let other = self.candidates[j].saliency;
                if other > me || (other == me && j < i) {
                    return false;
                }
            }
        }
        true
    }
}
