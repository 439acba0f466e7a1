//! `--print-map` renders each built-in scenario's map as the server takes it; the landmark
//! comparison names every difference; without a token or an API key `sim` says what it needs.
//! The REST path against a real server is in the end-to-end tests (`tests/e2e/edge_sim.rs`).

use asterism_model::map::{Landmark, Led, MapDocument};

use super::*;

const BUILT_IN: [&str; 6] = [
    "abcba",
    "static-lab",
    "similar-lamp",
    "vo-lab",
    "vo-corridor",
    "places",
];

#[test]
fn the_printed_map_parses_back_to_the_scenarios_map() {
    for name in BUILT_IN {
        let scenario = super::super::load_scenario(name).unwrap();
        let json = map_json(&scenario).unwrap();
        let back: MapDocument = serde_json::from_str(&json).expect(name);
        assert_eq!(back, scenario.map_document, "{name}");
        // The place-recognition rooms have no landmarks; every other scenario has some.
        assert!(name == "places" || !back.landmarks.is_empty(), "{name}");
    }
}

fn led(colour: &str, x: f64) -> Led {
    Led {
        colour: colour.into(),
        x,
        y: 1.0,
        z: 2.5,
    }
}

fn map(landmarks: &[(&str, Vec<Led>)]) -> MapDocument {
    MapDocument {
        id: "lab".into(),
        name: "Lab".into(),
        palette: vec!["red".into(), "green".into()],
        max_led_spread_m: 0.6,
        survey_sigma_m: None,
        landmarks: landmarks
            .iter()
            .map(|(id, leds)| Landmark {
                id: (*id).into(),
                leds: leds.clone(),
            })
            .collect(),
    }
}

#[test]
fn landmark_differences_name_each_landmark() {
    let two = || vec![led("red", 1.0), led("green", 1.2)];
    let scenario = map(&[("a", two()), ("b", two()), ("c", two()), ("d", two())]);
    let mut same = scenario.clone();
    same.landmarks[0].leds[1].x += 0.5 * SAME_POSITION_M;
    same.name = "another name".into();
    assert!(landmark_differences(&scenario, &same).is_empty());

    let server = map(&[
        ("a", vec![led("red", 1.0), led("green", 1.3)]),
        ("b", vec![led("red", 1.0)]),
        ("c", vec![led("red", 1.0), led("red", 1.2)]),
        ("e", two()),
    ]);
    assert_eq!(
        landmark_differences(&scenario, &server),
        [
            "landmark `a` has an LED 0.100 m from the scenario's",
            "landmark `b` has 1 LEDs instead of 2",
            "landmark `c` has other LED colours",
            "landmark `d` is missing",
            "landmark `e` is not in the scenario",
        ]
    );
}

#[tokio::test]
async fn without_a_token_or_an_api_key_sim_says_what_it_needs() {
    let scenario = super::super::load_scenario("abcba").unwrap();
    let opts = SimulateOptions {
        server: "http://127.0.0.1:1".into(),
        robot_id: "sim-1".into(),
        token: None,
        api: None,
        realtime: false,
        frames: Some(1),
        report_every: 30,
        pose_out: Default::default(),
    };
    let err = simulate(&scenario, &opts, 0).await.unwrap_err();
    assert_eq!(
        err.to_string(),
        "sim needs the robot's --token (or ASTERISM_ROBOT_TOKEN), or an --api-key to register it"
    );
}
