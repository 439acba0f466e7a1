//! Validation of map documents and ids: every rule names the field it checks.

use std::collections::{HashMap, HashSet};

use super::document::{Landmark, MapDocument, Warning};
use crate::FieldError;

/// Most landmarks one map may hold.
pub const MAX_LANDMARKS: usize = 10_000;
/// Fewest LEDs a landmark may have (the paper's two-LED minimum, eqs. 1–3).
pub const MIN_LEDS: usize = 2;
/// Most LEDs a landmark may have (bounds the identification's assignment search).
pub const MAX_LEDS: usize = 8;
/// Largest height difference between the LEDs of one landmark, metres
/// (a landmark is one fixture on one ceiling).
pub const MAX_LED_HEIGHT_SPREAD_M: f64 = 0.10;
/// Smallest horizontal distance between two LEDs of one landmark, metres.
pub const MIN_LED_SEPARATION_M: f64 = 0.01;
/// Most colours a palette may hold.
pub const MAX_PALETTE: usize = 32;
/// Longest id, in bytes.
pub const MAX_ID_LEN: usize = 64;
/// Longest name, in characters.
pub const MAX_NAME_LEN: usize = 200;
/// Largest |x| or |y| of an LED, metres.
pub const MAX_COORD_M: f64 = 100_000.0;
/// Highest ceiling an LED may hang from, metres.
pub const MAX_HEIGHT_M: f64 = 50.0;
/// Largest allowed `survey_sigma_m`, metres.
pub const MAX_SURVEY_SIGMA_M: f64 = 0.5;
/// Largest allowed `max_led_spread_m`, metres.
pub const MAX_SPREAD_M: f64 = 5.0;

/// Checks an id: 1–64 characters of `A–Z a–z 0–9 . _ -`, starting with a
/// letter or digit.
pub fn check_id(field: &str, id: &str) -> Result<(), FieldError> {
    let ok_chars = id
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'.' | b'_' | b'-'));
    let starts_ok = id.bytes().next().is_some_and(|b| b.is_ascii_alphanumeric());
    if id.is_empty() || id.len() > MAX_ID_LEN || !ok_chars || !starts_ok {
        return Err(FieldError::new(
            field,
            format!(
                "must be 1–{MAX_ID_LEN} characters of letters, digits, '.', '_' or '-', starting with a letter or digit"
            ),
        ));
    }
    Ok(())
}

/// Checks a human-readable name: 1–200 characters, no control characters.
pub fn check_name(field: &str, name: &str) -> Result<(), FieldError> {
    let len = name.chars().count();
    if name.trim().is_empty() || len > MAX_NAME_LEN || name.chars().any(char::is_control) {
        return Err(FieldError::new(
            field,
            format!("must be 1–{MAX_NAME_LEN} characters without control characters"),
        ));
    }
    Ok(())
}

/// Validates a whole map document. Returns the warnings when it may be stored,
/// or every broken rule.
pub fn validate_map(doc: &MapDocument) -> Result<Vec<Warning>, Vec<FieldError>> {
    let mut errors = Vec::new();
    errors.extend(check_id("id", &doc.id).err());
    errors.extend(check_name("name", &doc.name).err());
    check_palette(&doc.palette, &mut errors);
    if !(doc.max_led_spread_m.is_finite()
        && doc.max_led_spread_m > 0.0
        && doc.max_led_spread_m <= MAX_SPREAD_M)
    {
        errors.push(FieldError::new(
            "max_led_spread_m",
            format!("must be a number in (0, {MAX_SPREAD_M}] metres"),
        ));
    }
    if let Some(s) = doc.survey_sigma_m
        && !(s.is_finite() && s > 0.0 && s <= MAX_SURVEY_SIGMA_M)
    {
        errors.push(FieldError::new(
            "survey_sigma_m",
            format!("must be a number in (0, {MAX_SURVEY_SIGMA_M}] metres"),
        ));
    }
    if doc.landmarks.len() > MAX_LANDMARKS {
        errors.push(FieldError::new(
            "landmarks",
            format!("at most {MAX_LANDMARKS} landmarks per map"),
        ));
    }
    let palette: HashSet<&str> = doc.palette.iter().map(String::as_str).collect();
    let mut seen = HashSet::new();
    for (i, landmark) in doc.landmarks.iter().enumerate() {
        let path = format!("landmarks[{i}]");
        if !seen.insert(landmark.id.as_str()) {
            errors.push(FieldError::new(
                format!("{path}.id"),
                format!("duplicate landmark id `{}`", landmark.id),
            ));
        }
        check_landmark(&path, landmark, &palette, doc.max_led_spread_m, &mut errors);
    }
    if errors.is_empty() {
        Ok(signature_warnings(&doc.landmarks))
    } else {
        Err(errors)
    }
}

fn check_palette(palette: &[String], errors: &mut Vec<FieldError>) {
    if palette.is_empty() || palette.len() > MAX_PALETTE {
        errors.push(FieldError::new(
            "palette",
            format!("must list 1–{MAX_PALETTE} colour names"),
        ));
    }
    let mut seen = HashSet::new();
    for (i, colour) in palette.iter().enumerate() {
        errors.extend(check_id(&format!("palette[{i}]"), colour).err());
        if !seen.insert(colour.as_str()) {
            errors.push(FieldError::new(
                format!("palette[{i}]"),
                format!("duplicate colour `{colour}`"),
            ));
        }
    }
}

/// Validates one landmark against the map's palette and spread; `path` is its
/// field path (`landmarks[3]`).
pub fn check_landmark(
    path: &str,
    landmark: &Landmark,
    palette: &HashSet<&str>,
    max_spread_m: f64,
    errors: &mut Vec<FieldError>,
) {
    errors.extend(check_id(&format!("{path}.id"), &landmark.id).err());
    let n = landmark.leds.len();
    if !(MIN_LEDS..=MAX_LEDS).contains(&n) {
        errors.push(FieldError::new(
            format!("{path}.leds"),
            format!("a landmark needs {MIN_LEDS}–{MAX_LEDS} LEDs, found {n}"),
        ));
        // Checking each LED (and each pair) of an oversized landmark would only multiply the
        // errors, quadratically for the pairs.
        if n > MAX_LEDS {
            return;
        }
    }
    let mut all_finite = true;
    for (j, led) in landmark.leds.iter().enumerate() {
        let led_path = format!("{path}.leds[{j}]");
        if !palette.contains(led.colour.as_str()) {
            errors.push(FieldError::new(
                format!("{led_path}.colour"),
                format!("`{}` is not in the map's palette", led.colour),
            ));
        }
        for (axis, value) in [("x", led.x), ("y", led.y)] {
            if !value.is_finite() || value.abs() > MAX_COORD_M {
                all_finite = false;
                errors.push(FieldError::new(
                    format!("{led_path}.{axis}"),
                    format!("must be a finite number within ±{MAX_COORD_M} m"),
                ));
            }
        }
        if !led.z.is_finite() || led.z <= 0.0 || led.z > MAX_HEIGHT_M {
            all_finite = false;
            errors.push(FieldError::new(
                format!("{led_path}.z"),
                format!("must be a height in (0, {MAX_HEIGHT_M}] m above the floor"),
            ));
        }
    }
    if all_finite {
        check_spread(path, landmark, max_spread_m, errors);
    }
}

fn check_spread(path: &str, landmark: &Landmark, max_spread_m: f64, errors: &mut Vec<FieldError>) {
    for (a, la) in landmark.leds.iter().enumerate() {
        for (b, lb) in landmark.leds.iter().enumerate().skip(a + 1) {
            let horizontal = ((la.x - lb.x).powi(2) + (la.y - lb.y).powi(2)).sqrt();
            let d = (horizontal.powi(2) + (la.z - lb.z).powi(2)).sqrt();
            if d > max_spread_m {
                errors.push(FieldError::new(
                    format!("{path}.leds"),
                    format!(
                        "LEDs {a} and {b} are {d:.3} m apart, more than the map's max_led_spread_m {max_spread_m} m"
                    ),
                ));
            } else if horizontal < MIN_LED_SEPARATION_M {
                errors.push(FieldError::new(
                    format!("{path}.leds"),
                    format!(
                        "LEDs {a} and {b} are less than {MIN_LED_SEPARATION_M} m apart horizontally"
                    ),
                ));
            } else if (la.z - lb.z).abs() > MAX_LED_HEIGHT_SPREAD_M {
                errors.push(FieldError::new(
                    format!("{path}.leds"),
                    format!(
                        "LEDs {a} and {b} differ by more than {MAX_LED_HEIGHT_SPREAD_M} m in height"
                    ),
                ));
            }
        }
    }
}

/// Colour signature of a landmark: its colour names, sorted.
pub fn signature(landmark: &Landmark) -> Vec<&str> {
    let mut colours: Vec<&str> = landmark.leds.iter().map(|l| l.colour.as_str()).collect();
    colours.sort_unstable();
    colours
}

fn signature_warnings(landmarks: &[Landmark]) -> Vec<Warning> {
    let mut first_with: HashMap<Vec<&str>, &str> = HashMap::new();
    let mut warnings = Vec::new();
    for (i, landmark) in landmarks.iter().enumerate() {
        let sig = signature(landmark);
        if let Some(other) = first_with.get(&sig) {
            warnings.push(Warning {
                field: format!("landmarks[{i}]"),
                message: format!(
                    "`{}` has the same colour signature as `{other}`; the server tells them apart by the robot's predicted pose and refuses to guess when it cannot",
                    landmark.id
                ),
            });
        } else {
            first_with.insert(sig, &landmark.id);
        }
    }
    warnings
}
