//! The live map page at `/`: plain HTML, CSS and JavaScript modules compiled into the binary
//! (nothing is fetched from elsewhere; the Content-Security-Policy says so to the browser). The
//! page asks for an API key, reads maps, places and robots over REST and follows the live pose
//! stream with a short-lived stream token.

use axum::extract::Path;
use axum::http::header;
use axum::response::{IntoResponse, Response};

use crate::error::ApiError;

/// The page's files: name, media type, content.
const ASSETS: &[(&str, &str, &str)] = &[
    (
        "app.css",
        "text/css; charset=utf-8",
        include_str!("page/app.css"),
    ),
    ("app.js", JS, include_str!("page/app.js")),
    ("api.js", JS, include_str!("page/api.js")),
    ("view.js", JS, include_str!("page/view.js")),
    ("panel.js", JS, include_str!("page/panel.js")),
    ("fleet.js", JS, include_str!("page/fleet.js")),
    ("frame.js", JS, include_str!("page/frame.js")),
    ("labels.js", JS, include_str!("page/labels.js")),
    ("robots.js", JS, include_str!("page/robots.js")),
    ("canvas.js", JS, include_str!("page/canvas.js")),
    ("filters.js", JS, include_str!("page/filters.js")),
];

const JS: &str = "text/javascript; charset=utf-8";

/// Only this origin's scripts, styles and connections; no frames.
const CSP: &str = "default-src 'none'; script-src 'self'; style-src 'self'; connect-src 'self'; \
                   img-src 'self' data:; base-uri 'none'; form-action 'self'; frame-ancestors 'none'";

fn answer(media_type: &'static str, body: &'static str) -> Response {
    (
        [
            (header::CONTENT_TYPE, media_type),
            (header::CACHE_CONTROL, "no-cache"),
            (header::CONTENT_SECURITY_POLICY, CSP),
            (header::X_CONTENT_TYPE_OPTIONS, "nosniff"),
        ],
        body,
    )
        .into_response()
}

/// The live map page.
#[utoipa::path(get, path = "/", tag = "page", operation_id = "map_page", security(()),
    responses((status = 200, description = "The live map page", body = String,
        content_type = "text/html")))]
pub(super) async fn index() -> Response {
    answer("text/html; charset=utf-8", include_str!("page/index.html"))
}

/// One of the page's style sheets or scripts.
#[utoipa::path(get, path = "/assets/{name}", tag = "page", operation_id = "page_asset",
    security(()),
    params(("name" = String, Path, description = "`app.css`, or one of the page's scripts: `app.js`, `api.js`, \
        `fleet.js`, `frame.js`, `view.js`, `robots.js`, `canvas.js`, `labels.js`, `panel.js`, `filters.js`")),
    responses(
        (status = 200, description = "The file", body = String,
            content(("text/css"), ("text/javascript"))),
        (status = 404, description = "No such file", body = crate::error::ErrorBody),
    ))]
pub(super) async fn asset(Path(name): Path<String>) -> Result<Response, ApiError> {
    ASSETS
        .iter()
        .find(|(n, _, _)| *n == name)
        .map(|(_, media_type, body)| answer(media_type, body))
        .ok_or_else(|| ApiError::not_found("asset", name))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_page_names_only_its_own_assets() {
        let html = include_str!("page/index.html");
        for (name, _, body) in ASSETS {
            assert!(!body.is_empty(), "{name}");
            assert!(
                !body.contains("https://") && !body.contains("//cdn"),
                "{name} loads nothing from elsewhere"
            );
        }
        assert!(html.contains("/assets/app.css") && html.contains("/assets/app.js"));
        assert!(!html.contains("https://"));
    }
}
