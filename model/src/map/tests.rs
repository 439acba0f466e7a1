//! Validation rules, one case each.

use super::*;

fn led(colour: &str, x: f64, y: f64, z: f64) -> Led {
    Led {
        colour: colour.into(),
        x,
        y,
        z,
    }
}

fn doc() -> MapDocument {
    MapDocument {
        id: "lab-2f".into(),
        name: "Lab".into(),
        palette: vec!["red".into(), "green".into()],
        max_led_spread_m: 0.5,
        survey_sigma_m: None,
        landmarks: vec![
            Landmark {
                id: "a".into(),
                leds: vec![led("red", 0.0, 0.0, 2.8), led("green", 0.2, 0.0, 2.8)],
            },
            Landmark {
                id: "b".into(),
                leds: vec![led("green", 3.0, 0.0, 2.8), led("green", 3.2, 0.0, 2.8)],
            },
        ],
    }
}

fn first_error(d: &MapDocument) -> (String, String) {
    let errors = validate_map(d).expect_err("invalid");
    (errors[0].field.clone(), errors[0].rule.clone())
}

#[test]
fn a_valid_map_has_no_warnings() {
    assert_eq!(validate_map(&doc()), Ok(vec![]));
}

#[test]
fn ids_allow_letters_digits_dot_dash_underscore() {
    for ok in ["a", "lab-2f", "scl_07", "wheelchair.1", &"x".repeat(64)] {
        assert!(check_id("id", ok).is_ok(), "{ok}");
    }
    for bad in [
        "",
        "-lead",
        ".hidden",
        "a b",
        "a/b",
        "é",
        "x'; DROP TABLE maps; --",
        &"x".repeat(65),
    ] {
        assert_eq!(check_id("id", bad).unwrap_err().field, "id", "{bad}");
    }
}

#[test]
fn names_refuse_empty_and_control_characters() {
    assert!(check_name("name", "Robert'); DROP TABLE maps;--").is_ok());
    assert!(check_name("name", " ").is_err());
    assert!(check_name("name", "a\u{0}b").is_err());
    assert!(check_name("name", &"n".repeat(201)).is_err());
}

#[test]
fn each_rule_names_its_field() {
    let mut d = doc();
    d.landmarks[0].leds.pop();
    assert_eq!(first_error(&d).0, "landmarks[0].leds");

    let mut d = doc();
    d.landmarks[1].leds[0].x = f64::NAN;
    assert_eq!(first_error(&d).0, "landmarks[1].leds[0].x");

    let mut d = doc();
    d.landmarks[1].leds[1].y = f64::INFINITY;
    assert_eq!(first_error(&d).0, "landmarks[1].leds[1].y");

    let mut d = doc();
    d.landmarks[0].leds[1].z = 0.0;
    assert_eq!(first_error(&d).0, "landmarks[0].leds[1].z");

    let mut d = doc();
    d.landmarks[0].leds[1].x = 0.6;
    let (field, rule) = first_error(&d);
    assert_eq!(field, "landmarks[0].leds");
    assert!(rule.contains("0.600 m apart"), "{rule}");

    let mut d = doc();
    d.landmarks[0].leds[1].colour = "blue".into();
    assert_eq!(first_error(&d).0, "landmarks[0].leds[1].colour");

    let mut d = doc();
    d.landmarks[1].id = "a".into();
    assert_eq!(first_error(&d).0, "landmarks[1].id");

    let mut d = doc();
    d.palette.push("red".into());
    assert_eq!(first_error(&d).0, "palette[2]");

    let mut d = doc();
    d.max_led_spread_m = 6.0;
    assert_eq!(first_error(&d).0, "max_led_spread_m");

    for bad in [0.0, -0.001, 0.6, f64::NAN] {
        let mut d = doc();
        d.survey_sigma_m = Some(bad);
        assert_eq!(first_error(&d).0, "survey_sigma_m", "{bad}");
    }
}

#[test]
fn a_map_may_declare_its_survey_error() {
    let mut d = doc();
    assert!(
        !serde_json::to_string(&d)
            .unwrap()
            .contains("survey_sigma_m"),
        "absent stays absent"
    );
    d.survey_sigma_m = Some(0.004);
    assert!(validate_map(&d).is_ok());
    let back: MapDocument = serde_json::from_str(&serde_json::to_string(&d).unwrap()).unwrap();
    assert_eq!(back.survey_sigma_m, Some(0.004));
}

#[test]
fn every_error_is_reported_not_just_the_first() {
    let mut d = doc();
    d.id = "bad id".into();
    d.landmarks[0].leds[0].z = -1.0;
    d.landmarks[1].leds[0].colour = "blue".into();
    let fields: Vec<String> = validate_map(&d)
        .unwrap_err()
        .into_iter()
        .map(|e| e.field)
        .collect();
    assert_eq!(
        fields,
        [
            "id",
            "landmarks[0].leds[0].z",
            "landmarks[1].leds[0].colour"
        ]
    );
}

#[test]
fn shared_signatures_are_warnings() {
    let mut d = doc();
    d.landmarks.push(Landmark {
        id: "c".into(),
        leds: vec![led("green", 6.0, 0.0, 2.8), led("red", 6.3, 0.0, 2.8)],
    });
    let warnings = validate_map(&d).expect("valid");
    assert_eq!(warnings.len(), 1);
    assert_eq!(warnings[0].field, "landmarks[2]");
    assert!(warnings[0].message.contains("`a`"));
}

#[test]
fn signature_is_the_sorted_colour_multiset() {
    let l = Landmark {
        id: "x".into(),
        leds: vec![
            led("red", 0.0, 0.0, 1.0),
            led("blue", 0.1, 0.0, 1.0),
            led("red", 0.2, 0.0, 1.0),
        ],
    };
    assert_eq!(signature(&l), ["blue", "red", "red"]);
}

/// Fuzz properties of the map document: fixed-seed runners (ChaCha, constant seed, no failure
/// files), 2000 cases each.
mod fuzz;

/// A landmark with thousands of LEDs is refused by its count alone: neither its LEDs nor their
/// pairs are checked one by one (4,000 LEDs once gave 8 million errors and took seconds).
#[test]
fn an_oversized_landmark_is_refused_by_its_count_alone() {
    let mut d = doc();
    let led = d.landmarks[0].leds[0].clone();
    d.landmarks[0].leds = vec![led; 4000];
    let errors = validate_map(&d).unwrap_err();
    assert!(errors.len() <= 4, "{} errors", errors.len());
    assert_eq!(errors[0].field, "landmarks[0].leds");
}
