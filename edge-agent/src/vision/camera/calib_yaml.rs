//! Calibration YAML reader: ROS `camera_calibration` files and the variants met in the wild.
//!
//! Accepted:
//! - ROS keys `image_width`, `image_height`, `camera_matrix`, `distortion_model`,
//!   `distortion_coefficients` (also the misspelt `distortion_coefficents`, and `distortion_coeffs` /
//!   `dist_coeffs`); keys match case-insensitively when no exact match exists (OpenCV's sample
//!   writes `Camera_Matrix`, `image_Width`).
//! - Matrices as `{rows, cols, data}` (rows × cols checked against the data), as flat lists, or as
//!   lists of rows.
//! - OpenCV FileStorage YAML: the non-standard `%YAML:1.0` directive and `!!opencv-matrix` tags are
//!   removed before parsing (`dt` is ignored: every value is read as a number).
//! - `distortion_model`: `plumb_bob` (also `radtan`; 0, 4 or 5 coefficients, missing ones are zero)
//!   or `equidistant` (also `fisheye`, `equi`; 4 coefficients). When the key is absent the model is
//!   plumb_bob, as in OpenCV's `calibrateCamera` output.

use std::path::Path;

use nalgebra::Matrix3;
use yaml_rust2::{Yaml, YamlLoader};

use super::calib::{CalibError, CameraModel, Distortion, invalid};

impl CameraModel {
    /// Parses ROS `camera_calibration` YAML or OpenCV FileStorage YAML (ROS keys, the misspelt `distortion_coefficents`, flat lists, OpenCV `!!opencv-matrix`).
    pub fn from_yaml_str(text: &str) -> Result<Self, CalibError> {
        parse(text)
    }

    /// Reads and parses a calibration file (the only I/O of the vision module).
    pub fn from_yaml_file(path: impl AsRef<Path>) -> Result<Self, CalibError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| CalibError::Io {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        Self::from_yaml_str(&text)
    }
}

/// Largest calibration file, bytes: a real one is a few hundred.
const MAX_BYTES: usize = 1 << 20;
/// Deepest nesting of sequences and mappings a calibration file may have; a real one has 2.
/// The YAML loader recurses once per level, so thousands of levels would overflow the stack.
const MAX_NESTING: usize = 32;

/// Refuses text too large or too deeply nested for a calibration before the YAML loader sees it.
/// Nesting is counted from flow brackets and from block-sequence dashes on a line (`- - - 1`);
/// indentation adds at most one level per line and is bounded by the line's length.
fn check_shape(text: &str) -> Result<(), CalibError> {
    if text.len() > MAX_BYTES {
        return Err(CalibError::Yaml(format!(
            "the file is larger than {MAX_BYTES} bytes"
        )));
    }
    let mut flow = 0usize;
    for line in text.lines() {
        let trimmed = line.trim_start();
        let indent = line.len() - trimmed.len();
        let dashes = trimmed
            .split(' ')
            .take_while(|t| *t == "-" || t.is_empty())
            .filter(|t| *t == "-")
            .count();
        for c in line.chars() {
            match c {
                '[' | '{' => flow += 1,
                ']' | '}' => flow = flow.saturating_sub(1),
                _ => {}
            }
        }
        if dashes + flow > MAX_NESTING || indent > 4 * MAX_NESTING {
            return Err(CalibError::Yaml(format!(
                "nested deeper than {MAX_NESTING} levels"
            )));
        }
    }
    Ok(())
}

/// Parses a calibration document (see the module docs).
fn parse(text: &str) -> Result<CameraModel, CalibError> {
    check_shape(text)?;
    let cleaned = preprocess(text);
    let docs = YamlLoader::load_from_str(&cleaned).map_err(|e| CalibError::Yaml(e.to_string()))?;
    let doc = docs
        .into_iter()
        .next()
        .ok_or_else(|| CalibError::Yaml("empty document".into()))?;
    if doc.as_hash().is_none() {
        return Err(CalibError::Yaml("top level is not a mapping".into()));
    }
    let width = read_size(&doc, "image_width")?;
    let height = read_size(&doc, "image_height")?;
    let k_data = read_matrix(&doc, "camera_matrix", &["camera_matrix"])?;
    if k_data.len() != 9 {
        return Err(invalid(
            "camera_matrix",
            format!("needs 9 values (3×3), got {}", k_data.len()),
        ));
    }
    let k = Matrix3::from_row_slice(&k_data);
    let model = read_distortion(&doc)?;
    CameraModel::new(width, height, k, model)
}

/// Removes `%…` directives (OpenCV writes the invalid `%YAML:1.0`) and OpenCV's matrix tags.
fn preprocess(text: &str) -> String {
    text.lines()
        .filter(|l| !l.trim_start().starts_with('%'))
        .map(|l| {
            l.replace("!!opencv-nd-matrix", "")
                .replace("!!opencv-matrix", "")
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// Value of the first of `names` present (exact match first, then case-insensitive).
fn lookup<'a>(doc: &'a Yaml, names: &[&str]) -> Option<&'a Yaml> {
    let hash = doc.as_hash()?;
    for name in names {
        if let Some(v) = hash.get(&Yaml::String((*name).to_owned())) {
            return Some(v);
        }
    }
    hash.iter().find_map(|(k, v)| {
        let k = k.as_str()?;
        names.iter().any(|n| n.eq_ignore_ascii_case(k)).then_some(v)
    })
}

fn number(v: &Yaml) -> Option<f64> {
    match v {
        Yaml::Integer(i) => Some(*i as f64),
        Yaml::Real(s) | Yaml::String(s) => s.trim().parse::<f64>().ok(),
        _ => None,
    }
}

fn read_size(doc: &Yaml, key: &'static str) -> Result<u32, CalibError> {
    let v = lookup(doc, &[key]).ok_or(CalibError::Missing { key })?;
    let n = number(v).ok_or_else(|| invalid(key, "is not a number"))?;
    if n.fract() != 0.0 || !(1.0..=65535.0).contains(&n) {
        return Err(invalid(
            key,
            format!("must be an integer in 1..=65535, got {n}"),
        ));
    }
    Ok(n as u32)
}

/// Reads a matrix given as `{rows, cols, data}`, a flat list or a list of rows; returns row-major data.
fn read_matrix(doc: &Yaml, key: &'static str, names: &[&str]) -> Result<Vec<f64>, CalibError> {
    let v = lookup(doc, names).ok_or(CalibError::Missing { key })?;
    let (data, shape) = match v {
        Yaml::Hash(_) => {
            let data = lookup(v, &["data"]).ok_or_else(|| invalid(key, "has no `data` list"))?;
            let dim = |name: &str| lookup(v, &[name]).and_then(number);
            (data, dim("rows").zip(dim("cols")))
        }
        Yaml::Array(_) => (v, None),
        _ => {
            return Err(invalid(
                key,
                "is neither a list nor a {rows, cols, data} mapping",
            ));
        }
    };
    let items = data
        .as_vec()
        .ok_or_else(|| invalid(key, "`data` is not a list"))?;
    let mut out = Vec::with_capacity(items.len());
    for item in items {
        match item {
            Yaml::Array(row) => {
                for x in row {
                    out.push(number(x).ok_or_else(|| invalid(key, "has a non-numeric entry"))?);
                }
            }
            x => out.push(number(x).ok_or_else(|| invalid(key, "has a non-numeric entry"))?),
        }
    }
    if let Some((rows, cols)) = shape
        && rows * cols != out.len() as f64
    {
        return Err(invalid(
            key,
            format!(
                "rows × cols = {rows} × {cols} but data has {} values",
                out.len()
            ),
        ));
    }
    Ok(out)
}

fn read_distortion(doc: &Yaml) -> Result<Distortion, CalibError> {
    const KEY: &str = "distortion_coefficients";
    let name = match lookup(doc, &["distortion_model"]) {
        None => "plumb_bob".to_owned(),
        Some(v) => v
            .as_str()
            .ok_or_else(|| invalid("distortion_model", "is not a string"))?
            .trim()
            .to_ascii_lowercase(),
    };
    let d = read_matrix(
        doc,
        KEY,
        &[
            KEY,
            "distortion_coefficents",
            "distortion_coeffs",
            "dist_coeffs",
        ],
    )?;
    match name.as_str() {
        "plumb_bob" | "radtan" => {
            if !matches!(d.len(), 0 | 4 | 5) {
                return Err(invalid(
                    KEY,
                    format!("plumb_bob needs 0, 4 or 5 values, got {}", d.len()),
                ));
            }
            let c = |i: usize| d.get(i).copied().unwrap_or(0.0);
            Ok(Distortion::PlumbBob {
                k1: c(0),
                k2: c(1),
                p1: c(2),
                p2: c(3),
                k3: c(4),
            })
        }
        "equidistant" | "fisheye" | "equi" => {
            if d.len() != 4 {
                return Err(invalid(
                    KEY,
                    format!("equidistant needs 4 values, got {}", d.len()),
                ));
            }
            Ok(Distortion::Equidistant {
                k1: d[0],
                k2: d[1],
                k3: d[2],
                k4: d[3],
            })
        }
        other => Err(invalid(
            "distortion_model",
            format!("`{other}` is not supported (plumb_bob or equidistant)"),
        )),
    }
}

#[cfg(test)]
mod tests;
