//! The OpenAPI document against the real server: it is what `/openapi.json` serves, it validates
//! as OpenAPI 3.1, Swagger UI at `/docs` comes from the binary, and a property-based run of the
//! API against its own spec (schemathesis) finds no 5xx and no answer outside the schema.

use std::path::{Path, PathBuf};

use reqwest::StatusCode;
use serde_json::{Value, json};

use crate::harness::{ADMIN_KEY, TestApp, spawn_app};
use crate::services::python;

/// Runs `python -m MODULE ARGS…` in `dir` (where schemathesis keeps its caches); panics with its
/// output unless it succeeds.
fn run_python(dir: &Path, module: &str, args: &[&str]) -> String {
    let mut all = vec!["-m", module];
    all.extend_from_slice(args);
    let out = python(&all, "", Some(dir));
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "{module} failed:\n{text}");
    text
}

#[tokio::test]
async fn the_served_document_is_the_generated_one_and_validates_as_openapi_3_1() {
    let app = spawn_app().await;
    let res = app
        .client
        .get(format!("{}/openapi.json", app.base))
        .send()
        .await
        .unwrap();
    assert_eq!(res.status(), StatusCode::OK);
    let served: Value = res.json().await.unwrap();
    let generated = serde_json::to_value(asterism_server::http::openapi()).unwrap();
    assert_eq!(served, generated);
    assert_eq!(served["openapi"], "3.1.0");

    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("openapi.json");
    std::fs::write(&file, serde_json::to_vec(&served).unwrap()).unwrap();
    let file = file.to_str().unwrap().to_owned();
    let cwd = dir.path().to_owned();
    let out = tokio::task::spawn_blocking(move || {
        run_python(&cwd, "openapi_spec_validator", &["--schema", "3.1", &file])
    })
    .await
    .unwrap();
    assert!(out.contains("OK"), "{out}");
    app.stop().await;
}

#[tokio::test]
async fn swagger_ui_is_served_from_the_binary() {
    let app = spawn_app().await;
    let get = |path: &str| app.client.get(format!("{}{path}", app.base)).send();
    let page = get("/docs/").await.unwrap();
    assert_eq!(page.status(), StatusCode::OK);
    let html = page.text().await.unwrap();
    assert!(html.contains("swagger-ui"), "{html}");
    assert!(
        !html.contains("https://"),
        "the page loads nothing from elsewhere: {html}"
    );
    let init = get("/docs/swagger-initializer.js").await.unwrap();
    assert_eq!(init.status(), StatusCode::OK);
    assert!(init.text().await.unwrap().contains("/openapi.json"));
    for asset in ["/docs/swagger-ui-bundle.js", "/docs/swagger-ui.css"] {
        let res = get(asset).await.unwrap();
        assert_eq!(res.status(), StatusCode::OK, "{asset}");
        assert!(res.bytes().await.unwrap().len() > 10_000, "{asset}");
    }
    app.stop().await;
}

#[tokio::test]
async fn a_uri_over_the_limit_is_a_json_414() {
    let app = spawn_app().await;
    let long = format!("/v1/maps?x={}", "a".repeat(9000));
    let (status, body) = app.get(&long).await;
    assert_eq!(status, StatusCode::URI_TOO_LONG);
    assert_eq!(body["error"]["code"], "uri_too_long", "{body}");
    app.stop().await;
}

/// One resource of every kind, all named `site`, so generated requests that use the id the
/// dictionary offers reach a resource that exists.
async fn seed(app: &TestApp) {
    let map = app.create_demo_map("site").await;
    app.register("site", "site").await;
    let landmark = &map.landmarks[0].id;
    let place = json!({ "id": "site", "name": "Site", "landmarks": [landmark] });
    let (status, body) = app.post("/v1/maps/site/places", &place).await;
    assert_eq!(status, StatusCode::CREATED, "{body}");
    let descriptors: Vec<Vec<f32>> = (0..32)
        .map(|i| (0..4).map(|d| ((i * 7 + d * 3) % 11) as f32).collect())
        .collect();
    let vocab = json!({ "id": "site", "descriptors": descriptors, "branching": 2, "depth": 2 });
    let (status, body) = app.post("/v1/vocabularies", &vocab).await;
    assert_eq!(status, StatusCode::CREATED, "{body}");
    let (_, v) = app.get("/v1/vocabularies/site").await;
    let leaf = v["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .position(|n| n["children"].as_array().unwrap().is_empty())
        .unwrap();
    let samples = json!({ "vocabulary_id": "site", "samples": [{ leaf.to_string(): 3 }] });
    let (status, body) = app
        .post("/v1/maps/site/places/site/samples", &samples)
        .await;
    assert_eq!(status, StatusCode::CREATED, "{body}");
    let (status, body) = app
        .post("/v1/keys", &json!({ "id": "site", "role": "viewer" }))
        .await;
    assert_eq!(status, StatusCode::CREATED, "{body}");
}

/// The schemathesis configuration: the seeded ids offered for every path parameter half the time.
fn config(dir: &Path, landmark: &str) -> PathBuf {
    let file = dir.join("schemathesis.toml");
    let text = format!(
        r#"[dictionaries.ids]
values = ["site", "{landmark}"]

[parameters]
"path.id" = {{ dictionary = "ids", probability = 0.5 }}
"path.map" = {{ dictionary = "ids", probability = 0.5 }}
"path.landmark_id" = {{ dictionary = "ids", probability = 0.5 }}
"query.vocabulary" = {{ dictionary = "ids", probability = 0.5 }}
"#
    );
    std::fs::write(&file, text).unwrap();
    file
}

#[tokio::test]
async fn the_api_keeps_to_its_own_spec_under_property_based_testing() {
    let app = spawn_app().await;
    seed(&app).await;
    let dir = tempfile::tempdir().unwrap();
    let config = config(dir.path(), "scl-00");
    let url = format!("{}/openapi.json", app.base);
    let args: Vec<String> = vec![
        "--config-file".into(),
        config.to_str().unwrap().into(),
        "run".into(),
        url,
        "-H".into(),
        format!("Authorization: Bearer {ADMIN_KEY}"),
        "--checks".into(),
        "not_a_server_error,status_code_conformance,content_type_conformance,\
         response_schema_conformance,response_headers_conformance"
            .into(),
        // The streams never end: their behaviour has tests of its own.
        "--exclude-path-regex".into(),
        "^/v1/poses/".into(),
        "--max-examples".into(),
        "25".into(),
        "--seed".into(),
        "5050".into(),
        "--workers".into(),
        "1".into(),
        "--no-color".into(),
        // No example database left in the working directory.
        "--generation-database".into(),
        "none".into(),
    ];
    let cwd = dir.path().to_owned();
    let out = tokio::task::spawn_blocking(move || {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        run_python(&cwd, "schemathesis.cli", &args)
    })
    .await
    .unwrap();
    assert!(out.contains(" passed"), "{out}");
    app.stop().await;
}
