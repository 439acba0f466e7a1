//! One error shape for every answer: the router's own refusals (an unknown route, a method the
//! route does not take, a path or query the extractors reject) come as empty or plain-text
//! bodies; this layer rewrites them into the API's JSON error, keeping the status. A URI longer
//! than [`MAX_URI_BYTES`] is refused here with a JSON 414; only one beyond hyper's own limit
//! (64 KiB) gets hyper's empty 414, as the connection's parser refuses it before any layer runs.

use axum::body::to_bytes;
use axum::extract::Request;
use axum::http::{Method, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use crate::error::{ErrorBody, StorageFault};

/// Longest plain-text body kept as the message, bytes.
const MAX_MESSAGE: usize = 4096;
/// Longest request URI (path and query) served, bytes.
pub const MAX_URI_BYTES: usize = 8192;

/// Middleware: a URI longer than [`MAX_URI_BYTES`] is answered 414 before routing.
pub async fn uri_limit(request: Request, next: Next) -> Response {
    let len = request
        .uri()
        .path_and_query()
        .map_or(0, |pq| pq.as_str().len());
    if len > MAX_URI_BYTES {
        let message = format!("the URI is {len} bytes, longer than the limit of {MAX_URI_BYTES}");
        let body = ErrorBody::new("uri_too_long", message);
        return (StatusCode::URI_TOO_LONG, axum::Json(body)).into_response();
    }
    next.run(request).await
}

/// Middleware: a read (GET, HEAD) that met a database it cannot reach is told so, instead of
/// the writes' "cannot write; nothing was changed"; the code stays `storage_unavailable`.
pub async fn storage_reads(request: Request, next: Next) -> Response {
    let reads = matches!(*request.method(), Method::GET | Method::HEAD);
    let response = next.run(request).await;
    let Some(StorageFault(reason)) = response.extensions().get::<StorageFault>().cloned() else {
        return response;
    };
    if !reads {
        return response;
    }
    let message = format!("the database cannot be read: {reason}; try again once it is back");
    let body = ErrorBody::new("storage_unavailable", message);
    (response.status(), axum::Json(body)).into_response()
}

/// Middleware: a 4xx or 5xx answer that is not JSON becomes `{"error": {"code", "message"}}`.
pub async fn json_errors(response: Response) -> Response {
    let status = response.status();
    let is_json = response
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with("application/json"));
    if !(status.is_client_error() || status.is_server_error()) || is_json {
        return response;
    }
    let (parts, body) = response.into_parts();
    let text = to_bytes(body, MAX_MESSAGE)
        .await
        .map(|b| String::from_utf8_lossy(&b).trim().to_owned())
        .unwrap_or_default();
    let message = if text.is_empty() {
        status.canonical_reason().unwrap_or("error").to_owned()
    } else {
        text
    };
    let body = ErrorBody::new(code(status), message);
    let mut out = (status, axum::Json(body)).into_response();
    // Keep what the status needs beside the body (`Allow` for 405).
    for (name, value) in parts.headers.iter() {
        if name != header::CONTENT_TYPE && name != header::CONTENT_LENGTH {
            out.headers_mut().insert(name.clone(), value.clone());
        }
    }
    out
}

/// The error code of a status the router answers by itself.
fn code(status: StatusCode) -> &'static str {
    match status {
        StatusCode::NOT_FOUND => "not_found",
        StatusCode::METHOD_NOT_ALLOWED => "method_not_allowed",
        StatusCode::PAYLOAD_TOO_LARGE => "payload_too_large",
        StatusCode::URI_TOO_LONG => "uri_too_long",
        StatusCode::UNSUPPORTED_MEDIA_TYPE => "unsupported_media_type",
        StatusCode::REQUEST_TIMEOUT => "timeout",
        s if s.is_server_error() => "internal",
        _ => "bad_request",
    }
}

#[cfg(test)]
mod tests {
    use axum::Router;
    use axum::body::Body;
    use axum::routing::get;
    use tower::ServiceExt;

    use super::*;
    use crate::error::ApiError;

    /// The code and message of `method /` on a route that meets a full disk either way.
    async fn answer(method: Method) -> (StatusCode, serde_json::Value) {
        let fault = || async { ApiError::StorageUnavailable("the disk is full".into()) };
        let app = Router::new()
            .route("/", get(fault).post(fault))
            .layer(axum::middleware::from_fn(storage_reads));
        let request = Request::builder()
            .method(method)
            .uri("/")
            .body(Body::empty())
            .unwrap();
        let response = app.oneshot(request).await.unwrap();
        let status = response.status();
        let bytes = to_bytes(response.into_body(), MAX_MESSAGE).await.unwrap();
        (status, serde_json::from_slice(&bytes).unwrap())
    }

    #[tokio::test]
    async fn a_read_that_meets_a_storage_fault_says_it_cannot_read() {
        let (status, body) = answer(Method::GET).await;
        assert_eq!(status, StatusCode::SERVICE_UNAVAILABLE);
        assert_eq!(body["error"]["code"], "storage_unavailable");
        let message = body["error"]["message"].as_str().unwrap();
        assert!(
            message.contains("cannot be read: the disk is full"),
            "{message}"
        );
        assert!(
            !message.contains("write") && !message.contains("changed"),
            "{message}"
        );
        let (status, body) = answer(Method::POST).await;
        assert_eq!(status, StatusCode::SERVICE_UNAVAILABLE);
        let message = body["error"]["message"].as_str().unwrap();
        assert!(message.contains("cannot write") && message.contains("nothing was changed"));
    }
}
