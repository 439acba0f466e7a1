//! Maps over REST: CRUD, landmark edits, import/export, validation.

use reqwest::StatusCode;
use serde_json::{Value, json};

use crate::harness::spawn_app;

fn small_map(id: &str) -> Value {
    json!({
        "id": id,
        "name": "Lab, 2nd floor",
        "palette": ["red", "green", "blue"],
        "max_led_spread_m": 0.5,
        "landmarks": [
            { "id": "scl-01", "leds": [
                { "colour": "red", "x": 1.0, "y": 1.0, "z": 2.8 },
                { "colour": "green", "x": 1.2, "y": 1.0, "z": 2.8 } ] },
            { "id": "scl-02", "leds": [
                { "colour": "blue", "x": 4.0, "y": 1.0, "z": 3.1 },
                { "colour": "red", "x": 4.0, "y": 1.25, "z": 3.1 } ] }
        ]
    })
}

/// The first validation error's field, asserting the 422 shape.
fn field_of(status: StatusCode, body: &Value) -> String {
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{body}");
    assert_eq!(body["error"]["code"], "validation_failed");
    body["error"]["field"]
        .as_str()
        .expect("field named")
        .to_owned()
}

#[tokio::test]
async fn maps_are_created_listed_exported_replaced_and_deleted() {
    let app = spawn_app().await;
    let doc = small_map("lab-2f");
    let (status, body) = app.post("/v1/maps", &doc).await;
    assert_eq!(status, StatusCode::CREATED, "{body}");
    assert_eq!(body["version"], 1);
    assert_eq!(body["warnings"], json!([]));

    let (status, exported) = app.get("/v1/maps/lab-2f").await;
    assert_eq!(status, StatusCode::OK);
    assert_eq!(exported, doc, "export gives back the imported document");

    let (_, list) = app.get("/v1/maps").await;
    assert_eq!(
        list["maps"],
        json!([{ "id": "lab-2f", "name": "Lab, 2nd floor", "landmarks": 2, "version": 1 }])
    );

    let (status, _) = app.post("/v1/maps", &doc).await;
    assert_eq!(status, StatusCode::CONFLICT, "the id is taken");

    let mut replaced = doc.clone();
    replaced["name"] = json!("Lab (rewired)");
    replaced["landmarks"].as_array_mut().unwrap().pop();
    // The map's own survey error is kept with it (and replaced with it).
    replaced["survey_sigma_m"] = json!(0.004);
    let (status, body) = app.put("/v1/maps/lab-2f", &replaced).await;
    assert_eq!(status, StatusCode::OK, "{body}");
    assert_eq!(body["version"], 2);
    let (_, exported) = app.get("/v1/maps/lab-2f").await;
    assert_eq!(exported, replaced);

    let (status, body) = app.put("/v1/maps/other", &replaced).await;
    assert_eq!(field_of(status, &body), "id", "body id must match the path");

    let (status, _) = app.delete("/v1/maps/lab-2f").await;
    assert_eq!(status, StatusCode::NO_CONTENT);
    let (status, body) = app.get("/v1/maps/lab-2f").await;
    assert_eq!(status, StatusCode::NOT_FOUND);
    assert_eq!(body["error"]["code"], "not_found");
    app.stop().await;
}

#[tokio::test]
async fn single_landmarks_are_added_updated_and_deleted() {
    let app = spawn_app().await;
    app.post("/v1/maps", &small_map("lab")).await;
    let new = json!({ "id": "scl-03", "leds": [
        { "colour": "green", "x": 7.0, "y": 1.0, "z": 2.8 },
        { "colour": "blue", "x": 7.0, "y": 1.2, "z": 2.8 } ] });
    let (status, body) = app.post("/v1/maps/lab/landmarks", &new).await;
    assert_eq!(status, StatusCode::CREATED, "{body}");
    assert_eq!(body["version"], 2);
    let (status, _) = app.post("/v1/maps/lab/landmarks", &new).await;
    assert_eq!(status, StatusCode::CONFLICT);

    let mut moved = new.clone();
    moved["leds"][0]["x"] = json!(7.05);
    let (status, body) = app.put("/v1/maps/lab/landmarks/scl-03", &moved).await;
    assert_eq!(status, StatusCode::OK, "{body}");
    let (_, doc) = app.get("/v1/maps/lab").await;
    assert_eq!(doc["landmarks"][2], moved);

    let (status, body) = app.put("/v1/maps/lab/landmarks/scl-09", &moved).await;
    assert_eq!(field_of(status, &body), "id");
    let (status, body) = app
        .post(
            "/v1/maps/lab/landmarks",
            &json!({ "id": "scl-04", "leds": [
        { "colour": "purple", "x": 9.0, "y": 1.0, "z": 2.8 },
        { "colour": "red", "x": 9.0, "y": 1.2, "z": 2.8 } ] }),
        )
        .await;
    assert_eq!(field_of(status, &body), "leds[0].colour");

    let (status, _) = app.delete("/v1/maps/lab/landmarks/scl-03").await;
    assert_eq!(status, StatusCode::NO_CONTENT);
    let (status, _) = app.delete("/v1/maps/lab/landmarks/scl-03").await;
    assert_eq!(status, StatusCode::NOT_FOUND);
    let (_, doc) = app.get("/v1/maps/lab").await;
    assert_eq!(doc["landmarks"].as_array().unwrap().len(), 2);
    app.stop().await;
}

/// A change that breaks one rule of a map document.
type Mutation = Box<dyn Fn(&mut Value)>;

#[tokio::test]
async fn invalid_maps_are_refused_with_the_field_and_the_rule() {
    let app = spawn_app().await;
    let cases: Vec<(&str, Mutation)> = vec![
        (
            "landmarks[0].leds",
            Box::new(|m| {
                m["landmarks"][0]["leds"].as_array_mut().unwrap().pop();
            }),
        ),
        (
            "landmarks[1].leds[0].z",
            Box::new(|m| m["landmarks"][1]["leds"][0]["z"] = json!(-1.0)),
        ),
        (
            "landmarks[0].leds[1].x",
            Box::new(|m| m["landmarks"][0]["leds"][1]["x"] = json!(1e300 * 10.0)),
        ),
        (
            "landmarks[0].leds",
            Box::new(|m| m["landmarks"][0]["leds"][1]["x"] = json!(2.0)),
        ),
        (
            "landmarks[1].leds[1].colour",
            Box::new(|m| m["landmarks"][1]["leds"][1]["colour"] = json!("magenta")),
        ),
        (
            "landmarks[1].id",
            Box::new(|m| m["landmarks"][1]["id"] = json!("scl-01")),
        ),
        ("id", Box::new(|m| m["id"] = json!("lab/2f"))),
        (
            "id",
            Box::new(|m| m["id"] = json!("x'; DROP TABLE maps; --")),
        ),
        ("palette[1]", Box::new(|m| m["palette"][1] = json!("red"))),
        (
            "max_led_spread_m",
            Box::new(|m| m["max_led_spread_m"] = json!(0)),
        ),
        (
            "survey_sigma_m",
            Box::new(|m| m["survey_sigma_m"] = json!(2.0)),
        ),
        (
            "landmarks[0].leds[0].x",
            Box::new(|m| m["landmarks"][0]["leds"][0]["x"] = json!("one")),
        ),
        (
            "landmarks[0].leds[0]",
            Box::new(|m| m["landmarks"][0]["leds"][0]["brightness"] = json!(3)),
        ),
        ("name", Box::new(|m| m["name"] = json!(""))),
    ];
    for (field, mutate) in cases {
        let mut doc = small_map("bad");
        mutate(&mut doc);
        let (status, body) = app.post("/v1/maps", &doc).await;
        let got = field_of(status, &body);
        assert!(
            got.starts_with(field),
            "expected field {field}, got {got}: {body}"
        );
        assert!(!body["error"]["message"].as_str().unwrap().is_empty());
    }
    let (_, list) = app.get("/v1/maps").await;
    assert_eq!(list["maps"], json!([]), "nothing invalid was stored");

    let (status, body) = app.post_raw("/v1/maps", "{\"id\": \"lab\", ").await;
    assert_eq!(status, StatusCode::BAD_REQUEST, "{body}");
    assert_eq!(body["error"]["code"], "malformed_request");
    app.stop().await;
}

#[tokio::test]
async fn shared_signatures_are_stored_with_a_warning_and_names_keep_sql_metacharacters() {
    let app = spawn_app().await;
    let mut doc = small_map("lab");
    doc["name"] = json!("Robert'); DROP TABLE maps;-- \"quoted\"");
    doc["landmarks"]
        .as_array_mut()
        .unwrap()
        .push(json!({ "id": "scl-09", "leds": [
        { "colour": "green", "x": 9.0, "y": 1.0, "z": 2.8 },
        { "colour": "red", "x": 9.3, "y": 1.0, "z": 2.8 } ] }));
    let (status, body) = app.post("/v1/maps", &doc).await;
    assert_eq!(status, StatusCode::CREATED, "{body}");
    assert_eq!(body["warnings"][0]["field"], "landmarks[2]");
    assert!(
        body["warnings"][0]["message"]
            .as_str()
            .unwrap()
            .contains("scl-01")
    );
    let (_, exported) = app.get("/v1/maps/lab").await;
    assert_eq!(exported["name"], doc["name"]);
    let (_, list) = app.get("/v1/maps").await;
    assert_eq!(list["maps"].as_array().unwrap().len(), 1);
    app.stop().await;
}

#[tokio::test]
async fn a_map_in_use_cannot_be_deleted() {
    let app = spawn_app().await;
    app.post("/v1/maps", &small_map("lab")).await;
    app.register("rb-1", "lab").await;
    let (status, body) = app.delete("/v1/maps/lab").await;
    assert_eq!(status, StatusCode::CONFLICT, "{body}");
    assert!(body["error"]["message"].as_str().unwrap().contains("rb-1"));
    app.stop().await;
}
