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
    /// The database cannot take the call — disk full, read-only, an I/O error, gone for longer
    /// than `storage.timeout_ms` (503, `storage_unavailable`); the reason says which. Nothing was
    /// changed; a read's answer is reworded as a read's by `http::plain_errors::storage_reads`.
    #[error("the database cannot write: {0}; nothing was changed")]
    StorageUnavailable(String),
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
            Self::Unavailable(_) | Self::StorageUnavailable(_) => StatusCode::SERVICE_UNAVAILABLE,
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
            Self::StorageUnavailable(_) => "storage_unavailable",
            Self::Internal(_) => "internal",
        }
    }
}

impl From<sqlx::Error> for ApiError {
    /// A storage fault (disk full, read-only, I/O) is `storage_unavailable`; anything else internal.
    fn from(e: sqlx::Error) -> Self {
        match crate::store::storage_fault(&e) {
            Some(reason) => {
                tracing::error!(error = %e, reason, "database call failed");
                Self::StorageUnavailable(reason.into())
            }
            None => Self::Internal(e.into()),
        }
    }
}

/// The reason of a `storage_unavailable` answer, kept beside it so that a read's answer can say
/// that the database cannot be read rather than that nothing was changed.
#[derive(Debug, Clone)]
pub struct StorageFault(pub String);

/// The body of every 4xx and 5xx answer.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct ErrorBody {
    /// What went wrong.
    pub error: ErrorDetail,
}

/// An error: a stable code for programs, a message for people, and the field it is about.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct ErrorDetail {
    /// Stable code: `validation_failed`, `malformed_request`, `bad_request`,
    /// `payload_too_large`, `unsupported_media_type`, `unauthorized`, `forbidden`, `not_found`,
    /// `method_not_allowed`, `uri_too_long`, `conflict`, `unavailable`, `storage_unavailable` or
    /// `internal`.
    pub code: String,
    /// For people.
    pub message: String,
    /// The first field a validation error names (`landmarks[0].leds[1].x`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
    /// Every broken rule of a validation error.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub details: Vec<FieldError>,
}

impl ErrorBody {
    /// An error without fields.
    pub fn new(code: &str, message: impl Into<String>) -> Self {
        Self {
            error: ErrorDetail {
                code: code.to_owned(),
                message: message.into(),
                field: None,
                details: Vec::new(),
            },
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let status = self.status();
        match &self {
            Self::Internal(cause) => {
                tracing::error!(error = %format!("{cause:#}"), "request failed")
            }
            other => tracing::info!(code = other.code(), error = %other, "request refused"),
        }
        let mut body = ErrorBody::new(self.code(), self.to_string());
        let fault = match &self {
            Self::StorageUnavailable(reason) => Some(StorageFault(reason.clone())),
            _ => None,
        };
        if let Self::Validation(errors) = self {
            body.error.field = errors.first().map(|e| e.field.clone());
            body.error.details = errors;
        }
        let mut response = (status, Json(body)).into_response();
        if let Some(fault) = fault {
            // For the layer that words a read's answer as a read's (`plain_errors`).
            response.extensions_mut().insert(fault);
        }
        response
    }
}
