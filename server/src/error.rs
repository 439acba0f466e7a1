//! One error type for the REST API, mapped to HTTP status codes in one place.
//!
//! A 4xx names the field and the rule it broke; a 500 never shows internals
//! (the cause is logged instead).

use axum::Json;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use serde::Serialize;

pub use asterism_model::FieldError;

/// Everything a REST handler can fail with.
#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    /// The body or query parsed but broke validation rules (422).
    #[error("validation failed: {}", .0.first().map(|e| format!("{}: {}", e.field, e.rule)).unwrap_or_default())]
    Validation(Vec<FieldError>),
    /// The body was not valid JSON or had the wrong shape (400).
    #[error("malformed request: {0}")]
    BadRequest(String),
    /// The body is larger than the limit (413).
    #[error("{0}")]
    PayloadTooLarge(String),
    /// The body is not JSON (415).
    #[error("{0}")]
    UnsupportedMediaType(String),
    /// No or an unknown API key (401).
    #[error("missing or invalid API key")]
    Unauthorized,
    /// The key's role may not do this (403).
    #[error("this API key's role may not {0}")]
    Forbidden(&'static str),
    /// The resource does not exist (404).
    #[error("{kind} `{id}` not found")]
    NotFound {
        /// Kind of resource (`map`, `robot`, …).
        kind: &'static str,
        /// Its id.
        id: String,
    },
    /// The request conflicts with the stored state (409).
    #[error("{0}")]
    Conflict(String),
    /// The server is shutting down or overloaded (503).
    #[error("{0}")]
    Unavailable(String),
    /// Anything else; logged, shown as a bare 500.
    #[error("internal error")]
    Internal(#[from] anyhow::Error),
}

impl ApiError {
    /// A single-field validation error.
    pub fn field(field: impl Into<String>, rule: impl Into<String>) -> Self {
        Self::Validation(vec![FieldError::new(field, rule)])
    }

    /// A not-found error for a resource kind and id.
    pub fn not_found(kind: &'static str, id: impl Into<String>) -> Self {
        Self::NotFound {
            kind,
            id: id.into(),
        }
    }

    fn status(&self) -> StatusCode {
        match self {
            Self::Validation(_) => StatusCode::UNPROCESSABLE_ENTITY,
            Self::BadRequest(_) => StatusCode::BAD_REQUEST,
            Self::PayloadTooLarge(_) => StatusCode::PAYLOAD_TOO_LARGE,
            Self::UnsupportedMediaType(_) => StatusCode::UNSUPPORTED_MEDIA_TYPE,
            Self::Unauthorized => StatusCode::UNAUTHORIZED,
            Self::Forbidden(_) => StatusCode::FORBIDDEN,
            Self::NotFound { .. } => StatusCode::NOT_FOUND,
            Self::Conflict(_) => StatusCode::CONFLICT,
            Self::Unavailable(_) => StatusCode::SERVICE_UNAVAILABLE,
            Self::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }

    fn code(&self) -> &'static str {
        match self {
            Self::Validation(_) => "validation_failed",
            Self::BadRequest(_) => "malformed_request",
            Self::PayloadTooLarge(_) => "payload_too_large",
            Self::UnsupportedMediaType(_) => "unsupported_media_type",
            Self::Unauthorized => "unauthorized",
            Self::Forbidden(_) => "forbidden",
            Self::NotFound { .. } => "not_found",
            Self::Conflict(_) => "conflict",
            Self::Unavailable(_) => "unavailable",
            Self::Internal(_) => "internal",
        }
    }
}

impl From<sqlx::Error> for ApiError {
    fn from(e: sqlx::Error) -> Self {
        Self::Internal(e.into())
    }
}

#[derive(Serialize)]
struct ErrorBody<'a> {
    error: ErrorDetail<'a>,
}

#[derive(Serialize)]
struct ErrorDetail<'a> {
    code: &'a str,
    message: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    field: Option<&'a str>,
    #[serde(skip_serializing_if = "<[FieldError]>::is_empty")]
    details: &'a [FieldError],
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        match &self {
            Self::Internal(cause) => {
                tracing::error!(error = %format!("{cause:#}"), "request failed")
            }
            other => tracing::info!(code = other.code(), error = %other, "request refused"),
        }
        let details: &[FieldError] = match &self {
            Self::Validation(errors) => errors,
            _ => &[],
        };
        let body = ErrorBody {
            error: ErrorDetail {
                code: self.code(),
                message: self.to_string(),
                field: details.first().map(|e| e.field.as_str()),
                details,
            },
        };
        (self.status(), Json(body)).into_response()
    }
}
