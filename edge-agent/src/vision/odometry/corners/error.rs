//! Errors of the corner detector: each names the field and the rule.

use super::HarrisParams;

/// Why a size or a parameter was refused; each names the field and the rule.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CornerError {
    /// A buffer does not hold one byte per pixel.
    #[error("{field}: {len} bytes, expected {expected} ({width}×{height})")]
    BufferLength {
        /// Name of the buffer, e.g. `"mask"`.
        field: &'static str,
        /// Its length, bytes.
        len: usize,
        /// The length required, bytes.
        expected: usize,
        /// Image width, pixels.
        width: usize,
        /// Image height, pixels.
        height: usize,
    },
    /// The image's size differs from the detector's.
    #[error(
        "img: {}×{}, expected {}×{} (the detector's size)",
        got.0, got.1, expected.0, expected.1
    )]
    ImageSize {
        /// Image width and height, pixels.
        got: (usize, usize),
        /// Detector width and height, pixels.
        expected: (usize, usize),
    },
    /// The detector's size is unusable.
    #[error("size: {width}×{height}, {rule}")]
    InvalidSize {
        /// Requested width, pixels.
        width: usize,
        /// Requested height, pixels.
        height: usize,
        /// The rule broken.
        rule: &'static str,
    },
    /// A parameter is out of range.
    #[error("{field}: {value}, {rule}")]
    Param {
        /// Parameter name, e.g. `"params.block_size"`.
        field: &'static str,
        /// Its value.
        value: f64,
        /// The rule broken.
        rule: &'static str,
    },
}

pub(super) fn check_len(
    field: &'static str,
    len: usize,
    width: usize,
    height: usize,
) -> Result<(), CornerError> {
    let expected = width * height;
    if len == expected {
        return Ok(());
    }
    Err(CornerError::BufferLength {
        field,
        len,
        expected,
        width,
        height,
    })
}

pub(super) fn param(
    field: &'static str,
    value: f64,
    ok: bool,
    rule: &'static str,
) -> Result<(), CornerError> {
    if ok {
        Ok(())
    } else {
        Err(CornerError::Param { field, value, rule })
    }
}

/// Checks the parameters that the response map uses (`block_size`, `k`).
pub(super) fn check_response_params(p: &HarrisParams) -> Result<(), CornerError> {
    let b = p.block_size;
    param(
        "params.block_size",
        b as f64,
        (1..=31).contains(&b),
        "must be in 1..=31",
    )?;
    param(
        "params.k",
        f64::from(p.k),
        p.k.is_finite(),
        "must be finite",
    )
}

/// Checks every parameter of [`CornerDetector::detect`](super::CornerDetector::detect).
pub(super) fn check_params(p: &HarrisParams) -> Result<(), CornerError> {
    check_response_params(p)?;
    let q = p.quality_level;
    param(
        "params.quality_level",
        q,
        q.is_finite() && q > 0.0,
        "must be finite and > 0",
    )?;
    let d = f64::from(p.min_distance_px);
    param(
        "params.min_distance_px",
        d,
        d.is_finite() && d >= 0.0,
        "must be finite and ≥ 0",
    )?;
    if let Some(s) = p.spread {
        param(
            "params.spread.cols",
            s.cols as f64,
            s.cols >= 1,
            "must be ≥ 1",
        )?;
        param(
            "params.spread.rows",
            s.rows as f64,
            s.rows >= 1,
            "must be ≥ 1",
        )?;
    }
    Ok(())
}
