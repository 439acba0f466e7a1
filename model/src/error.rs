//! A broken validation rule, with the path of the field that broke it.

use serde::Serialize;

/// One broken rule: the field's path in the document (`landmarks[0].leds[1].x`) and the rule, for
/// people. The server's REST errors list these; the edge and the simulator print them.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct FieldError {
    /// Path of the field in the request body, document or query (`landmarks[0].leds[1].x`).
    pub field: String,
    /// The rule it broke, for people.
    pub rule: String,
}

impl FieldError {
    /// Builds a field error from a path and a rule.
    pub fn new(field: impl Into<String>, rule: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            rule: rule.into(),
        }
    }
}

impl std::fmt::Display for FieldError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.field, self.rule)
    }
}

impl std::error::Error for FieldError {}
