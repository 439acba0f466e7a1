//! Scenario files: the examples parse, bad input names its field, every field is documented.

use super::{Lamp, Scenario, ScenarioError, SteeringMode};
use crate::sim::scenarios;
use crate::sim::test_support::example;
use std::path::Path;

#[test]
fn example_scenarios_parse_and_validate() {
    let abcba = example(scenarios::ABCBA);
    assert_eq!(abcba.name, "abcba");
    assert_eq!(abcba.robot.mode, SteeringMode::TurnThenDrive);
    let lms = &abcba.map_document.landmarks;
    assert_eq!(lms.len(), 3);
    assert!(lms.iter().all(|l| l.leds.len() == 2));
    // the paper's setting: the three SCLs are more than 3 m apart
    for i in 0..3 {
        for j in 0..i {
            let d =
                (lms[i].leds[0].x - lms[j].leds[0].x).hypot(lms[i].leds[0].y - lms[j].leds[0].y);
            assert!(d > 3.0, "{} to {}: {d} m", lms[i].id, lms[j].id);
        }
    }
    let lab = example(scenarios::STATIC_LAB);
    assert_eq!(lab.map_document.landmarks.len(), 25);
    assert!(lab.lighting.lamps_on && lab.lamps.len() == 4 && lab.robot.waypoints.is_empty());
    let fig4 = example(scenarios::SIMILAR_LAMP);
    let yellow = fig4.leds.colours["yellow"];
    let close = fig4
        .lamps
        .iter()
        .any(|l| (0..3).all(|c| (l.colour[c] - yellow[c]).abs() <= 0.1));
    assert!(close, "a lamp has an LED's colour");
    let lab = example(scenarios::VO_LAB);
    assert_eq!(
        lab.robot.waypoints,
        vec![[4.0, 0.5], [4.0, -1.7], [7.5, -1.7]]
    );
    let corridor = example(scenarios::VO_CORRIDOR);
    let faulty = corridor
        .lamps
        .iter()
        .filter(|l| l.fault_off_probability > 0.0);
    assert_eq!(faulty.count(), 2);
    assert_eq!(corridor.lamps.iter().filter(|l| l.failed).count(), 1);
    let places = example(scenarios::PLACES);
    assert!(places.map_document.landmarks.is_empty() && places.lamps.len() > 10);
}

#[test]
fn the_harder_scenarios_have_their_documented_settings() {
    let bay = example(scenarios::HIGH_BAY);
    assert!((5.0..=6.0).contains(&bay.ceiling.default_height_m));
    assert_eq!(bay.camera.model, super::DistortionModel::Equidistant);
    // 150° or more across the image width: the half-width in pixels over f is the half-angle.
    let half_width = (bay.camera.width as f64 / 2.0) / bay.camera.fx;
    assert!(2.0 * half_width.to_degrees() >= 150.0, "{half_width}");
    let m = &bay.camera.mount;
    assert!(m.yaw_rad.abs() > 1.0 && m.pitch_rad.abs() > 0.02);
    assert_eq!(bay.robot.speed_m_per_s, 1.5);
    assert!(!bay.robot.waypoints.is_empty() && !bay.lamps.is_empty());
    let rough = example(scenarios::ROUGH_FLOOR);
    assert!(
        rough.camera.mount.tilt_sigma_rad >= 0.017,
        "at least 1° of rocking"
    );
    assert!(
        rough.odometry.slip_sigma_m_per_sqrt_m >= 0.02,
        "a few % of slip"
    );
    assert!(!rough.robot.waypoints.is_empty());
    for s in [&bay, &rough] {
        let warnings = asterism_model::map::validate_map(&s.map_document).expect("valid map");
        assert!(
            warnings.is_empty(),
            "unique colour signatures: {warnings:?}"
        );
    }
}

#[test]
fn faulty_lamps_blink_from_the_seed() {
    let blinking = Lamp {
        fault_interval_s: 0.2,
        fault_off_probability: 0.5,
        ..Lamp::default()
    };
    // Constant within an interval, repeatable, and off for about half of the intervals.
    let lit: Vec<bool> = (0..400)
        .map(|k| blinking.is_lit(1, 52, 0.2 * k as f64 + 0.1))
        .collect();
    for (k, l) in lit.iter().enumerate() {
        assert_eq!(*l, blinking.is_lit(1, 52, 0.2 * k as f64 + 0.199));
    }
    let off = lit.iter().filter(|l| !**l).count();
    assert!((160..240).contains(&off), "{off} of 400 intervals off");
    assert_ne!(
        lit,
        (0..400)
            .map(|k| blinking.is_lit(2, 52, 0.2 * k as f64 + 0.1))
            .collect::<Vec<_>>()
    );
    let dead = Lamp {
        failed: true,
        ..Lamp::default()
    };
    assert!(!dead.is_lit(0, 52, 0.0) && Lamp::default().is_lit(0, 52, 0.0));
    let bad = "[[lamps]]\nfault_off_probability = 0.5\n";
    let err = Scenario::parse(bad, Path::new(".")).unwrap_err();
    assert!(
        err.to_string().contains("lamps[0].fault_interval_s"),
        "{err}"
    );
}

#[test]
fn unknown_fields_and_bad_values_name_the_field() {
    let err = Scenario::parse("[camera]\nfxx = 3.0\n", Path::new(".")).unwrap_err();
    assert!(matches!(err, ScenarioError::Toml(_)), "{err}");
    assert!(err.to_string().contains("fxx"), "{err}");
    let err = Scenario::parse("[camera]\nexposure_s = -1.0\n", Path::new(".")).unwrap_err();
    assert!(err.to_string().contains("camera.exposure_s"), "{err}");
    let free_diff = "[leds.flash]\nsynchronized = false\ndifference_image = true\n";
    let err = Scenario::parse(free_diff, Path::new(".")).unwrap_err();
    assert!(
        err.to_string().contains("leds.flash.difference_image"),
        "{err}"
    );
    let long = "[camera]\nexposure_s = 0.5\n";
    let err = Scenario::parse(long, Path::new(".")).unwrap_err();
    assert!(err.to_string().contains("camera.exposure_s"), "{err}");
    let bad_map = "[map]\njson = '''{\"id\":\"m\",\"name\":\"n\",\"palette\":[\"red\"],\"max_led_spread_m\":1,\
        \"landmarks\":[{\"id\":\"a\",\"leds\":[{\"colour\":\"red\",\"x\":0,\"y\":0,\"z\":3}]}]}'''\n";
    let err = Scenario::parse(bad_map, Path::new(".")).unwrap_err();
    assert!(err.to_string().contains("map.landmarks[0].leds"), "{err}");
    // Calibration offsets that would make the believed camera unusable are refused up front.
    for (text, field) in [
        ("[camera]\ncx = 1e308\n", "camera.cx"),
        (
            "[camera.calibration_error]\nprincipal_px = [1e308, 0]\n",
            "camera.calibration_error.principal_px",
        ),
        (
            "[camera.calibration_error]\nmount_tilt_rad = [10, 0]\n",
            "camera.calibration_error.mount_tilt_rad",
        ),
    ] {
        let err = Scenario::parse(text, Path::new(".")).unwrap_err();
        assert!(err.to_string().contains(field), "{text}: {err}");
    }
}

#[test]
fn map_can_come_from_a_file_next_to_the_scenario() {
    let dir = std::env::temp_dir().join(format!("edge-sim-map-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let json = r#"{"id":"f","name":"file","palette":["red","blue"],"max_led_spread_m":0.5,
        "landmarks":[{"id":"a","leds":[{"colour":"red","x":1,"y":1,"z":2.8},{"colour":"blue","x":1.2,"y":1,"z":2.8}]}]}"#;
    std::fs::write(dir.join("map.json"), json).unwrap();
    std::fs::write(dir.join("s.toml"), "[map]\npath = \"map.json\"\n").unwrap();
    let s = Scenario::load(&dir.join("s.toml")).expect("loads");
    assert_eq!(s.map_document.landmarks[0].leds[1].colour, "blue");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Every `pub` field of every scenario struct has a doc comment that states its default (or that it is
/// required), so the module docs are the scenario file's README.
#[test]
fn every_scenario_field_is_documented_with_its_default() {
    let sources = [
        ("scenario.rs", include_str!("../scenario.rs")),
        ("world.rs", include_str!("world.rs")),
        ("devices.rs", include_str!("devices.rs")),
        ("motion.rs", include_str!("motion.rs")),
    ];
    let mut fields = 0;
    for (file, src) in sources {
        let lines: Vec<&str> = src.lines().collect();
        for (i, line) in lines.iter().enumerate() {
            let t = line.trim_start();
            let is_field =
                t.starts_with("pub ") && t.ends_with(',') && t.contains(':') && !t.contains('(');
            if !is_field {
                continue;
            }
            fields += 1;
            let mut doc = String::new();
            let mut j = i;
            while j > 0
                && (lines[j - 1].trim_start().starts_with("///")
                    || lines[j - 1].trim_start().starts_with("#["))
            {
                j -= 1;
                doc.insert_str(0, lines[j]);
            }
            let d = doc.to_lowercase();
            assert!(
                d.contains("default") || d.contains("required") || d.contains("not a toml field"),
                "{file}:{}: `{}` lacks a documented default",
                i + 1,
                t
            );
        }
    }
    assert!(
        fields > 60,
        "found only {fields} fields: the scan is broken"
    );
}

/// Fuzz properties of the scenario loader: fixed-seed runners (ChaCha, constant seed, no failure
/// files), 2000 cases each.
mod fuzz;
