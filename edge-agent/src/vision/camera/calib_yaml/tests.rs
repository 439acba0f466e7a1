use super::*;
use crate::vision::Projection;
use approx::assert_relative_eq;
use proptest::collection::vec;
use proptest::prelude::*;

fn fixture(name: &str) -> String {
    let path = format!(
        "{}/src/vision/camera/testdata/{name}",
        env!("CARGO_MANIFEST_DIR")
    );
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

#[test]
fn standard_ros_file() {
    let cam = CameraModel::from_yaml_str(&fixture("ros_plumb_bob.yaml")).unwrap();
    assert_eq!((cam.width(), cam.height()), (640, 480));
    assert_relative_eq!(cam.k()[(0, 0)], 517.3);
    assert_relative_eq!(cam.k()[(1, 2)], 238.9);
    assert_eq!(
        *cam.model(),
        Distortion::PlumbBob {
            k1: -0.2834,
            k2: 0.0739,
            p1: 0.00019,
            p2: 0.00176,
            k3: 0.0
        }
    );
}

#[test]
fn misspelt_coefficients_key_and_equidistant() {
    let cam = CameraModel::from_yaml_str(&fixture("ros_misspelt_equidistant.yaml")).unwrap();
    assert_eq!(
        *cam.model(),
        Distortion::Equidistant {
            k1: 0.015,
            k2: 0.0,
            k3: 0.0,
            k4: 0.0
        }
    );
    assert_relative_eq!(cam.k()[(0, 2)], 1280.0 / 4.05, epsilon = 1e-9);
}

#[test]
fn flat_lists() {
    let cam = CameraModel::from_yaml_str(&fixture("flat_lists.yaml")).unwrap();
    assert_relative_eq!(cam.k()[(0, 0)], 600.0);
    assert_relative_eq!(cam.k()[(1, 1)], 601.5);
    assert_eq!(
        *cam.model(),
        Distortion::PlumbBob {
            k1: -0.1,
            k2: 0.01,
            p1: 0.0,
            p2: 0.0,
            k3: 0.0
        }
    );
}

#[test]
fn opencv_file_storage() {
    let cam = CameraModel::from_yaml_str(&fixture("opencv_matrix.yaml")).unwrap();
    assert_eq!((cam.width(), cam.height()), (1280, 720));
    assert_relative_eq!(cam.k()[(0, 0)], 912.5);
    assert_relative_eq!(cam.k()[(0, 2)], 640.25);
    assert_eq!(
        *cam.model(),
        Distortion::PlumbBob {
            k1: 0.11,
            k2: -0.23,
            p1: 0.001,
            p2: -0.002,
            k3: 0.05
        }
    );
}

#[test]
fn errors_name_the_key() {
    let err = CameraModel::from_yaml_str(&fixture("missing_camera_matrix.yaml")).unwrap_err();
    assert_eq!(
        err,
        CalibError::Missing {
            key: "camera_matrix"
        }
    );
    assert!(err.to_string().contains("`camera_matrix`"));

    let ros = fixture("ros_plumb_bob.yaml");
    let no_width = ros.replace("image_width: 640\n", "");
    assert_eq!(
        CameraModel::from_yaml_str(&no_width).unwrap_err(),
        CalibError::Missing { key: "image_width" }
    );
    let no_dist = ros.replace("distortion_coefficients:", "other_thing:");
    assert_eq!(
        CameraModel::from_yaml_str(&no_dist).unwrap_err(),
        CalibError::Missing {
            key: "distortion_coefficients"
        }
    );
    let bad_rows = ros.replace("rows: 3\n  cols: 3", "rows: 2\n  cols: 3");
    let err = CameraModel::from_yaml_str(&bad_rows).unwrap_err();
    assert!(
        matches!(
            err,
            CalibError::Invalid {
                key: "camera_matrix",
                ..
            }
        ),
        "{err}"
    );
    let bad_model = ros.replace("plumb_bob", "rational_polynomial");
    let err = CameraModel::from_yaml_str(&bad_model).unwrap_err();
    assert!(
        matches!(
            err,
            CalibError::Invalid {
                key: "distortion_model",
                ..
            }
        ),
        "{err}"
    );
    let text = ros.replace("517.3", "five");
    let err = CameraModel::from_yaml_str(&text).unwrap_err();
    assert!(
        matches!(
            err,
            CalibError::Invalid {
                key: "camera_matrix",
                ..
            }
        ),
        "{err}"
    );
    assert!(matches!(
        CameraModel::from_yaml_str("a: [1, 2"),
        Err(CalibError::Yaml(_))
    ));
}

#[test]
fn unreadable_file_names_the_path() {
    let err = CameraModel::from_yaml_file("/nonexistent/calib.yaml").unwrap_err();
    assert!(err.to_string().contains("/nonexistent/calib.yaml"), "{err}");
}

// Fuzz properties: fixed-seed runners (ChaCha, constant seed, no failure files).

const FIXTURES: [&str; 5] = [
    "ros_plumb_bob.yaml",
    "ros_misspelt_equidistant.yaml",
    "flat_lists.yaml",
    "opencv_matrix.yaml",
    "missing_camera_matrix.yaml",
];

/// The keys an error may name.
const KEYS: [&str; 5] = [
    "image_width",
    "image_height",
    "camera_matrix",
    "distortion_model",
    "distortion_coefficients",
];

/// YAML syntax, OpenCV extras, the reader's keys and awkward numbers, for token soups and
/// insertions.
const TOKENS: &[&str] = &[
    "\n",
    " ",
    "  ",
    "\t",
    "- ",
    ":",
    ": ",
    "[",
    "]",
    "{",
    "}",
    ",",
    "#",
    "\"",
    "'",
    "? ",
    "|",
    ">",
    "~",
    "---\n",
    "...\n",
    "%YAML:1.0\n",
    "!!opencv-matrix",
    "!!opencv-nd-matrix",
    "!!str ",
    "!!float ",
    "&a ",
    "*a",
    "<<: *a",
    "null",
    "nan",
    ".nan",
    ".inf",
    "-.inf",
    "1e309",
    "-1e309",
    "1e-320",
    "0x1F",
    "0o17",
    "-0",
    "0",
    "1",
    "3",
    "-1",
    "0.5",
    "65535",
    "65536",
    "65535.5",
    "4294967296",
    "9223372036854775808",
    "-9223372036854775809",
    "1.7976931348623157e308",
    "rows",
    "cols",
    "data",
    "dt: d",
    "rows: 3",
    "cols: 3",
    "rows: 1",
    "cols: 5",
    "data: [",
    "data: []",
    "[1, 2, 3]",
    "[[1, 0, 0], [0, 1, 0]]",
    "image_width",
    "image_height",
    "Image_Width",
    "camera_matrix",
    "Camera_Matrix",
    "distortion_model",
    "distortion_coefficients",
    "distortion_coefficents",
    "distortion_coeffs",
    "dist_coeffs",
    "plumb_bob",
    "radtan",
    "equidistant",
    "fisheye",
    "equi",
    "rational_polynomial",
    "\u{feff}",
    "\u{e9}",
    "\u{0}",
    "\r\n",
];

/// The parser's contract on any text: no panic; an error names a known key (or says why
/// the text is not YAML); a parsed camera passes its own validation again and projects
/// without panicking.
fn check_parse(text: &str) -> Result<(), TestCaseError> {
    match CameraModel::from_yaml_str(text) {
        Ok(cam) => {
            prop_assert!(cam.width() >= 1 && cam.height() >= 1);
            let k = cam.k();
            prop_assert!(k.iter().all(|v| v.is_finite()));
            prop_assert!(k[(0, 0)] > 0.0 && k[(1, 1)] > 0.0);
            prop_assert!(k[(1, 0)] == 0.0 && k[(2, 0)] == 0.0 && k[(2, 1)] == 0.0);
            prop_assert!((k[(2, 2)] - 1.0).abs() <= 1e-9);
            prop_assert!(cam.model().is_finite());
            // Field by field: the inverse of a K with a focal length near f64::MAX holds
            // NaN, which never compares equal.
            let again = CameraModel::new(cam.width(), cam.height(), *k, *cam.model())
                .map_err(|e| TestCaseError::fail(format!("re-validation: {e}")))?;
            prop_assert_eq!((again.width(), again.height()), (cam.width(), cam.height()));
            prop_assert_eq!((again.k(), again.model()), (cam.k(), cam.model()));
            prop_assert_eq!(again.field_limit().to_bits(), cam.field_limit().to_bits());
            let limit = cam.field_limit();
            prop_assert!(limit.is_finite() && limit >= 0.0, "field limit {}", limit);
            let (w, h) = (f64::from(cam.width()), f64::from(cam.height()));
            for (u, v) in [(0.0, 0.0), (k[(0, 2)], k[(1, 2)]), (w - 1.0, h - 1.0)] {
                if let Some(ray) = cam.unproject(&nalgebra::Vector2::new(u, v)) {
                    prop_assert!(ray.iter().all(|c| c.is_finite()), "{}", ray);
                    let _ = cam.project(&ray);
                }
            }
            let _ = cam.project(&nalgebra::Vector3::new(0.3, -0.2, 1.0));
        }
        Err(CalibError::Missing { key }) => prop_assert!(KEYS.contains(&key), "{}", key),
        Err(err @ CalibError::Invalid { key, .. }) => {
            prop_assert!(KEYS.contains(&key), "{}", err);
            prop_assert!(err.to_string().contains(&format!("`{key}`")), "{}", err);
        }
        Err(CalibError::Yaml(reason)) => prop_assert!(!reason.is_empty()),
        Err(err @ CalibError::Io { .. }) => prop_assert!(false, "no I/O here: {}", err),
    }
    Ok(())
}

/// One edit of a calibration text.
#[derive(Debug, Clone)]
enum Edit {
    /// Insert a token at a character position.
    Insert(usize, &'static str),
    /// Delete up to `n` characters from a position.
    Delete(usize, usize),
    /// Overwrite one character.
    Replace(usize, char),
    /// Replace the i-th number with a token.
    Number(usize, &'static str),
    /// Duplicate, delete, indent or dedent a line, or swap it with another.
    DuplicateLine(usize),
    DeleteLine(usize),
    IndentLine(usize),
    DedentLine(usize),
    SwapLines(usize, usize),
}

fn edit() -> impl Strategy<Value = Edit> {
    let token = || prop::sample::select(TOKENS);
    prop_oneof![
        3 => (any::<usize>(), token()).prop_map(|(i, t)| Edit::Insert(i, t)),
        2 => (any::<usize>(), 1usize..12).prop_map(|(i, n)| Edit::Delete(i, n)),
        2 => (any::<usize>(), any::<char>()).prop_map(|(i, c)| Edit::Replace(i, c)),
        4 => (any::<usize>(), token()).prop_map(|(i, t)| Edit::Number(i, t)),
        1 => any::<usize>().prop_map(Edit::DuplicateLine),
        2 => any::<usize>().prop_map(Edit::DeleteLine),
        1 => any::<usize>().prop_map(Edit::IndentLine),
        1 => any::<usize>().prop_map(Edit::DedentLine),
        1 => (any::<usize>(), any::<usize>()).prop_map(|(i, j)| Edit::SwapLines(i, j)),
    ]
}

fn apply(text: &str, edit: &Edit) -> String {
    let chars: Vec<char> = text.chars().collect();
    let n = chars.len();
    let mut lines: Vec<String> = text.split('\n').map(str::to_owned).collect();
    let nl = lines.len();
    match *edit {
        Edit::Insert(i, t) => {
            let i = i % (n + 1);
            let mut out: String = chars[..i].iter().collect();
            out.push_str(t);
            out.extend(&chars[i..]);
            return out;
        }
        Edit::Delete(i, k) if n > 0 => {
            let i = i % n;
            let end = (i + k).min(n);
            return chars[..i].iter().chain(&chars[end..]).collect();
        }
        Edit::Replace(i, c) if n > 0 => {
            let mut chars = chars;
            chars[i % n] = c;
            return chars.into_iter().collect();
        }
        Edit::Number(i, t) => {
            // Maximal runs of number characters that start with a digit or a sign.
            let is_num = |c: char| c.is_ascii_digit() || matches!(c, '.' | 'e' | 'E' | '+' | '-');
            let mut runs = Vec::new();
            let mut j = 0;
            while j < n {
                if chars[j].is_ascii_digit()
                    || (chars[j] == '-' && j + 1 < n && chars[j + 1].is_ascii_digit())
                {
                    let start = j;
                    while j < n && is_num(chars[j]) {
                        j += 1;
                    }
                    runs.push((start, j));
                } else {
                    j += 1;
                }
            }
            if runs.is_empty() {
                return text.to_owned();
            }
            let (a, b) = runs[i % runs.len()];
            let mut out: String = chars[..a].iter().collect();
            out.push_str(t);
            out.extend(&chars[b..]);
            return out;
        }
        Edit::DuplicateLine(i) => {
            let l = lines[i % nl].clone();
            lines.insert(i % nl, l);
        }
        Edit::DeleteLine(i) => {
            lines.remove(i % nl);
        }
        Edit::IndentLine(i) => lines[i % nl].insert_str(0, "  "),
        Edit::DedentLine(i) => {
            let l = &mut lines[i % nl];
            let trimmed = l.trim_start().to_owned();
            *l = trimmed;
        }
        Edit::SwapLines(i, j) => lines.swap(i % nl, j % nl),
        Edit::Delete(..) | Edit::Replace(..) => return text.to_owned(),
    }
    lines.join("\n")
}

/// Fuzz: arbitrary text (any Unicode, YAML-like characters, soups of YAML tokens and the
/// reader's keys) never panics the parser and every result keeps the contract of
/// [`check_parse`]. 2000 cases.
#[test]
fn fuzz_arbitrary_text_parses_or_names_the_problem() {
    let soup = vec(prop::sample::select(TOKENS), 0..60).prop_map(|t| t.concat());
    let text = prop_oneof![
        any::<String>(),
        "[a-z_:\\[\\]{}0-9., \\n#&*!%'\"-]{0,300}",
        soup,
    ];
    crate::fuzzing::fuzz_runner(2000, 0xCA)
        .run(&text, |text| check_parse(&text))
        .unwrap();
}

/// Fuzz: the valid test files, each mutated by 1–8 edits (tokens inserted, characters
/// deleted or overwritten, numbers replaced by extreme or non-numeric ones, lines
/// duplicated, deleted, re-indented or swapped), keep the contract of [`check_parse`].
/// 2000 cases.
#[test]
fn fuzz_mutated_calibration_files_parse_or_name_the_problem() {
    let texts: Vec<String> = FIXTURES.iter().map(|f| fixture(f)).collect();
    for t in &texts {
        check_parse(t).unwrap();
    }
    let input = (0..texts.len(), vec(edit(), 1..8));
    crate::fuzzing::fuzz_runner(2000, 0xCB)
        .run(&input, |(which, edits)| {
            let mut text = texts[which].clone();
            for e in &edits {
                text = apply(&text, e);
            }
            check_parse(&text)
        })
        .unwrap();
}

/// Structured garbage in a well-formed file: a plausible camera (integer size, K of the
/// form `[fx s cx; 0 fy cy; 0 0 1]`, small coefficients) with each value replaced, now and
/// then, by an extreme one (NaN, infinities, subnormals, huge, negative, fractional sizes).
/// Size and coefficient counts vary too. A parsed camera passes its own validation. 2000
/// cases.
#[test]
fn fuzz_extreme_values_in_a_well_formed_file() {
    let garbage = prop_oneof![
        2 => prop::sample::select(vec![
            0.0, -0.0, 1.0, -1.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY, f64::MAX,
            f64::MIN, f64::MIN_POSITIVE, 5e-324, 1e300, -1e300, 65535.0, 65536.0, 0.5,
            1e-9, 1.0 + 1e-9,
        ]),
        1 => -2000.0f64..2000.0,
        1 => any::<f64>(),
    ]
    .boxed();
    // Mostly the plausible value, one time in twenty garbage.
    let slot = move |sane: BoxedStrategy<f64>| prop_oneof![19 => sane, 1 => garbage.clone()];
    let coefficient = slot.clone();
    let size = || slot((1u32..5000).prop_map(f64::from).boxed());
    let focal = || slot((1.0f64..3000.0).boxed());
    let centre = || slot((0.0f64..2000.0).boxed());
    let exact = |v: f64| slot(Just(v).boxed());
    let skew = slot(prop_oneof![4 => Just(0.0), 1 => -1.0f64..1.0].boxed());
    let k = (
        (focal(), skew, centre()),
        (exact(0.0), focal(), centre()),
        (exact(0.0), exact(0.0), exact(1.0)),
    )
        .prop_map(|((a, b, c), (d, e, f), (g, h, i))| vec![a, b, c, d, e, f, g, h, i]);
    let d_len =
        prop_oneof![2 => Just(4usize), 2 => Just(5usize), 1 => Just(0usize), 1 => 0usize..8];
    let d = d_len.prop_flat_map(move |n| vec(coefficient((-0.5f64..0.5).boxed()), n));
    let model = prop::sample::select(vec!["plumb_bob", "equidistant", "fisheye", "radtan"]);
    let input = ((size(), size()), k, model, d);
    crate::fuzzing::fuzz_runner(2000, 0xCC)
        .run(&input, |((w, h), k, model, d)| {
            // `{:?}` writes NaN and inf, which the YAML reader sees as strings; both are
            // refused by the number rules.
            let list = |v: &[f64]| {
                let items: Vec<String> = v.iter().map(|x| format!("{x:?}")).collect();
                format!("[{}]", items.join(", "))
            };
            let text = format!(
                "image_width: {w:?}\nimage_height: {h:?}\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: {}\ndistortion_model: {model}\ndistortion_coefficients: {}\n",
                list(&k),
                list(&d)
            );
            check_parse(&text)
        })
        .unwrap();
}

/// Deep nesting and long inputs: flow collections deeper than the YAML reader's limit, deep
/// block sequences, long keys and long lists are refused or parsed without a panic.
#[test]
fn deep_and_long_inputs_are_refused_without_a_panic() {
    let texts = [
        "[".repeat(300),
        format!("camera_matrix: {}{}", "[".repeat(200), "]".repeat(200)),
        format!("camera_matrix: {}1{}", "{a: ".repeat(100), "}".repeat(100)),
        (0..200).map(|i| format!("{}- \n", " ".repeat(i))).collect(),
        format!("{}: 1\n", "k".repeat(100_000)),
        // Once a stack overflow in the YAML loader (aborting the process), now refused first.
        format!("{}1", "- ".repeat(20_000)),
        format!("a: {}1{}", "[".repeat(20_000), "]".repeat(20_000)),
        "x".repeat(2 << 20),
        format!(
            "image_width: 640\nimage_height: 480\ncamera_matrix: [{}]\ndistortion_coefficients: []\n",
            vec!["1.0"; 100_000].join(", ")
        ),
    ];
    for text in &texts {
        let err = CameraModel::from_yaml_str(text).expect_err("refused");
        check_parse(text).unwrap();
        assert!(!err.to_string().is_empty());
    }
}
