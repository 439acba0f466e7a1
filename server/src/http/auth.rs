//! API keys on REST: the middleware that checks them against the key cache. Reading (GET,
//! HEAD) needs any key; everything else needs `admin`.

use axum::extract::{Request, State};
use axum::http::{HeaderMap, Method, header};
use axum::middleware::Next;
use axum::response::Response;

use super::AppState;
use crate::error::ApiError;
use crate::store::Role;

/// The key of an `Authorization: Bearer <key>` header.
pub fn bearer_key(headers: &HeaderMap) -> Option<&str> {
    headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))
        .map(str::trim)
}

/// Refuses a request without a valid key of any role (401); for routes that only read but
/// live outside the `/v1` key layer.
pub fn require_any_key(state: &AppState, headers: &HeaderMap) -> Result<(), ApiError> {
    bearer_key(headers)
        .and_then(|k| state.keys.role_of(k))
        .map(|_| ())
        .ok_or(ApiError::Unauthorized)
}

/// Paths only admin keys may even read: the API keys (their ids and roles tell an attacker
/// which key to go after).
pub fn is_admin_only(path: &str) -> bool {
    path == "/v1/keys"
        || path.starts_with("/v1/keys/")
        || path == "/keys"
        || path.starts_with("/keys/")
}

/// Middleware: refuses requests without a valid key (401) or whose key's role
/// may not use the method (403).
pub async fn require_key(
    State(state): State<AppState>,
    req: Request,
    next: Next,
) -> Result<Response, ApiError> {
    let key = bearer_key(req.headers()).ok_or(ApiError::Unauthorized)?;
    let role = state.keys.role_of(key).ok_or(ApiError::Unauthorized)?;
    let reads = matches!(*req.method(), Method::GET | Method::HEAD);
    if role != Role::Admin && is_admin_only(req.uri().path()) {
        return Err(ApiError::Forbidden("see the API keys (admin keys only)"));
    }
    if !reads && role != Role::Admin {
        return Err(ApiError::Forbidden(
            "change anything (viewer keys only read)",
        ));
    }
    Ok(next.run(req).await)
}
