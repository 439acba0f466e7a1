//! The errors of the Lucas–Kanade tracker and its pyramid.

/// Why tracking could not start.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FlowError {
    /// A parameter breaks its rule.
    #[error("invalid {field}: {rule}")]
    InvalidParam {
        /// The parameter.
        field: &'static str,
        /// The rule it breaks.
        rule: &'static str,
    },
    /// A buffer has the wrong length.
    #[error("{field} has length {actual}, expected {expected}")]
    BufferSize {
        /// The buffer.
        field: &'static str,
        /// The length it needs.
        expected: usize,
        /// Its length.
        actual: usize,
    },
    /// An image or pyramid has the wrong size (width, height) in pixels.
    #[error(
        "{field} is {}x{} px, expected {}x{} px",
        actual.0, actual.1, expected.0, expected.1
    )]
    ImageSize {
        /// The image or pyramid.
        field: &'static str,
        /// The size it needs, px.
        expected: (usize, usize),
        /// Its size, px.
        actual: (usize, usize),
    },
    /// A pyramid is used before [`Pyramid::build`] succeeded, or the two pyramids differ in depth.
    #[error("pyramid {field}: {rule}")]
    Pyramid {
        /// The pyramid.
        field: &'static str,
        /// What is wrong with it.
        rule: &'static str,
    },
}
