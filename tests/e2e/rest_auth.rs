//! API keys and roles, and the health endpoints.

use reqwest::{Method, StatusCode};
use serde_json::json;

use crate::harness::{ADMIN_KEY, spawn_app};

#[tokio::test]
async fn requests_need_a_key_and_viewers_only_read() {
    let app = spawn_app().await;
    let (status, body) = app.call(Method::GET, "/v1/maps", None, None).await;
    assert_eq!(status, StatusCode::UNAUTHORIZED, "{body}");
    assert_eq!(body["error"]["code"], "unauthorized");
    let (status, _) = app
        .call(Method::GET, "/v1/maps", Some("ak_wrong"), None)
        .await;
    assert_eq!(status, StatusCode::UNAUTHORIZED);

    let (status, created) = app
        .post("/v1/keys", &json!({ "id": "dashboard", "role": "viewer" }))
        .await;
    assert_eq!(status, StatusCode::CREATED, "{created}");
    let viewer = created["key"].as_str().unwrap().to_owned();
    assert!(viewer.starts_with("ak_"));

    let (status, _) = app.call(Method::GET, "/v1/maps", Some(&viewer), None).await;
    assert_eq!(status, StatusCode::OK, "viewers read");
    let map = json!({ "id": "m", "name": "M", "palette": ["red"], "landmarks": [] });
    let (status, body) = app
        .call(Method::POST, "/v1/maps", Some(&viewer), Some(&map))
        .await;
    assert_eq!(status, StatusCode::FORBIDDEN, "{body}");
    let (status, _) = app
        .call(Method::POST, "/v1/maps", Some(ADMIN_KEY), Some(&map))
        .await;
    assert_eq!(status, StatusCode::CREATED, "admins change");

    let (status, body) = app.call(Method::GET, "/v1/keys", Some(&viewer), None).await;
    assert_eq!(
        status,
        StatusCode::FORBIDDEN,
        "only admins see the keys: {body}"
    );
    let (_, keys) = app.get("/v1/keys").await;
    let listed = keys["keys"].to_string();
    assert!(
        listed.contains("dashboard") && !listed.contains(&viewer),
        "keys are listed without secrets"
    );
    let (status, _) = app.delete("/v1/keys/admin").await;
    assert_eq!(status, StatusCode::CONFLICT, "the last admin key stays");
    let (status, _) = app.delete("/v1/keys/dashboard").await;
    assert_eq!(status, StatusCode::NO_CONTENT);
    let (status, _) = app.call(Method::GET, "/v1/maps", Some(&viewer), None).await;
    assert_eq!(
        status,
        StatusCode::UNAUTHORIZED,
        "a deleted key stops working at once"
    );
    app.stop().await;
}

#[tokio::test]
async fn health_and_readiness_need_no_key() {
    let app = spawn_app().await;
    let (status, body) = app.call(Method::GET, "/healthz", None, None).await;
    assert_eq!((status, body), (StatusCode::OK, json!("ok")));
    let (status, body) = app.call(Method::GET, "/readyz", None, None).await;
    assert_eq!((status, body), (StatusCode::OK, json!("ready")));
    app.stop().await;
}

#[tokio::test]
async fn oversize_and_non_json_bodies_are_refused_in_the_error_format() {
    let app = spawn_app().await;
    let big = format!(
        "{{\"id\": \"m\", \"name\": \"{}\"}}",
        "n".repeat(9 * 1024 * 1024)
    );
    let res = app
        .client
        .post(format!("{}/v1/maps", app.base))
        .bearer_auth(ADMIN_KEY)
        .header("content-type", "application/json")
        .body(big)
        .send()
        .await
        .unwrap();
    assert_eq!(res.status(), reqwest::StatusCode::PAYLOAD_TOO_LARGE);
    let body: serde_json::Value = res.json().await.unwrap();
    assert_eq!(body["error"]["code"], "payload_too_large");
    let res = app
        .client
        .post(format!("{}/v1/maps", app.base))
        .bearer_auth(ADMIN_KEY)
        .body("{}")
        .send()
        .await
        .unwrap();
    assert_eq!(res.status(), reqwest::StatusCode::UNSUPPORTED_MEDIA_TYPE);
    app.stop().await;
}

/// The router's own refusals use the one error shape: an unknown route, a method the route does
/// not take, a path that is not UTF-8.
#[tokio::test]
async fn router_refusals_answer_in_the_error_format() {
    let app = crate::harness::spawn_app().await;
    for (method, path, status, code) in [
        (reqwest::Method::GET, "/v1/no-such-thing", 404, "not_found"),
        (reqwest::Method::GET, "/nowhere", 404, "not_found"),
        (
            reqwest::Method::PATCH,
            "/v1/maps",
            405,
            "method_not_allowed",
        ),
        (reqwest::Method::GET, "/v1/robots/%FF", 400, "bad_request"),
    ] {
        let r = reqwest::Client::new()
            .request(method.clone(), format!("{}{path}", app.base))
            .bearer_auth(crate::harness::ADMIN_KEY)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), status, "{method} {path}");
        if status == 405 {
            assert!(r.headers().contains_key("allow"), "405 keeps Allow");
        }
        let body: serde_json::Value = r
            .json()
            .await
            .unwrap_or_else(|e| panic!("{method} {path}: {e}"));
        assert_eq!(body["error"]["code"], code, "{method} {path}: {body}");
        assert!(
            body["error"]["message"]
                .as_str()
                .is_some_and(|m| !m.is_empty()),
            "{body}"
        );
    }
    app.stop().await;
}
