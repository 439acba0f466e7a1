//! Places with robots: observations carrying visual words give a streaming robot its room (and
//! flag a jump to a non-adjacent room), the edge's `places` commands record and recognize rendered
//! rooms, and a recognized room localizes and relocalizes a robot among look-alike rooms.

use reqwest::StatusCode;
use serde_json::{Value, json};

use crate::harness::spawn_app;
use crate::rest_places::{create_rooms, train_rooms};

/// Observations carrying visual words get the robot's room back over gRPC and in the REST pose;
/// a jump to a non-adjacent room is flagged as a probable new place, not believed.
#[tokio::test]
async fn streamed_words_give_the_robots_room() {
    let app = spawn_app().await;
    let map = app.create_demo_map("lab").await;
    create_rooms(&app, "lab").await;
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
    // The current room is the majority of the last five accepted decisions; the place judged is
    // the best path of the last five frames along the adjacency.
    for (k, room) in [0, 0, 1, 1, 1, 2, 2, 2].into_iter().enumerate() {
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
            _ if k < 7 => {
                // One or two frames of a room off the graph: the path through the North Lab
                // (three frames) still wins, and the frame's best is reported beside it.
                assert_eq!(
                    (p.id.as_str(), p.best.as_str(), p.status.as_str()),
                    ("north-lab", "lobby", "known"),
                    "{p:?}"
                );
            }
            _ => {
                // Three of the last five frames: the Lobby's path wins, and it is a jump.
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
