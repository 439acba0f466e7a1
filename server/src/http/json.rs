//! A JSON body extractor whose errors use the API's error format: malformed
//! JSON is a 400, a body of the wrong shape a 422 naming the field.

use axum::body::Bytes;
use axum::extract::{FromRequest, Request};
use axum::http::header;
use serde::de::DeserializeOwned;

use crate::error::ApiError;

/// A JSON request body of type `T`.
#[derive(Debug, Clone)]
pub struct ApiJson<T>(pub T);

impl<S, T> FromRequest<S> for ApiJson<T>
where
    T: DeserializeOwned,
    S: Send + Sync,
{
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        let is_json = req
            .headers()
            .get(header::CONTENT_TYPE)
            .and_then(|v| v.to_str().ok())
            .is_some_and(is_json_media_type);
        if !is_json {
            return Err(ApiError::UnsupportedMediaType(
                "expected a body with `Content-Type: application/json`".into(),
            ));
        }
        let bytes = Bytes::from_request(req, state).await.map_err(|e| {
            if e.status() == axum::http::StatusCode::PAYLOAD_TOO_LARGE {
                ApiError::PayloadTooLarge(format!("the body is larger than the limit: {e}"))
            } else {
                ApiError::BadRequest(format!("could not read the body: {e}"))
            }
        })?;
        parse(&bytes).map(ApiJson)
    }
}

/// Whether a `Content-Type` value is JSON: the media type (before any `;` parameters, case
/// insensitive) is `application/json` or `application/<subtype>+json` — not merely a value that
/// starts with those letters (`application/jsonpx`).
fn is_json_media_type(value: &str) -> bool {
    let essence = value
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_ascii_lowercase();
    essence == "application/json"
        || essence
            .strip_prefix("application/")
            .is_some_and(|sub| sub.len() > 5 && sub.ends_with("+json"))
}

/// Parses a JSON body, naming the field of a shape error.
pub fn parse<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, ApiError> {
    let mut de = serde_json::Deserializer::from_slice(bytes);
    let value = serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        // serde_json reports some type errors of valid JSON as syntax errors (a number where an
        // enum's string belongs, a map key that is not a number): those name their field too.
        if (inner.is_syntax() || inner.is_eof()) && !is_json(bytes) {
            ApiError::BadRequest(format!("malformed JSON: {inner}"))
        } else {
            let message = shape_message(&inner);
            ApiError::field(field_path(&path, &message), message)
        }
    })?;
    de.end()
        .map_err(|e| ApiError::BadRequest(format!("malformed JSON: {e}")))?;
    Ok(value)
}

/// Whether `bytes` are one well-formed JSON value.
fn is_json(bytes: &[u8]) -> bool {
    serde_json::from_slice::<serde::de::IgnoredAny>(bytes).is_ok()
}

/// A shape error's message, with serde_json's parser wording for the type errors it reports as
/// syntax replaced by what the client got wrong.
fn shape_message(e: &serde_json::Error) -> String {
    let text = e.to_string();
    if text.starts_with("expected ident") || text.starts_with("expected value") {
        "invalid type: expected a string naming one of the allowed values".to_owned()
    } else if text.contains("expected key to be a number") {
        "invalid key: expected a whole number in quotes".to_owned()
    } else {
        text
    }
}

/// The path of the field a shape error is about. serde reports a missing
/// field at the enclosing object, with the name in the message.
fn field_path(path: &str, message: &str) -> String {
    let named = message
        .strip_prefix("missing field `")
        .and_then(|rest| rest.split('`').next());
    match (path, named) {
        (".", Some(name)) => name.to_owned(),
        (".", None) => "body".to_owned(),
        (p, Some(name)) => format!("{p}.{name}"),
        (p, None) => p.to_owned(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_json_media_types_are_json() {
        for yes in [
            "application/json",
            "Application/JSON; charset=utf-8",
            "application/merge-patch+json",
        ] {
            assert!(is_json_media_type(yes), "{yes}");
        }
        for no in [
            "application/jsonpx",
            "application/json5",
            "text/json",
            "application/+json",
            "",
        ] {
            assert!(!is_json_media_type(no), "{no}");
        }
    }

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Outer {
        inner: Vec<Inner>,
    }

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Inner {
        x: f64,
    }

    fn field(body: &str) -> String {
        match parse::<Outer>(body.as_bytes()) {
            Err(ApiError::Validation(e)) => e[0].field.clone(),
            other => panic!("expected a validation error, got {other:?}"),
        }
    }

    #[test]
    fn shape_errors_name_the_field() {
        assert_eq!(field(r#"{"inner": [{"x": 1}, {"x": "a"}]}"#), "inner[1].x");
        assert_eq!(field(r#"{"inner": [{"x": 1}, {}]}"#), "inner[1].x");
        assert_eq!(field(r#"{"inner": [{"x": 1, "y": 2}]}"#), "inner[0].y");
        assert_eq!(field(r#"{}"#), "inner");
        assert_eq!(field(r#"[]"#), "body");
    }

    #[derive(Debug, serde::Deserialize)]
    #[serde(rename_all = "lowercase")]
    enum Colour {
        Red,
    }

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Typed {
        colour: Colour,
        #[serde(default)]
        counts: std::collections::BTreeMap<u32, u32>,
    }

    fn typed_error(body: &str) -> (String, String) {
        match parse::<Typed>(body.as_bytes()) {
            Err(ApiError::Validation(e)) => (e[0].field.clone(), e[0].rule.clone()),
            other => panic!("expected a validation error, got {other:?}"),
        }
    }

    #[test]
    fn type_errors_serde_json_calls_syntax_name_the_field() {
        let (field, message) = typed_error(r#"{"colour": 1}"#);
        assert_eq!(field, "colour");
        assert!(message.contains("one of the allowed values"), "{message}");
        let (field, message) = typed_error(r#"{"colour": "red", "counts": {"abc": 1}}"#);
        assert!(field.starts_with("counts"), "{field}");
        assert!(message.contains("whole number"), "{message}");
        assert!(parse::<Typed>(br#"{"colour": "red", "counts": {"7": 2}}"#).is_ok());
        // Not JSON at all stays a 400.
        assert!(matches!(
            parse::<Typed>(br#"{"colour": red}"#),
            Err(ApiError::BadRequest(_))
        ));
    }

    #[test]
    fn syntax_errors_are_bad_requests() {
        assert!(matches!(
            parse::<Outer>(b"{\"inner\": ["),
            Err(ApiError::BadRequest(_))
        ));
        assert!(matches!(
            parse::<Outer>(b"{\"inner\": []} trailing"),
            Err(ApiError::BadRequest(_))
        ));
    }
}
