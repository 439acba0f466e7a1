//! The error of place-model input and decision parameters.

use thiserror::Error;

/// A problem with place-model input or decision parameters; every variant names the field
/// (`samples[3].counts`, `params.fraction`).
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PlacesError {
    /// A field is malformed.
    #[error("{field}: {reason}")]
    Invalid {
        /// The offending field.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A size or value exceeds its limit.
    #[error("{field}: {found} exceeds the limit {limit}")]
    TooLarge {
        /// The offending field.
        field: String,
        /// The value or size given.
        found: u64,
        /// The largest accepted value.
        limit: u64,
    },
}
