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
fn the_harder_scenarios_have_the_issues_settings() {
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
mod fuzz {
    use super::{Scenario, ScenarioError};
    use crate::sim::camera::camera_model;
    use crate::sim::scenarios;
    use proptest::collection::vec;
    use proptest::prelude::*;
    use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
    use std::path::Path;

    const BUNDLED: [&str; 8] = [
        scenarios::ABCBA,
        scenarios::STATIC_LAB,
        scenarios::SIMILAR_LAMP,
        scenarios::VO_LAB,
        scenarios::VO_CORRIDOR,
        scenarios::PLACES,
        scenarios::HIGH_BAY,
        scenarios::ROUGH_FLOOR,
    ];

    /// A folder that does not exist: a `map.path` a mutation writes fails to read, and the
    /// test never reads a real file.
    const BASE: &str = "/nonexistent/asterism-scenario-fuzz";

    /// The top-level names a refusal's field path may start with.
    const ROOTS: [&str; 10] = [
        "frame_rate_hz",
        "duration_s",
        "map",
        "ceiling",
        "lighting",
        "lamps",
        "leds",
        "camera",
        "robot",
        "odometry",
    ];

    /// TOML syntax, the scenario's sections and keys, JSON fragments for the inline map, and
    /// awkward values.
    const TOKENS: &[&str] = &[
        "\n",
        " ",
        "=",
        " = ",
        "[",
        "]",
        "[[",
        "]]",
        "{",
        "}",
        ",",
        ".",
        "\"",
        "'",
        "'''",
        "\"\"\"",
        "#",
        "\\",
        "nan",
        "+nan",
        "-nan",
        "inf",
        "+inf",
        "-inf",
        "1e309",
        "-1e309",
        "1e-320",
        "-0.0",
        "0",
        "1",
        "-1",
        "0.5",
        "1e6",
        "9223372036854775807",
        "9223372036854775808",
        "-9223372036854775809",
        "4294967296",
        "0x10",
        "0o7",
        "0b1",
        "1_000",
        "1979-05-27T07:32:00Z",
        "true",
        "false",
        "[]",
        "[[]]",
        "{}",
        "[map]",
        "[ceiling]",
        "[[ceiling.regions]]",
        "[ceiling.texture]",
        "[[ceiling.vents]]",
        "[lighting]",
        "[[lamps]]",
        "[leds]",
        "[leds.flash]",
        "[leds.colours]",
        "[camera]",
        "[camera.mount]",
        "[camera.calibration_error]",
        "[robot]",
        "[odometry]",
        "[odometry.allowance]",
        "fx = ",
        "width = ",
        "model = \"equidistant\"",
        "model = \"pinhole\"",
        "model = \"smooth\"",
        "mode = \"smooth\"",
        "distortion = []",
        "distortion = [1, 2, 3, 4, 5, 6]",
        "waypoints = [[1e308, 0]]",
        "rect = [1, 1, 0, 0]",
        "polygon = [[0, 0]]",
        "colours = { red = [2, 0, 0] }",
        "synchronized = false",
        "difference_image = true",
        "exposure_s = 0.5",
        "queue_capacity = 0",
        "principal_px = [1e308, 1e308]",
        "json = '''{}'''",
        "path = \"missing.json\"",
        "survey_sigma_m = -1",
        "\"landmarks\": []",
        "\"palette\": []",
        "\"z\": -1",
        "\"x\": 1e400",
        "\"colour\": \"ultraviolet\"",
        "null",
        "\u{e9}",
        "\u{0}",
        "\r\n",
        "\t",
    ];

    fn runner(seed: u8) -> TestRunner {
        let config = Config {
            cases: 2000,
            rng_algorithm: RngAlgorithm::ChaCha,
            failure_persistence: None,
            ..Config::default()
        };
        TestRunner::new_with_rng(
            config,
            TestRng::from_seed(RngAlgorithm::ChaCha, &[seed; 32]),
        )
    }

    /// The loader's contract on any text: no panic; a refusal says what broke (a range rule
    /// names its field path); a loaded scenario validates again and its camera builds.
    fn check_parse(text: &str) -> Result<(), TestCaseError> {
        match Scenario::parse(text, Path::new(BASE)) {
            Ok(s) => {
                prop_assert!(s.validate().is_ok());
                prop_assert!(camera_model(&s.camera).is_ok(), "{:?}", s.camera);
                // The calibration offsets are bounded, so the believed camera builds too.
                prop_assert!(camera_model(&s.camera.believed()).is_ok(), "{:?}", s.camera);
                let _ = s.leds.flash.trigger_config();
                for (i, lamp) in s.lamps.iter().enumerate() {
                    let _ = lamp.is_lit(i, s.seed, s.duration_s);
                }
            }
            Err(ScenarioError::Invalid { field, rule }) => {
                let root = field.split(['.', '[']).next().unwrap_or_default();
                prop_assert!(ROOTS.contains(&root), "field `{}`: {}", field, rule);
                prop_assert!(!rule.is_empty(), "field `{}`", field);
            }
            Err(ScenarioError::Io { path, .. }) => prop_assert!(path.starts_with(BASE), "{}", path),
            Err(ScenarioError::MapJson { origin, source }) => {
                prop_assert!(
                    origin == "map.json" || origin.starts_with(BASE),
                    "{}",
                    origin
                );
                prop_assert!(!source.to_string().is_empty());
            }
            Err(err @ ScenarioError::Toml(_)) => prop_assert!(err.to_string().len() > 14),
        }
        Ok(())
    }

    #[derive(Debug, Clone)]
    enum Edit {
        Insert(usize, &'static str),
        Delete(usize, usize),
        Replace(usize, char),
        /// Replace the i-th number with a token.
        Number(usize, &'static str),
        DuplicateLine(usize),
        DeleteLine(usize),
        SwapLines(usize, usize),
    }

    fn edit() -> impl Strategy<Value = Edit> {
        let token = || prop::sample::select(TOKENS);
        prop_oneof![
            3 => (any::<usize>(), token()).prop_map(|(i, t)| Edit::Insert(i, t)),
            2 => (any::<usize>(), 1usize..12).prop_map(|(i, n)| Edit::Delete(i, n)),
            2 => (any::<usize>(), any::<char>()).prop_map(|(i, c)| Edit::Replace(i, c)),
            5 => (any::<usize>(), token()).prop_map(|(i, t)| Edit::Number(i, t)),
            1 => any::<usize>().prop_map(Edit::DuplicateLine),
            2 => any::<usize>().prop_map(Edit::DeleteLine),
            1 => (any::<usize>(), any::<usize>()).prop_map(|(i, j)| Edit::SwapLines(i, j)),
        ]
    }

    fn apply(text: &str, edit: &Edit) -> String {
        let chars: Vec<char> = text.chars().collect();
        let n = chars.len();
        let splice = |a: usize, b: usize, t: &str| {
            let mut out: String = chars[..a].iter().collect();
            out.push_str(t);
            out.extend(&chars[b..]);
            out
        };
        let mut lines: Vec<&str> = text.split('\n').collect();
        let nl = lines.len();
        match *edit {
            Edit::Insert(i, t) => splice(i % (n + 1), i % (n + 1), t),
            Edit::Delete(i, k) if n > 0 => splice(i % n, (i % n + k).min(n), ""),
            Edit::Replace(i, c) if n > 0 => splice(i % n, i % n + 1, c.encode_utf8(&mut [0; 4])),
            Edit::Number(i, t) => {
                // Maximal runs of number characters that start with a digit.
                let is_num =
                    |c: char| c.is_ascii_digit() || matches!(c, '.' | 'e' | 'E' | '+' | '-' | '_');
                let mut runs = Vec::new();
                let mut j = 0;
                while j < n {
                    if chars[j].is_ascii_digit() {
                        let start = if j > 0 && chars[j - 1] == '-' {
                            j - 1
                        } else {
                            j
                        };
                        while j < n && is_num(chars[j]) {
                            j += 1;
                        }
                        runs.push((start, j));
                    } else {
                        j += 1;
                    }
                }
                match runs.get(i % runs.len().max(1)) {
                    Some(&(a, b)) => splice(a, b, t),
                    None => text.to_owned(),
                }
            }
            Edit::DuplicateLine(i) => {
                lines.insert(i % nl, lines[i % nl]);
                lines.join("\n")
            }
            Edit::DeleteLine(i) => {
                lines.remove(i % nl);
                lines.join("\n")
            }
            Edit::SwapLines(i, j) => {
                lines.swap(i % nl, j % nl);
                lines.join("\n")
            }
            Edit::Delete(..) | Edit::Replace(..) => text.to_owned(),
        }
    }

    /// Fuzz: arbitrary text (any Unicode, TOML-like characters, soups of TOML tokens and the
    /// scenario's sections and keys) never panics the loader. 2000 cases.
    #[test]
    fn fuzz_arbitrary_text_loads_or_names_the_problem() {
        let soup = vec(prop::sample::select(TOKENS), 0..60).prop_map(|t| t.concat());
        let text = prop_oneof![
            any::<String>(),
            "[a-z_=\\[\\]{}0-9., \\n#'\"-]{0,300}",
            soup,
        ];
        runner(0x5C).run(&text, |text| check_parse(&text)).unwrap();
    }

    /// Fuzz: every bundled scenario mutated by 1–8 edits (tokens inserted, characters deleted
    /// or overwritten, numbers — also those of the inline map JSON — replaced by extreme or
    /// non-numeric values, lines duplicated, deleted or swapped) loads or names the problem.
    /// 2000 cases.
    #[test]
    fn fuzz_mutated_bundled_scenarios_load_or_name_the_problem() {
        for text in BUNDLED {
            check_parse(text).unwrap();
        }
        let input = (0..BUNDLED.len(), vec(edit(), 1..8));
        runner(0x5D)
            .run(&input, |(which, edits)| {
                let mut text = BUNDLED[which].to_owned();
                for e in &edits {
                    text = apply(&text, e);
                }
                check_parse(&text)
            })
            .unwrap();
    }

    /// Sets `section.key = v` in a TOML document, creating the section when it is missing.
    fn set(doc: &mut toml_edit::DocumentMut, section: &str, key: &str, v: f64) {
        let mut table: &mut dyn toml_edit::TableLike = doc.as_table_mut();
        for part in section.split('.').filter(|p| !p.is_empty()) {
            let item = table.entry(part).or_insert(toml_edit::table());
            if !item.is_table_like() {
                *item = toml_edit::table();
            }
            table = item.as_table_like_mut().expect("a table");
        }
        table.insert(key, toml_edit::value(v));
    }

    /// Structured garbage in well-formed TOML: random numbers (NaN, infinities, huge,
    /// subnormal, negative) written into 1–3 fields of a bundled scenario, or of an empty one.
    /// 2000 cases.
    #[test]
    fn fuzz_extreme_values_in_well_formed_scenarios() {
        const FIELDS: &[(&str, &str)] = &[
            ("", "frame_rate_hz"),
            ("", "duration_s"),
            ("map", "survey_sigma_m"),
            ("ceiling", "default_height_m"),
            ("ceiling.texture", "tile_size_m"),
            ("ceiling.texture", "line_width_m"),
            ("lighting", "mains_hz"),
            ("lighting", "ambient_flicker_depth"),
            ("leds", "psf_sigma_px"),
            ("leds", "diameter_m"),
            ("leds.flash", "length_s"),
            ("leds.flash", "ir_cone_half_angle_deg"),
            ("leds.flash", "miss_probability"),
            ("camera", "fx"),
            ("camera", "cx"),
            ("camera", "exposure_s"),
            ("camera", "gain"),
            ("camera.mount", "pitch_rad"),
            ("camera.mount", "tilt_time_constant_s"),
            ("camera.calibration_error", "focal_fraction"),
            ("robot", "speed_m_per_s"),
            ("robot", "step_s"),
            ("robot", "lookahead_m"),
            ("odometry", "track_error"),
            ("odometry.allowance", "track_sigma"),
        ];
        let number = prop_oneof![
            4 => -10.0f64..10.0,
            1 => prop::sample::select(vec![
                0.0, -0.0, 1.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY, f64::MAX, f64::MIN,
                f64::MIN_POSITIVE, 5e-324, 1e300, -1e300, 1e-6, 0.1, 0.5,
            ]),
            1 => any::<f64>(),
        ];
        let values = vec((prop::sample::select(FIELDS), number), 1..4);
        let input = (prop::option::of(0..BUNDLED.len()), values);
        runner(0x5E)
            .run(&input, |(which, values)| {
                let base = which.map_or("", |i| BUNDLED[i]);
                let mut doc: toml_edit::DocumentMut = base.parse().expect("bundled TOML");
                for ((section, key), v) in &values {
                    set(&mut doc, section, key, *v);
                }
                let text = doc.to_string();
                check_parse(&text)?;
                // Every one of these fields must be finite (the last value written counts).
                let last: std::collections::BTreeMap<_, _> = values.iter().cloned().collect();
                if last.values().any(|v| !v.is_finite()) {
                    let parsed = Scenario::parse(&text, Path::new(BASE));
                    prop_assert!(parsed.is_err(), "accepted {:?}", values);
                }
                Ok(())
            })
            .unwrap();
    }

    /// Deep nesting and long inputs: arrays, inline tables, dotted keys and table headers
    /// 100 000 levels deep, a map JSON nested past serde_json's limit, are refused without a
    /// panic; a long name is fine.
    #[test]
    fn deep_and_long_inputs_are_refused_without_a_panic() {
        let n = 100_000;
        let deep = [
            format!("name = {}", "[".repeat(n)),
            format!("name = {}1{}", "[".repeat(n), "]".repeat(n)),
            format!("name = {}1{}", "{a = ".repeat(n), "}".repeat(n)),
            format!("{}b = 1", "a.".repeat(n)),
            format!("[{}b]", "a.".repeat(n)),
            format!("[map]\njson = '''{}'''", "[".repeat(n)),
        ];
        for text in &deep {
            assert!(Scenario::parse(text, Path::new(BASE)).is_err());
            check_parse(text).unwrap();
        }
        let long = format!("name = \"{}\"", "x".repeat(1_000_000));
        let parsed = Scenario::parse(&long, Path::new(BASE)).unwrap();
        assert_eq!(parsed.name.len(), 1_000_000);
    }
}
