use super::super::{
    Landmark, Led, MAX_COORD_M, MAX_HEIGHT_M, MAX_ID_LEN, MAX_LANDMARKS, MAX_LED_HEIGHT_SPREAD_M,
    MAX_LEDS, MAX_NAME_LEN, MAX_PALETTE, MAX_SPREAD_M, MIN_LED_SEPARATION_M, MIN_LEDS, MapDocument,
    validate_map,
};
use proptest::collection::vec;
use proptest::prelude::*;
use proptest::sample::select;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use std::collections::HashSet;

const COLOURS: [&str; 5] = ["red", "green", "blue", "yellow", "white"];
const ROOTS: [&str; 6] = [
    "id",
    "name",
    "palette",
    "max_led_spread_m",
    "survey_sigma_m",
    "landmarks",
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

fn id_ok(id: &str) -> bool {
    !id.is_empty()
        && id.len() <= MAX_ID_LEN
        && id.as_bytes()[0].is_ascii_alphanumeric()
        && id
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'.' | b'_' | b'-'))
}

/// The map rules, written again independently of `validate_map`: what it accepts must
/// pass them.
fn check_accepted(doc: &MapDocument) -> Result<(), TestCaseError> {
    prop_assert!(id_ok(&doc.id), "id {:?}", doc.id);
    let name_len = doc.name.chars().count();
    prop_assert!(!doc.name.trim().is_empty() && name_len <= MAX_NAME_LEN);
    prop_assert!(!doc.name.chars().any(char::is_control));
    prop_assert!((1..=MAX_PALETTE).contains(&doc.palette.len()));
    let palette: HashSet<&str> = doc.palette.iter().map(String::as_str).collect();
    prop_assert_eq!(palette.len(), doc.palette.len(), "unique colours");
    prop_assert!(doc.palette.iter().all(|c| id_ok(c)));
    let spread = doc.max_led_spread_m;
    prop_assert!(spread.is_finite() && spread > 0.0 && spread <= MAX_SPREAD_M);
    if let Some(s) = doc.survey_sigma_m {
        prop_assert!(s.is_finite() && s > 0.0 && s <= 0.5);
    }
    prop_assert!(doc.landmarks.len() <= MAX_LANDMARKS);
    let ids: HashSet<&str> = doc.landmarks.iter().map(|l| l.id.as_str()).collect();
    prop_assert_eq!(ids.len(), doc.landmarks.len(), "unique landmark ids");
    for l in &doc.landmarks {
        prop_assert!(id_ok(&l.id));
        prop_assert!((MIN_LEDS..=MAX_LEDS).contains(&l.leds.len()));
        for led in &l.leds {
            prop_assert!(palette.contains(led.colour.as_str()));
            prop_assert!(led.x.is_finite() && led.x.abs() <= MAX_COORD_M);
            prop_assert!(led.y.is_finite() && led.y.abs() <= MAX_COORD_M);
            prop_assert!(led.z.is_finite() && led.z > 0.0 && led.z <= MAX_HEIGHT_M);
        }
        for (a, la) in l.leds.iter().enumerate() {
            for lb in &l.leds[a + 1..] {
                let horizontal = (la.x - lb.x).hypot(la.y - lb.y);
                prop_assert!(horizontal.hypot(la.z - lb.z) <= spread * (1.0 + 1e-12));
                prop_assert!(horizontal >= MIN_LED_SEPARATION_M * (1.0 - 1e-12));
                prop_assert!((la.z - lb.z).abs() <= MAX_LED_HEIGHT_SPREAD_M);
            }
        }
    }
    Ok(())
}

/// `validate_map`'s contract: no panic; an accepted map passes the rules (and its warnings
/// name a landmark) and survives a JSON round trip unchanged; a refused one lists at least
/// one broken rule, each naming a field of the document.
fn check_validation(doc: &MapDocument) -> Result<(), TestCaseError> {
    match validate_map(doc) {
        Ok(warnings) => {
            check_accepted(doc)?;
            for w in &warnings {
                prop_assert!(w.field.starts_with("landmarks["), "{:?}", w);
                prop_assert!(!w.message.is_empty());
            }
            let json = serde_json::to_string(doc).expect("a valid map serializes");
            let back: MapDocument = serde_json::from_str(&json).expect("and parses back");
            prop_assert_eq!(&back, doc);
        }
        Err(errors) => {
            prop_assert!(!errors.is_empty());
            for e in &errors {
                let root = e.field.split(['.', '[']).next().unwrap_or_default();
                prop_assert!(ROOTS.contains(&root), "{:?}", e);
                prop_assert!(!e.rule.is_empty(), "{:?}", e);
            }
        }
    }
    Ok(())
}

/// Bytes through serde_json (straight into `MapDocument`, and via `serde_json::Value`) and
/// then `validate_map`: no panic on either path, the two agree on what parses, and the
/// parsed map keeps [`check_validation`]'s contract.
fn check_bytes(bytes: &[u8]) -> Result<(), TestCaseError> {
    let direct = serde_json::from_slice::<MapDocument>(bytes);
    let via_value = serde_json::from_slice::<serde_json::Value>(bytes)
        .and_then(serde_json::from_value::<MapDocument>);
    match direct {
        Ok(doc) => {
            // Duplicate keys are the one thing only the direct path refuses.
            prop_assert_eq!(via_value.as_ref().ok(), Some(&doc));
            check_validation(&doc)?;
        }
        Err(e) => prop_assert!(!e.to_string().is_empty()),
    }
    Ok(())
}

/// Fuzz: arbitrary bytes (raw, JSON-like characters, soups of JSON tokens and the map's
/// keys) through serde_json into `MapDocument` and `validate_map`. 2000 cases.
#[test]
fn fuzz_arbitrary_bytes_into_the_map_document() {
    let tokens = select(vec![
        "{",
        "}",
        "[",
        "]",
        ":",
        ",",
        "\"",
        "\"id\"",
        "\"name\"",
        "\"palette\"",
        "\"landmarks\"",
        "\"leds\"",
        "\"colour\"",
        "\"x\"",
        "\"y\"",
        "\"z\"",
        "\"max_led_spread_m\"",
        "\"survey_sigma_m\"",
        "\"red\"",
        "\"a\"",
        "1",
        "2.8",
        "-1",
        "1e309",
        "null",
        "true",
        " ",
        "\n",
        "\\u0000",
    ]);
    let soup = vec(tokens, 0..80).prop_map(|t| t.concat().into_bytes());
    let bytes = prop_oneof![
        vec(any::<u8>(), 0..400),
        "[\\[\\]{}\":,0-9a-z.eE+ -]{0,400}".prop_map(String::into_bytes),
        soup,
    ];
    runner(0x3A)
        .run(&bytes, |bytes| check_bytes(&bytes))
        .unwrap();
}

/// JSON number literals: ordinary, boundary and out-of-range ones, and things that are not
/// numbers.
fn json_number() -> impl Strategy<Value = String> {
    prop_oneof![
        4 => (-10.0f64..10.0).prop_map(|v| format!("{v}")),
        1 => any::<f64>().prop_filter("finite", |v| v.is_finite()).prop_map(|v| format!("{v:e}")),
        1 => any::<i64>().prop_map(|v| v.to_string()),
        2 => select(vec![
            "0", "-0", "-0.0", "1e308", "-1e308", "1.7976931348623157e308", "1e309", "-1e309",
            "1e999999", "1e-400", "5e-324", "123456789012345678901234567890",
            "-9223372036854775809", "18446744073709551616", "100000", "100000.0000001", "50",
            "50.0000001", "0.01", "0.0099999", "5", "5.0000001", "0.5", "0.5000001", "NaN",
            "Infinity", "-Infinity", "null", "\"1\"", "true", "[]", "{}", "1.", ".5", "+1",
            "0x10", "1e", "01", "--1",
        ])
        .prop_map(str::to_owned),
    ]
}

/// JSON string literals (quoted): ids, colour names, any Unicode, long strings, escapes
/// that are invalid or hold control characters, and non-strings.
fn json_string() -> impl Strategy<Value = String> {
    prop_oneof![
        4 => "[a-z0-9][a-z0-9._-]{0,11}".prop_map(|s| format!("\"{s}\"")),
        3 => select(COLOURS.to_vec()).prop_map(|s| format!("\"{s}\"")),
        1 => any::<String>().prop_map(|s| serde_json::to_string(&s).unwrap()),
        1 => select(vec![63usize, 64, 65, 199, 200, 201, 5000])
            .prop_map(|n| format!("\"{}\"", "x".repeat(n))),
        1 => select(vec![
            "\"\"", "\" \"", "\"\\u0000\"", "\"a\\u0007b\"", "\"\\ud800\"", "\"\\udfff\"",
            "\"\\n\"", "\"a\\\"b\"", "\"\\uDBFF\\uDFFF\"", "\"\u{e9}\"", "\"-lead\"",
            "\".dot\"", "\"\\x41\"", "\"unterminated", "1", "null", "[]", "{}",
        ])
        .prop_map(str::to_owned),
    ]
}

/// A mostly valid map: ids `lm-<i>`, the five colours, 0–30 landmarks of 2–9 LEDs scattered around
/// a centre within the spread (9 LEDs is one too many).
fn clean_doc() -> impl Strategy<Value = MapDocument> {
    let led = (
        select(COLOURS.to_vec()),
        (-0.2f64..0.2, -0.2f64..0.2, -0.04f64..0.04),
    );
    let landmark = (
        (-1000.0f64..1000.0, -1000.0f64..1000.0, 2.5f64..8.0),
        prop_oneof![20 => vec(led.clone(), 2..5), 1 => vec(led, 5..10)],
    );
    (
        "[a-z][a-z0-9-]{0,20}",
        "[A-Za-z][A-Za-z0-9 ]{0,40}",
        0.5f64..2.0,
        prop::option::of(0.001f64..0.5),
        vec(landmark, 0..30),
    )
        .prop_map(|(id, name, max_led_spread_m, survey_sigma_m, landmarks)| {
            let landmarks = landmarks
                .into_iter()
                .enumerate()
                .map(|(i, ((cx, cy, cz), leds))| Landmark {
                    id: format!("lm-{i}"),
                    leds: leds
                        .into_iter()
                        .map(|(colour, (dx, dy, dz))| Led {
                            colour: colour.to_owned(),
                            x: cx + dx,
                            y: cy + dy,
                            z: cz + dz,
                        })
                        .collect(),
                })
                .collect();
            MapDocument {
                id,
                name,
                palette: COLOURS.iter().map(|c| (*c).to_owned()).collect(),
                max_led_spread_m,
                survey_sigma_m,
                landmarks,
            }
        })
}

/// One edit of a map's JSON text.
#[derive(Debug, Clone)]
enum JsonEdit {
    /// Replace the i-th number literal.
    Number(usize, String),
    /// Replace the i-th string literal (a key or a value).
    Str(usize, String),
    /// Open the i-th object with an extra member (unknown, or repeating a known key).
    Member(usize, &'static str),
    /// Drop a byte, or insert one (breaking the syntax).
    DropByte(usize),
    InsertByte(usize, u8),
}

fn json_edit() -> impl Strategy<Value = JsonEdit> {
    let member = select(vec![
        "\"extra\": 1, ",
        "\"id\": \"again\", ",
        "\"x\": 1, ",
        "\"leds\": [], ",
        "\"palette\": [\"red\"], ",
        "\"survey_sigma_m\": null, ",
        "\"landmarks\": [[[[[[[[[[]]]]]]]]]], ",
    ]);
    prop_oneof![
        6 => (any::<usize>(), json_number()).prop_map(|(i, n)| JsonEdit::Number(i, n)),
        3 => (any::<usize>(), json_string()).prop_map(|(i, t)| JsonEdit::Str(i, t)),
        1 => (any::<usize>(), member).prop_map(|(i, m)| JsonEdit::Member(i, m)),
        1 => any::<usize>().prop_map(JsonEdit::DropByte),
        1 => (any::<usize>(), any::<u8>()).prop_map(|(i, b)| JsonEdit::InsertByte(i, b)),
    ]
}

/// Where the literals of a JSON text are.
struct Spans {
    /// Byte ranges of the number literals.
    numbers: Vec<(usize, usize)>,
    /// Byte ranges of the string literals, quotes included.
    strings: Vec<(usize, usize)>,
    /// Offsets of the `{` that open objects.
    objects: Vec<usize>,
}

/// The [`Spans`] of JSON text as serde_json writes it (no whitespace, escapes only inside
/// strings).
fn json_spans(text: &[u8]) -> Spans {
    let (mut numbers, mut strings, mut objects) = (Vec::new(), Vec::new(), Vec::new());
    let mut i = 0;
    while i < text.len() {
        match text[i] {
            b'"' => {
                let start = i;
                i += 1;
                while i < text.len() && text[i] != b'"' {
                    i += if text[i] == b'\\' { 2 } else { 1 };
                }
                i += 1;
                strings.push((start, i.min(text.len())));
            }
            b'-' | b'0'..=b'9' => {
                let start = i;
                while i < text.len()
                    && matches!(text[i], b'-' | b'+' | b'.' | b'e' | b'E' | b'0'..=b'9')
                {
                    i += 1;
                }
                numbers.push((start, i));
            }
            b'{' => {
                objects.push(i);
                i += 1;
            }
            _ => i += 1,
        }
    }
    Spans {
        numbers,
        strings,
        objects,
    }
}

fn apply_json_edit(text: &mut Vec<u8>, edit: &JsonEdit) {
    let Spans {
        numbers,
        strings,
        objects,
    } = json_spans(text);
    let splice = |text: &mut Vec<u8>, (a, b): (usize, usize), with: &[u8]| {
        text.splice(a..b, with.iter().copied());
    };
    match edit {
        JsonEdit::Number(i, n) if !numbers.is_empty() => {
            splice(text, numbers[i % numbers.len()], n.as_bytes())
        }
        JsonEdit::Str(i, t) if !strings.is_empty() => {
            splice(text, strings[i % strings.len()], t.as_bytes())
        }
        JsonEdit::Member(i, m) if !objects.is_empty() => {
            let at = objects[i % objects.len()] + 1;
            splice(text, (at, at), m.as_bytes());
        }
        JsonEdit::DropByte(i) if !text.is_empty() => {
            let at = i % text.len();
            text.remove(at);
        }
        JsonEdit::InsertByte(i, b) => {
            let at = i % (text.len() + 1);
            text.insert(at, *b);
        }
        _ => {}
    }
}

/// Fuzz: structured garbage — valid map JSON (up to 30 landmarks) with 0–3 edits: numbers
/// replaced by extreme and out-of-range literals (huge exponents that overflow to
/// infinity, underflows, big integers, `NaN`, non-numbers), strings by invalid ids, long
/// strings, invalid escapes and non-strings, unknown and repeated members, deep nesting,
/// broken syntax. 2000 cases.
#[test]
fn fuzz_structured_map_json_validates_or_names_the_field() {
    let input = (clean_doc(), vec(json_edit(), 0..4));
    runner(0x3B)
        .run(&input, |(doc, edits)| {
            let mut text = serde_json::to_vec(&doc).expect("serializes");
            for e in &edits {
                apply_json_edit(&mut text, e);
            }
            check_bytes(&text)
        })
        .unwrap();
}

/// Fuzz: mostly valid documents with 0–3 numbers replaced directly (values JSON cannot carry:
/// NaN, ±∞, −0, subnormals; and the rules' boundaries) and now and then an id, name or
/// colour replaced by any string, into `validate_map`. 2000 cases.
#[test]
fn fuzz_documents_with_non_finite_numbers_validate_or_name_the_field() {
    let number = prop_oneof![
        2 => select(vec![
            f64::NAN, -f64::NAN, f64::INFINITY, f64::NEG_INFINITY, -0.0, 0.0, 5e-324,
            f64::MIN_POSITIVE, f64::MAX, f64::MIN, 1e5, -1e5, 100_000.000_000_1, 50.0,
            50.000_000_1, 0.01, 0.1, 0.5, 5.0, 5.000_000_1,
        ]),
        1 => any::<f64>(),
    ];
    let text = prop_oneof![
        3 => any::<String>(),
        1 => select(vec!["", " ", "red", "lm-0", "a\u{7}b", "-x", ".x", "é"]).prop_map(str::to_owned),
    ];
    let edits = (
        vec((any::<usize>(), number), 0..4),
        prop::option::weighted(0.2, (any::<usize>(), text)),
    );
    runner(0x3C)
        .run(&(clean_doc(), edits), |(mut doc, (numbers, text))| {
            for (i, v) in numbers {
                let mut slots: Vec<&mut f64> = vec![&mut doc.max_led_spread_m];
                if let Some(s) = doc.survey_sigma_m.as_mut() {
                    slots.push(s);
                }
                for l in &mut doc.landmarks {
                    for led in &mut l.leds {
                        slots.extend([&mut led.x, &mut led.y, &mut led.z]);
                    }
                }
                let n = slots.len();
                *slots[i % n] = v;
            }
            if let Some((i, t)) = text {
                let mut slots: Vec<&mut String> = vec![&mut doc.id, &mut doc.name];
                slots.extend(doc.palette.iter_mut());
                for l in &mut doc.landmarks {
                    slots.push(&mut l.id);
                    slots.extend(l.leds.iter_mut().map(|led| &mut led.colour));
                }
                let n = slots.len();
                *slots[i % n] = t;
            }
            check_validation(&doc)
        })
        .unwrap();
}

/// Deep nesting, long strings and many landmarks: refused (or accepted) without a panic,
/// naming the field.
#[test]
fn deep_nesting_long_strings_and_many_landmarks_are_refused_by_name() {
    // serde_json stops at 128 levels; a deep but legal value is still no map.
    for (deep, too_deep) in [
        ("[".repeat(100_000), true),
        (format!("{}1{}", "[".repeat(127), "]".repeat(127)), false),
        (format!("{{\"id\": {}", "{\"a\": ".repeat(50_000)), true),
        (
            format!("{{\"id\": \"m\", \"palette\": {}", "[".repeat(10_000)),
            true,
        ),
    ] {
        assert!(serde_json::from_str::<MapDocument>(&deep).is_err());
        let value = serde_json::from_str::<serde_json::Value>(&deep);
        assert_eq!(value.is_err(), too_deep);
        check_bytes(deep.as_bytes()).unwrap();
    }
    let led = |x: f64| Led {
        colour: "red".into(),
        x,
        y: 0.0,
        z: 2.8,
    };
    let landmark = |i: usize| Landmark {
        id: format!("l{i}"),
        leds: vec![led(i as f64), led(i as f64 + 0.2)],
    };
    let base = MapDocument {
        id: "m".into(),
        name: "n".into(),
        palette: vec!["red".into()],
        max_led_spread_m: 0.5,
        survey_sigma_m: None,
        landmarks: (0..MAX_LANDMARKS).map(landmark).collect(),
    };
    // The limit itself is fine (every signature repeats: one warning per landmark but the
    // first), one more is not.
    assert_eq!(validate_map(&base).map(|w| w.len()), Ok(MAX_LANDMARKS - 1));
    let mut many = base.clone();
    many.landmarks.push(landmark(MAX_LANDMARKS));
    let errors = validate_map(&many).unwrap_err();
    assert_eq!(
        errors.iter().map(|e| e.field.as_str()).collect::<Vec<_>>(),
        ["landmarks"]
    );
    let long = MapDocument {
        id: "i".repeat(1_000_000),
        name: "n".repeat(1_000_000),
        landmarks: vec![],
        ..base
    };
    let json = serde_json::to_string(&long).unwrap();
    let parsed: MapDocument = serde_json::from_str(&json).unwrap();
    let fields: Vec<String> = validate_map(&parsed)
        .unwrap_err()
        .into_iter()
        .map(|e| e.field)
        .collect();
    assert_eq!(fields, ["id", "name"]);
}
