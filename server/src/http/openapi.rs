//! The OpenAPI 3.1 document, generated from the handlers' `#[utoipa::path]` annotations as the
//! router is built (a route cannot exist without its operation), and Swagger UI at `/docs` from
//! the vendored assets compiled into the binary.
//!
//! The error answers every operation can give are added here from the operation's shape, so
//! they are listed once instead of on every handler: every API route can answer 401 (no or an
//! unknown key), 414 (URI too long) and 500; a change 403 (viewer key); a body 400, 413, 415 and
//! 422; a path parameter 404 and 422; a query 400 and 422.

use utoipa::openapi::path::{HttpMethod, Operation, OperationBuilder, ParameterIn};
use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityRequirement, SecurityScheme};
use utoipa::openapi::{ContentBuilder, OpenApi, Ref, RefOr, ResponseBuilder};
use utoipa::{Modify, OpenApi as _};

use crate::error::ErrorBody;

mod rules;
pub use rules::{ID_PATTERN, NAME_PATTERN};

/// Name of the bearer-key security scheme.
pub const API_KEY: &str = "api_key";

/// The document's fixed parts: info, tags, the security scheme, the error schema.
#[derive(utoipa::OpenApi)]
#[openapi(
    info(
        title = "Asterism",
        description = "Ceiling-landmark localization for robot fleets: landmark maps, robots and \
                       their poses, place recognition, API keys and live pose streams. Every /v1 \
                       route takes an API key as `Authorization: Bearer …`; viewer keys may read, \
                       admin keys may also change things.",
        license(name = "Apache-2.0", identifier = "Apache-2.0"),
    ),
    components(schemas(ErrorBody)),
    modifiers(&Security),
    tags(
        (name = "maps", description = "Landmark map documents and their landmarks"),
        (name = "surveys", description = "Maps built from the robots' own detections: survey sessions, their proposals, earlier map versions"),
        (name = "robots", description = "Robots, their poses, connections and history"),
        (name = "places", description = "Places, their samples and the place model"),
        (name = "vocabularies", description = "Visual-word vocabularies for the edges"),
        (name = "keys", description = "API keys"),
        (name = "streams", description = "Live pose streams (SSE, WebSocket) and stream tokens"),
        (name = "health", description = "Liveness and readiness"),
        (name = "page", description = "The live map page and the API documentation"),
    )
)]
struct Base;

/// Adds the bearer-key scheme and makes it the default requirement.
struct Security;

impl Modify for Security {
    fn modify(&self, doc: &mut OpenApi) {
        let scheme = HttpBuilder::new()
            .scheme(HttpAuthScheme::Bearer)
            .description(Some(
                "An API key (`ak_…`) created at first start or by `POST /v1/keys`",
            ))
            .build();
        doc.components
            .get_or_insert_with(Default::default)
            .add_security_scheme(API_KEY, SecurityScheme::Http(scheme));
        doc.security = Some(vec![SecurityRequirement::new(
            API_KEY,
            Vec::<String>::new(),
        )]);
    }
}

/// The base document, to which the router adds its operations.
pub fn base() -> OpenApi {
    Base::openapi()
}

/// The operations of the documentation itself, which the Swagger UI router serves.
fn documentation_paths(doc: &mut OpenApi) {
    let public = || Some(vec![SecurityRequirement::default()]);
    let answer = |description: &str, media_type: &str| {
        let content = ContentBuilder::new()
            .schema(Some(utoipa::openapi::ObjectBuilder::new()))
            .build();
        ResponseBuilder::new()
            .description(description)
            .content(media_type, content)
            .build()
    };
    let spec = OperationBuilder::new()
        .tag("page")
        .operation_id(Some("openapi_document"))
        .summary(Some("This OpenAPI 3.1 document"))
        .securities(public())
        .response("200", answer("The document", "application/json"))
        .build();
    let ui = OperationBuilder::new()
        .tag("page")
        .operation_id(Some("api_documentation"))
        .summary(Some(
            "Swagger UI over this document (vendored assets, compiled in)",
        ))
        .securities(public())
        .response("200", answer("The Swagger UI page", "text/html"))
        .build();
    doc.paths
        .add_path_operation("/openapi.json", vec![HttpMethod::Get], spec);
    doc.paths
        .add_path_operation("/docs/", vec![HttpMethod::Get], ui);
}

/// Completes a document built by the router: adds the documentation's own routes, the id and
/// version rules, and every operation's standard error answers.
pub fn finish(mut doc: OpenApi) -> OpenApi {
    documentation_paths(&mut doc);
    rules::state(&mut doc);
    for (path, item) in doc.paths.paths.iter_mut() {
        let ops = [
            (HttpMethod::Get, item.get.as_mut()),
            (HttpMethod::Post, item.post.as_mut()),
            (HttpMethod::Put, item.put.as_mut()),
            (HttpMethod::Delete, item.delete.as_mut()),
        ];
        for (method, op) in ops {
            if let Some(op) = op {
                add_errors(path, method, op);
            }
        }
    }
    doc
}

/// The statuses an operation can answer besides the ones its handler documents.
fn standard_errors(path: &str, method: &HttpMethod, op: &Operation) -> Vec<(u16, &'static str)> {
    let mut out = vec![
        (414, "The URI is longer than the limit"),
        (500, "Internal error (logged)"),
    ];
    // No list: the document's default (the key). A list: authenticated unless it is only `{}`.
    let authenticated = op
        .security
        .as_ref()
        .is_none_or(|s| s.iter().any(|r| *r != SecurityRequirement::default()));
    if authenticated {
        out.push((401, "No API key, or an unknown one"));
        if !matches!(method, HttpMethod::Get) || super::auth::is_admin_only(path) {
            out.push((
                403,
                "The key's role may not do this (viewer keys only read; only admin keys see keys)",
            ));
        }
        if !matches!(method, HttpMethod::Get) {
            out.push((
                503,
                "The database cannot write (disk full, read-only, I/O): `storage_unavailable`, nothing changed",
            ));
        }
    }
    if op.request_body.is_some() {
        out.push((400, "Malformed JSON, or the body could not be read"));
        out.push((413, "The body is larger than the limit"));
        out.push((415, "The body is not `application/json`"));
        out.push((422, "A field breaks a rule; `error.field` names it"));
    }
    let params = op.parameters.as_deref().unwrap_or_default();
    let has_query = params
        .iter()
        .any(|p| matches!(p, RefOr::T(p) if p.parameter_in == ParameterIn::Query));
    if path.contains('{') {
        out.push((404, "The resource in the path does not exist"));
        out.push((
            422,
            "A path parameter breaks a rule; `error.field` names it",
        ));
    }
    if has_query {
        out.push((400, "A query parameter could not be parsed"));
        out.push((
            422,
            "A query parameter breaks a rule; `error.field` names it",
        ));
    }
    out
}

fn add_errors(path: &str, method: HttpMethod, op: &mut Operation) {
    for (status, description) in standard_errors(path, &method, op) {
        let key = status.to_string();
        if op.responses.responses.contains_key(&key) {
            continue;
        }
        let content = ContentBuilder::new()
            .schema(Some(Ref::from_schema_name("ErrorBody")))
            .build();
        let response = ResponseBuilder::new()
            .description(description)
            .content("application/json", content)
            .build();
        op.responses.responses.insert(key, RefOr::T(response));
    }
}

#[cfg(test)]
mod tests;
