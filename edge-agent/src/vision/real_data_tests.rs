//! The real ceiling-light frames of `shared/data/cycloid-ceiling` (monochrome mode, equidistant
//! calibration from its README): the set of blobs must be stable from frame to frame.

use nalgebra::Vector2;

use super::calib::CameraModel;
use super::leds::DetectorParams;
use super::pipeline::{LedBearing, Pipeline, PipelineParams};
use super::test_support::shared_data_dir;
use asterism_model::CameraMount;

const FRAMES: usize = 100;
/// Blobs smaller than this are slivers of panels at the fisheye's rim.
const MIN_AREA_PX: u32 = 150;

fn pipeline() -> Pipeline {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/src/vision/testdata/ros_misspelt_equidistant.yaml"
    );
    let model = CameraModel::from_yaml_file(path).unwrap();
    // README: the optical axis is tilted 22° about the camera's y axis.
    let mounting = CameraMount {
        roll_rad: -22f64.to_radians(),
        ..CameraMount::default()
    };
    let params = DetectorParams {
        floor: 128,
        min_area_px: MIN_AREA_PX,
        max_area_px: 20_000,
        ..DetectorParams::default()
    };
    Pipeline::new(model, mounting, params, PipelineParams::default()).unwrap()
}

/// Ceiling-plane points (units of the ceiling height) of the lights of frame `i`.
fn ceiling_points(p: &mut Pipeline, i: usize, out: &mut Vec<LedBearing>) -> Vec<Vector2<f64>> {
    let path = shared_data_dir().join(format!("cycloid-ceiling/frame{i:03}.png"));
    let img = image::open(&path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_luma8();
    p.process_gray(img.as_raw(), out).unwrap();
    out.iter()
        .filter(|b| b.bearing.z > 0.4)
        .map(|b| Vector2::new(b.bearing.x / b.bearing.z, b.bearing.y / b.bearing.z))
        .collect()
}

fn nearest(p: &Vector2<f64>, set: &[Vector2<f64>]) -> Vector2<f64> {
    *set.iter()
        .min_by(|a, b| (*a - p).norm().total_cmp(&(*b - p).norm()))
        .unwrap()
}

/// Lights of `prev` that, moved by `shift`, have a light of `cur` within `TOLERANCE`.
fn matches(prev: &[Vector2<f64>], cur: &[Vector2<f64>], shift: &Vector2<f64>) -> usize {
    prev.iter()
        .filter(|q| (nearest(&(*q + shift), cur) - (*q + shift)).norm() < TOLERANCE)
        .count()
}

/// Match radius on the ceiling plane, units of the ceiling height (0.08 × 8.25 ft ≈ 20 cm; the
/// panels are 10 × 12 ft apart).
const TOLERANCE: f64 = 0.08;

#[test]
fn ceiling_lights_are_stable_from_frame_to_frame() {
    let mut p = pipeline();
    let mut buf = Vec::new();
    let mut prev = ceiling_points(&mut p, 0, &mut buf);
    let (mut matched_total, mut possible_total) = (0, 0);
    for i in 1..FRAMES {
        let cur = ceiling_points(&mut p, i, &mut buf);
        assert!(
            (8..=13).contains(&cur.len()),
            "frame {i}: {} lights",
            cur.len()
        );
        assert!(
            cur.len().abs_diff(prev.len()) <= 2,
            "frame {i}: {} -> {}",
            prev.len(),
            cur.len()
        );
        // Frame-to-frame motion: the nearest-neighbour displacement that explains most lights.
        let best = prev
            .iter()
            .map(|q| nearest(q, &cur) - q)
            .map(|shift| matches(&prev, &cur, &shift))
            .max()
            .unwrap();
        let possible = prev.len().min(cur.len());
        assert!(
            best + 2 >= possible,
            "frame {i}: only {best} of {possible} lights matched"
        );
        matched_total += best;
        possible_total += possible;
        prev = cur;
    }
    let share = matched_total as f64 / possible_total as f64;
    assert!(
        share > 0.97,
        "only {:.1} % of lights matched frame to frame",
        100.0 * share
    );
}
