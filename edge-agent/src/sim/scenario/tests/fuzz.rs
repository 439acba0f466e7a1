use super::{Scenario, ScenarioError};
use crate::sim::camera::camera_model;
use crate::sim::scenarios;
use proptest::collection::vec;
use proptest::prelude::*;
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
    crate::fuzzing::fuzz_runner(2000, 0x5C)
        .run(&text, |text| check_parse(&text))
        .unwrap();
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
    crate::fuzzing::fuzz_runner(2000, 0x5D)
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
    crate::fuzzing::fuzz_runner(2000, 0x5E)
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
