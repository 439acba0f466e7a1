//! Places over REST against a real server and SQLite file: CRUD and validation, adjacency, a
//! vocabulary trained from descriptors and downloaded in the edge's format, training samples,
//! recognition with a calibrated threshold, model statistics, export and import.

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
    for (id, name) in [
        ("robot-lab", "Robot Lab"),
        ("north-lab", "North Lab"),
        ("lobby", "Lobby"),
    ] {
        let (s, b) = app
            .post("/v1/maps/lab/places", &json!({"id": id, "name": name}))
            .await;
        assert_eq!(s, StatusCode::CREATED, "{b}");
    }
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

/// Observations carrying visual words get the robot's room back over gRPC and in the REST pose;
/// a jump to a non-adjacent room is flagged as a probable new place, not believed.
#[tokio::test]
async fn streamed_words_give_the_robots_room() {
    let app = spawn_app().await;
    let map = app.create_demo_map("lab").await;
    for (id, name) in [
        ("robot-lab", "Robot Lab"),
        ("north-lab", "North Lab"),
        ("lobby", "Lobby"),
    ] {
        let (s, b) = app
            .post("/v1/maps/lab/places", &json!({"id": id, "name": name}))
            .await;
        assert_eq!(s, StatusCode::CREATED, "{b}");
    }
    app.put(
        "/v1/maps/lab/places/adjacency",
        &json!({"edges": [["robot-lab", "north-lab"]]}),
    )
    .await;
    let words = train_rooms(&app, "lab", &["robot-lab", "north-lab", "lobby"]).await;
    let word = |c: usize| words[c];
    let token = app.register("rb", "lab").await;
    let mut robot = crate::harness::synth_robot(&map, 3);
    let mut link = app.link("rb", &token, &robot).await;
    let mut place_after = |room: usize| {
        let mut o = robot.next_observation();
        o.words = Some(asterism_proto::v1::VisualWords {
            vocabulary_id: "v1".into(),
            word: vec![word(room), word(3)],
            count: vec![4, 1],
        });
        o
    };
    let mut last = None;
    // The current room is the majority of the last five accepted decisions.
    for (k, room) in [0, 0, 1, 1, 1, 2].into_iter().enumerate() {
        link.observe(place_after(room)).await.unwrap();
        let answers = link.answers().await.unwrap();
        last = crate::harness::pose_of(&answers).and_then(|p| p.place);
        let p = last.as_ref().expect("a place with every answer");
        match room {
            0 => assert_eq!(
                (p.id.as_str(), p.name.as_str(), p.status.as_str()),
                ("robot-lab", "Robot Lab", "known")
            ),
            1 => {
                // Adjacent, so believed; the current room once it is the majority (a tie goes to
                // the most recent).
                let current = if k < 3 { "robot-lab" } else { "north-lab" };
                assert_eq!(
                    (p.id.as_str(), p.best.as_str(), p.status.as_str()),
                    (current, "north-lab", "known"),
                    "{p:?}"
                );
            }
            _ => {
                assert_eq!(p.status, "probable_new_place", "{p:?}");
                assert_eq!(
                    (p.best.as_str(), p.id.as_str()),
                    ("lobby", "north-lab"),
                    "not believed yet"
                );
            }
        }
    }
    assert!(last.is_some());
    let (_, pose) = app.get("/v1/robots/rb/pose").await;
    assert_eq!(pose["place"]["id"], "north-lab", "{pose}");
    assert_eq!(pose["place"]["status"], "probable_new_place");
    // Bad words are refused, naming the field.
    let mut o = robot.next_observation();
    o.words = Some(asterism_proto::v1::VisualWords {
        vocabulary_id: "v1".into(),
        word: vec![1, 2],
        count: vec![1],
    });
    link.observe(o).await.unwrap();
    let e = crate::harness::error_of(&link.answers().await.unwrap()).expect("refused");
    assert_eq!(e.field, "words.count");
    app.stop().await;
}

/// Renders `frames` headings at `spot` of the place scenario into `dir` as PNGs.
fn render_panorama(dir: &std::path::Path, spot: [f64; 2], frames: usize, offset: f64) {
    use asterism_edge::sim::pose::Twist;
    use asterism_edge::sim::render::{Frame, Interval, Renderer};
    use asterism_model::Pose2;
    let s = asterism_edge::sim::scenario::Scenario::parse(
        asterism_edge::sim::scenarios::PLACES,
        std::path::Path::new("."),
    )
    .unwrap();
    let camera = asterism_edge::sim::camera::camera_model(&s.camera).unwrap();
    let mut r = Renderer::new(&s, Box::new(camera));
    let mut f = Frame::new(s.camera.width, s.camera.height);
    std::fs::create_dir_all(dir).unwrap();
    for k in 0..frames {
        let theta = offset + std::f64::consts::TAU * k as f64 / frames as f64;
        let pose = Pose2 {
            x: spot[0],
            y: spot[1],
            theta,
        };
        let window = Interval {
            start: 0.0,
            end: s.camera.exposure_s,
        };
        r.render(&pose, &Twist::default(), (0.0, 0.0), window, &[], &mut f)
            .unwrap();
        image::RgbImage::from_raw(f.width, f.height, f.data.clone())
            .unwrap()
            .save(dir.join(format!("frame{k:02}.png")))
            .unwrap();
    }
}

/// The edge's `places` commands on rendered rooms: descriptors train the server's vocabulary,
/// frames recorded at each room become its samples, and other frames are recognized.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rendered_rooms_are_recorded_and_recognized_through_the_edge_commands() {
    use asterism_edge::cli::places;
    let app = spawn_app().await;
    app.create_demo_map("lab").await;
    let dir = tempfile::tempdir().unwrap();
    let rooms = [
        ("robot-lab", [3.0, 3.0], [2.4, 3.6]),
        ("north-lab", [9.0, 3.0], [9.6, 2.4]),
        ("lobby", [15.0, 3.0], [14.4, 3.6]),
    ];
    let mut training = Vec::new();
    for (room, train, test) in rooms {
        render_panorama(&dir.path().join(room), train, 24, 0.0);
        render_panorama(&dir.path().join(format!("{room}-test")), test, 4, 0.4);
        training.extend(places::images_in(&dir.path().join(room)).unwrap());
        let (s, b) = app
            .post("/v1/maps/lab/places", &json!({"id": room, "name": room}))
            .await;
        assert_eq!(s, StatusCode::CREATED, "{b}");
    }
    let features = asterism_edge::vision::words::FeatureKind::default();
    let body = places::descriptors(&training, "rooms", features).unwrap();
    assert!(
        body["descriptors"][0].is_string(),
        "binary descriptors by default"
    );
    // The server's default tree (branching 8, depth 3) over a full panorama per room.
    let (s, b) = app.post("/v1/vocabularies", &body).await;
    assert_eq!(s, StatusCode::CREATED, "{b}");
    let api = asterism_edge::cli::api::Api {
        url: format!("http://{}/v1", app.http),
        key: crate::harness::ADMIN_KEY.into(),
    };
    let path = dir.path().join("rooms.json");
    places::fetch_vocabulary(&api, "rooms", &path)
        .await
        .unwrap();
    let vocab = places::load_vocabulary(&path).unwrap();
    assert!(places::fetch_vocabulary(&api, "nope", &path).await.is_err());
    for (room, _, _) in &rooms[..2] {
        let images = places::images_in(&dir.path().join(room)).unwrap();
        let answer = places::record(&api, "lab", room, &vocab, &images)
            .await
            .unwrap();
        assert_eq!(answer["samples"], 24, "{answer}");
    }
    // The lobby is recorded through a robot's own camera (its edge.toml).
    let config = dir.path().join("edge.toml");
    std::fs::write(
        &config,
        "[server]\nurl = \"http://127.0.0.1:1\"\nrobot_id = \"r\"\n[camera]\nimages = \"lobby\"\n\
         calibration = \"camera.yaml\"\n[odometry]\nmode = \"visual\"\n",
    )
    .unwrap();
    let config = asterism_edge::config::EdgeConfig::load(&config).unwrap();
    let counts = places::camera_word_counts(&config, &vocab, 100, 1).unwrap();
    assert_eq!(counts.len(), 24, "every frame of the folder");
    let answer = places::record_counts(&api, "lab", "lobby", &vocab, &counts)
        .await
        .unwrap();
    assert_eq!(answer["samples"], 24, "{answer}");
    let (mut right, mut total) = (0, 0);
    for (room, _, _) in rooms {
        let images = places::images_in(&dir.path().join(format!("{room}-test"))).unwrap();
        for r in places::recognize(&api, "lab", &vocab, &images, "leaf")
            .await
            .unwrap()
        {
            total += 1;
            right += usize::from(r.result["place"] == room);
        }
    }
    assert!(
        right * 4 >= total * 3,
        "{right} of {total} frames recognized"
    );
    app.stop().await;
}

/// Two rooms whose landmarks reuse the same colour signatures: without words an uninitialized
/// robot cannot tell them apart; its recognized room locates it, and after it is carried to the
/// other room, that room's words relocalize it.
#[tokio::test]
async fn a_robot_localizes_and_relocalizes_through_its_recognized_room() {
    let app = spawn_app().await;
    let landmarks = |room: &str, dx: f64| {
        [
            ("l1", "red", "green", 1.6, 1.6),
            ("l2", "blue", "red", 2.4, 2.4),
            ("l3", "green", "blue", 1.6, 2.5),
        ]
        .map(|(id, a, b, x, y)| {
            json!({"id": format!("{room}-{id}"), "leds": [
                    {"colour": a, "x": x + dx, "y": y, "z": 2.8},
                    {"colour": b, "x": x + dx + 0.25, "y": y, "z": 2.8}]})
        })
    };
    let mut all: Vec<Value> = landmarks("a", 0.0).to_vec();
    all.extend(landmarks("b", 10.0));
    let map = json!({"id": "twin", "name": "Twin rooms", "palette": ["red", "green", "blue"], "max_led_spread_m": 0.5, "landmarks": all});
    let (s, b) = app.post("/v1/maps", &map).await;
    assert_eq!(s, StatusCode::CREATED, "{b}");
    let doc: asterism_model::map::MapDocument = serde_json::from_value(map).unwrap();
    for room in ["a", "b"] {
        let ids: Vec<String> = (1..=3).map(|i| format!("{room}-l{i}")).collect();
        let (s, b) = app
            .post(
                "/v1/maps/twin/places",
                &json!({"id": room, "name": room, "landmarks": ids}),
            )
            .await;
        assert_eq!(s, StatusCode::CREATED, "{b}");
    }
    let words = train_rooms(&app, "twin", &["a", "b"]).await;
    let word = |c: usize| words[c];
    let token = app.register("rb", "twin").await;
    // A slow circle of 5 m radius around (7, 2): room b at phase 0, room a at phase π.
    let params = asterism::synth::SynthParams {
        centre: nalgebra::Vector2::new(7.0, 2.0),
        radius_m: 5.0,
        speed_m_s: 0.05,
        ..asterism::synth::SynthParams::default()
    };
    let mut robot =
        asterism::synth::SynthRobot::new(&doc, params, asterism_server::store::now_ns());
    let mut link = app.link("rb", &token, &robot).await;
    let step = |robot: &mut asterism::synth::SynthRobot, room: Option<usize>| {
        let mut o = robot.next_observation();
        o.words = room.map(|c| asterism_proto::v1::VisualWords {
            vocabulary_id: "v1".into(),
            word: vec![word(c), word(3)],
            count: vec![4, 1],
        });
        o
    };
    for _ in 0..5 {
        link.observe(step(&mut robot, None)).await.unwrap();
        let p = crate::harness::pose_of(&link.answers().await.unwrap()).unwrap();
        assert_eq!(
            p.status,
            asterism_proto::v1::TrackingStatus::Uninitialized as i32,
            "twin signatures are ambiguous: {p:?}"
        );
    }
    let mut last = None;
    for _ in 0..5 {
        link.observe(step(&mut robot, Some(1))).await.unwrap();
        last = crate::harness::pose_of(&link.answers().await.unwrap());
    }
    let p = last.take().unwrap();
    let truth = robot.truth();
    let (d, _) = crate::harness::pose_error(&p, &truth);
    assert!(d < 0.1, "located in room b: {d} m off ({p:?})");
    assert_eq!(p.place.as_ref().unwrap().id, "b");
    // Carried to room a: its words, once confirmed, restrict identification to room a.
    robot.kidnap(std::f64::consts::PI);
    for _ in 0..15 {
        link.observe(step(&mut robot, Some(0))).await.unwrap();
        last = crate::harness::pose_of(&link.answers().await.unwrap());
    }
    let p = last.unwrap();
    let (d, _) = crate::harness::pose_error(&p, &robot.truth());
    assert_eq!(p.place.as_ref().unwrap().id, "a");
    assert!(d < 0.1, "relocalized in room a: {d} m off ({p:?})");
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
