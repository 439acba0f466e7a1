//! The frame-to-bearings pipeline: rendered LEDs through a distorted lens and a tilted mounting give
//! their true bearings; on the real ceiling-light frames of `shared/data/cycloid-ceiling`
//! (monochrome mode, equidistant calibration from its README) the set of blobs is stable from
//! frame to frame.

use nalgebra::{Vector2, Vector3};

use super::{LedBearing, Pipeline, PipelineParams};
use crate::vision::VisionError;
use crate::vision::camera::{CameraModel, Projection};
use crate::vision::leds::DetectorParams;
use crate::vision::test_support::{Canvas, Spot, shared_data_dir};
use asterism_model::CameraMount;

const W: usize = 640;
const H: usize = 480;

#[test]
fn rendered_leds_give_their_true_bearings() {
    let model = CameraModel::from_equidistant(
        W as u32,
        H as u32,
        190.0,
        190.0,
        319.5,
        239.5,
        [0.015, 0.0, 0.0, 0.0],
    )
    .unwrap();
    let mounting = CameraMount {
        offset_m: Vector3::new(0.1, 0.0, 0.4),
        roll_rad: -0.1,
        pitch_rad: 0.05,
        yaw_rad: 0.3,
    };
    let to_cam = mounting.camera_to_base().inverse();
    let truths: Vec<Vector3<f64>> = [
        (0.0, 0.0),
        (0.5, 0.2),
        (-0.4, 0.6),
        (0.9, -0.5),
        (-1.1, -0.3),
    ]
    .iter()
    .map(|&(x, y)| Vector3::new(x, y, 1.0).normalize())
    .collect();
    let mut canvas = Canvas::new(W, H, 5.0);
    for t in &truths {
        let px = model.project(&(to_cam * t)).unwrap();
        canvas.spot(&Spot {
            centre: px,
            sigma_px: 1.5,
            peak: 220.0,
            colour: [1.0, 1.0, 1.0],
        });
    }
    let rgb = canvas.to_u8(None);
    let params = DetectorParams {
        floor: 40,
        ..DetectorParams::default()
    };
    let mut p = Pipeline::new(model, mounting, params, PipelineParams::default()).unwrap();
    let mut out: Vec<LedBearing> = Vec::new();
    p.process(&rgb, &mut out).unwrap();
    assert_eq!(out.len(), truths.len());
    for t in &truths {
        let b = out
            .iter()
            .min_by(|a, b| a.bearing.angle(t).total_cmp(&b.bearing.angle(t)))
            .unwrap();
        assert!((b.bearing.norm() - 1.0).abs() < 1e-12);
        // Within 0.1 px of the truth: ~0.1/190 rad; σ (0.3 px) is three times that.
        assert!(
            b.bearing.angle(t) < 0.1 / 190.0 * 1.2,
            "{:?} vs {t}",
            b.bearing
        );
        assert!(
            b.sigma_rad > 0.2 / 190.0 && b.sigma_rad < 0.5 / 190.0,
            "{}",
            b.sigma_rad
        );
        assert_eq!(b.colour, None);
    }
    let err = p.process(&rgb[..10], &mut out).unwrap_err();
    assert!(matches!(err, VisionError::FrameSize { .. }));
    assert!(out.is_empty());
}

// The real frames.

/// Frames of the real sequence.
const FRAMES: usize = 100;
/// Blobs smaller than this are slivers of panels at the fisheye's rim.
const MIN_AREA_PX: u32 = 150;

fn pipeline() -> Pipeline {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/src/vision/camera/testdata/ros_misspelt_equidistant.yaml"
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
