//! Places over REST against a real server and SQLite file: CRUD and validation, adjacency, a
//! vocabulary trained from descriptors and downloaded in the edge's format, training samples,
//! recognition with a calibrated threshold, model statistics, export and import; binary descriptors
//! and their Hamming vocabulary.

use reqwest::StatusCode;
use serde_json::{Value, json};

use crate::harness::spawn_app;

/// Descriptors in four tight clusters (24 values each), so a branching-4, depth-1 vocabulary has
/// one leaf per cluster.
fn descriptors() -> Vec<Vec<f32>> {
    (0..80)
        .map(|i| {
            let c = i % 4;
            (0..24)
                .map(|d| if d == c { 1.0 } else { 0.0 } + 0.001 * ((i * 7 + d) % 5) as f32)
                .collect()
        })
        .collect()
}

fn field_of(status: StatusCode, body: &Value) -> String {
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{body}");
    body["error"]["field"]
        .as_str()
        .expect("field named")
        .to_owned()
}

/// Creates the three rooms the places tests train on map `map`: `robot-lab` (Robot Lab),
/// `north-lab` (North Lab) and `lobby` (Lobby).
pub(crate) async fn create_rooms(app: &crate::harness::TestApp, map: &str) {
    for (id, name) in [
        ("robot-lab", "Robot Lab"),
        ("north-lab", "North Lab"),
        ("lobby", "Lobby"),
    ] {
        let (s, b) = app
            .post(
                &format!("/v1/maps/{map}/places"),
                &json!({"id": id, "name": name}),
            )
            .await;
        assert_eq!(s, StatusCode::CREATED, "{b}");
    }
}

/// Trains vocabulary `v1` on [`descriptors`] and records two samples per room of `map`: room `c`
/// sees mostly word `c`, every room a little of word 3. Returns the cluster → leaf-word table.
pub(crate) async fn train_rooms(
    app: &crate::harness::TestApp,
    map: &str,
    rooms: &[&str],
) -> [u32; 4] {
    let body = json!({"id": "v1", "descriptors": descriptors(), "branching": 4, "depth": 1});
    let (s, b) = app.post("/v1/vocabularies", &body).await;
    assert_eq!(s, StatusCode::CREATED, "{b}");
    let (_, doc) = app.get("/v1/vocabularies/v1").await;
    let edge = asterism_edge::vision::words::load_vocabulary(&doc.to_string()).unwrap();
    let words = std::array::from_fn(|c| {
        let mut d = [0f32; 24];
        d[c] = 1.0;
        edge.quantize(&d)
    });
    for (c, room) in rooms.iter().enumerate() {
        let s = json!({ words[c].to_string(): 5, words[3].to_string(): 1 });
        let body = json!({"vocabulary_id": "v1", "samples": [s.clone(), s]});
        let (st, b) = app
            .post(&format!("/v1/maps/{map}/places/{room}/samples"), &body)
            .await;
        assert_eq!(st, StatusCode::CREATED, "{b}");
    }
    words
}

#[tokio::test]
async fn places_are_trained_recognized_exported_and_imported() {
    let app = spawn_app().await;
    app.create_demo_map("lab").await;
    // Places: CRUD and validation.
    create_rooms(&app, "lab").await;
    let (s, b) = app
        .post("/v1/maps/lab/places", &json!({"id": "lobby", "name": "x"}))
        .await;
    assert_eq!(s, StatusCode::CONFLICT, "{b}");
    let (s, b) = app
        .post(
            "/v1/maps/lab/places",
            &json!({"id": "attic", "name": "A", "landmarks": ["nope"]}),
        )
        .await;
    assert_eq!(field_of(s, &b), "landmarks[0]");
    let (s, b) = app
        .post(
            "/v1/maps/lab/places",
            &json!({"id": "attic", "name": "A", "region": [[0, 0], [1, 1]]}),
        )
        .await;
    assert_eq!(field_of(s, &b), "region");
    let (s, b) = app
        .put(
            "/v1/maps/lab/places/adjacency",
            &json!({"edges": [["robot-lab", "north-lab"], ["north-lab", "lobby"]]}),
        )
        .await;
    assert_eq!(s, StatusCode::OK, "{b}");
    assert_eq!(b["edges"].as_array().unwrap().len(), 2);
    let (s, b) = app
        .put(
            "/v1/maps/lab/places/adjacency",
            &json!({"edges": [["lobby", "attic"]]}),
        )
        .await;
    assert_eq!(field_of(s, &b), "edges[0][1]");

    // Asking before the vocabulary exists is refused (and remembered until it is created).
    let q = json!({"vocabulary_id": "v1", "counts": {"1": 1}});
    let (s, b) = app.post("/v1/maps/lab/places/recognize", &q).await;
    assert_eq!(field_of(s, &b), "vocabulary_id");
    // A vocabulary trained on the server is what the edge can load.
    let (s, b) = app
        .post(
            "/v1/vocabularies",
            &json!({"id": "v1", "descriptors": descriptors(), "branching": 4, "depth": 1}),
        )
        .await;
    assert_eq!(s, StatusCode::CREATED, "{b}");
    assert_eq!(b["leaves"], 4);
    let (s, doc) = app.get("/v1/vocabularies/v1").await;
    assert_eq!(s, StatusCode::OK);
    let edge =
        asterism_edge::vision::words::load_vocabulary(&doc.to_string()).expect("the edge's format");
    let words: Vec<u32> = (0..4)
        .map(|c| {
            let mut d = [0f32; 24];
            d[c] = 1.0;
            edge.quantize(&d)
        })
        .collect();
    let (s, b) = app
        .post(
            "/v1/vocabularies",
            &json!({"id": "v2", "descriptors": [[1.0, f32::NAN]]}),
        )
        .await;
    assert_eq!(field_of(s, &b), "descriptors[0][1]", "NaN arrives as null");
    let (s, b) = app
        .post(
            "/v1/vocabularies",
            &json!({"id": "v2", "descriptors": [[1.0, 2.0], [1.0]]}),
        )
        .await;
    assert_eq!(field_of(s, &b), "descriptors[1]");

    // Samples: each room sees mostly "its" word.
    let sample = |main: u32, other: u32| json!({ main.to_string(): 5, other.to_string(): 1 });
    let rooms = [
        ("robot-lab", words[0], words[3]),
        ("north-lab", words[1], words[3]),
        ("lobby", words[2], words[3]),
    ];
    for (room, main, other) in rooms {
        let body =
            json!({"vocabulary_id": "v1", "samples": [sample(main, other), sample(main, other)]});
        let (s, b) = app
            .post(&format!("/v1/maps/lab/places/{room}/samples"), &body)
            .await;
        assert_eq!(s, StatusCode::CREATED, "{b}");
    }
    let (s, b) = app
        .post(
            "/v1/maps/lab/places/lobby/samples",
            &json!({"vocabulary_id": "v1", "samples": [{"0": 1}]}),
        )
        .await;
    assert_eq!(
        field_of(s, &b),
        "samples[0].0",
        "the root is not a leaf word"
    );

    // Recognition, leaf and hierarchical; an observation of nothing known is rejected.
    for scoring in ["leaf", "hierarchical", "l1"] {
        let q = json!({"vocabulary_id": "v1", "counts": sample(words[1], words[3]), "scoring": scoring});
        let (s, b) = app.post("/v1/maps/lab/places/recognize", &q).await;
        assert_eq!(s, StatusCode::OK, "{b}");
        assert_eq!(b["place"], "north-lab", "{scoring}: {b}");
        assert_eq!(b["name"], "North Lab");
        assert_eq!(b["unknown"], false);
        assert!(b["runner_up"]["score"].as_f64().unwrap() < b["score"].as_f64().unwrap());
    }
    let q = json!({"vocabulary_id": "v1", "counts": { words[3].to_string(): 3 }});
    let (_, b) = app.post("/v1/maps/lab/places/recognize", &q).await;
    assert_eq!(
        b["unknown"], true,
        "a word every place shares says nothing: {b}"
    );
    let (_, stats) = app.get("/v1/maps/lab/places/model?vocabulary=v1").await;
    assert_eq!(stats["stats"]["places"], 3, "{stats}");
    assert!(
        stats["thresholds"]["leaf"].as_f64().unwrap() > 0.0,
        "{stats}"
    );

    // Export, wipe, import: the same answers.
    let (s, export) = app.get("/v1/maps/lab/places/export").await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(export["samples"].as_array().unwrap().len(), 6);
    for room in ["robot-lab", "north-lab", "lobby"] {
        let (s, _) = app.delete(&format!("/v1/maps/lab/places/{room}")).await;
        assert_eq!(s, StatusCode::NO_CONTENT);
    }
    let (s, b) = app
        .post(
            "/v1/maps/lab/places/recognize",
            &json!({"vocabulary_id": "v1", "counts": sample(words[1], words[3])}),
        )
        .await;
    assert_eq!(s, StatusCode::CONFLICT, "no samples left: {b}");
    let mut bad = export.clone();
    bad["adjacency"] = json!([["lobby", "lobby"]]);
    let (s, b) = app.post("/v1/maps/lab/places/import", &bad).await;
    assert_eq!(field_of(s, &b), "adjacency[0]");
    let mut twice = export.clone();
    let first = twice["places"][0].clone();
    twice["places"].as_array_mut().unwrap().push(first);
    let (s, b) = app.post("/v1/maps/lab/places/import", &twice).await;
    let last = export["places"].as_array().unwrap().len();
    assert_eq!(field_of(s, &b), format!("places[{last}].id"));
    let empty = json!({"places": [], "adjacency": [], "samples": []});
    let (s, b) = app.post("/v1/maps/no-such-map/places/import", &empty).await;
    assert_eq!(s, StatusCode::NOT_FOUND, "{b}");
    let (s, b) = app.post("/v1/maps/%C3%97x/places/import", &empty).await;
    assert_eq!(field_of(s, &b), "map");
    let (s, b) = app.post("/v1/maps/lab/places/import", &export).await;
    assert_eq!(s, StatusCode::OK, "{b}");
    let (_, b) = app
        .post(
            "/v1/maps/lab/places/recognize",
            &json!({"vocabulary_id": "v1", "counts": sample(words[2], words[3])}),
        )
        .await;
    assert_eq!(b["place"], "lobby", "{b}");
    let (_, edges) = app.get("/v1/maps/lab/places/adjacency").await;
    assert_eq!(edges["edges"].as_array().unwrap().len(), 2);
    app.stop().await;
}

/// Binary descriptors train a k-majority vocabulary over REST: hex strings in, a `hamming` tree
/// out that the edge loads; bad hex, mixed kinds and uneven lengths are refused by index.
#[tokio::test]
async fn binary_descriptors_train_a_hamming_vocabulary() {
    let app = spawn_app().await;
    let hex = |b: u8| format!("{b:02x}").repeat(32);
    let rows: Vec<String> = [0x00, 0x01, 0x80, 0xff, 0xfe, 0x7f].map(hex).to_vec();
    let body = json!({"id": "vb", "descriptors": rows, "branching": 2, "depth": 1});
    let (s, b) = app.post("/v1/vocabularies", &body).await;
    assert_eq!(s, StatusCode::CREATED, "{b}");
    assert_eq!(
        (
            b["metric"].as_str(),
            b["dim"].as_u64(),
            b["leaves"].as_u64()
        ),
        (Some("hamming"), Some(256), Some(2))
    );
    let (_, doc) = app.get("/v1/vocabularies/vb").await;
    let edge = asterism_edge::vision::words::load_vocabulary(&doc.to_string()).unwrap();
    // The near-zero strings and the near-one strings fall in different words.
    let word = |b: u8| edge.quantize_bits(&[b; 32]);
    assert_eq!(word(0x00), word(0x01));
    assert_eq!(word(0xff), word(0xfe));
    assert_ne!(word(0x00), word(0xff));
    for (descriptors, field) in [
        (json!(["00ff", "0g0f"]), "descriptors[1]"),
        (json!(["00ff", [1.0, 2.0]]), "descriptors[1]"),
        (json!([[1.0, 2.0], "00ff"]), "descriptors[1]"),
        (json!(["00ff", "00"]), "descriptors[1]"),
        (json!([""]), "descriptors[0]"),
        (json!([7]), "descriptors[0]"),
    ] {
        let (s, b) = app
            .post(
                "/v1/vocabularies",
                &json!({"id": "vx", "descriptors": descriptors}),
            )
            .await;
        assert_eq!(field_of(s, &b), field, "{descriptors}: {b}");
    }
    app.stop().await;
}
