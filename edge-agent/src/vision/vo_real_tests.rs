//! Visual odometry on the real ceiling frames of `shared/data/cycloid-ceiling` (equidistant lens,
//! camera tilted 22°, light panels on a grid): the frame-to-frame heading changes agree with the
//! reference tracker's `golden.txt`.

use super::calib::CameraModel;
use super::gray::GrayView;
use super::test_support::shared_data_dir;
use super::vo::{VisualOdometry, VoParams};
use asterism_model::CameraMount;

const FRAMES: usize = 100;

/// `golden.txt`: one `x y theta` line per frame (x, y in ceiling heights, θ in radians).
fn golden() -> Vec<[f64; 3]> {
    let path = shared_data_dir().join("cycloid-ceiling/golden.txt");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines()
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|t| t.parse().unwrap()).collect();
            [v[0], v[1], v[2]]
        })
        .collect()
}

/// Heading change (rad) and distance (ceiling heights) of the visual odometry from frame to frame
/// (`None` where degraded).
fn vo_steps() -> Vec<Option<(f64, f64)>> {
    let model = CameraModel::from_yaml_file(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/src/vision/testdata/ros_misspelt_equidistant.yaml"
    ))
    .unwrap();
    // README: the optical axis is tilted 22° about the camera's y axis (roll −22°, see mount.rs).
    let mounting = CameraMount {
        roll_rad: -22f64.to_radians(),
        ..CameraMount::default()
    };
    let params = VoParams {
        // Distances in ceiling heights, as golden.txt gives them.
        ceiling_height_m: 1.0,
        // The lights are the only texture: nothing is masked.
        saturation_dn: 0,
        inlier_threshold_m: 0.01,
        ..VoParams::default()
    };
    let mut vo = VisualOdometry::new(model, mounting, params).unwrap();
    let mut out = Vec::new();
    let mut last = asterism_model::Pose2::default();
    for i in 0..FRAMES {
        let path = shared_data_dir().join(format!("cycloid-ceiling/frame{i:03}.png"));
        let img = image::open(&path)
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
            .to_luma8();
        let view = GrayView {
            data: img.as_raw(),
            width: img.width() as usize,
            height: img.height() as usize,
        };
        let stats = vo.step(&view, i as f64 / 30.0).unwrap();
        let pose = vo.pose().pose;
        if i > 0 {
            let step = (
                pose.theta - last.theta,
                (pose.x - last.x).hypot(pose.y - last.y),
            );
            out.push((!stats.degraded).then_some(step));
        }
        last = pose;
    }
    out
}

#[test]
fn frame_to_frame_rotation_agrees_with_golden() {
    let g = golden();
    assert_eq!(g.len(), FRAMES);
    let steps = vo_steps();
    let mut diffs = Vec::new();
    let (mut turn_vo, mut turn_golden, mut dist_vo, mut dist_golden) = (0.0, 0.0, 0.0, 0.0);
    for (k, s) in steps.iter().enumerate() {
        // golden.txt's θ turns the other way (the source tracker works in image coordinates, y
        // down): its change is the negative of the robot's counter-clockwise turn.
        let reference = -(g[k + 1][2] - g[k][2]);
        if let Some((turn, dist)) = s {
            diffs.push((turn - reference).abs());
            turn_vo += turn;
            turn_golden += reference;
            dist_vo += dist;
            dist_golden += f64::hypot(g[k + 1][0] - g[k][0], g[k + 1][1] - g[k][1]);
        }
    }
    diffs.sort_by(f64::total_cmp);
    let median = diffs[diffs.len() / 2];
    let p90 = diffs[diffs.len() * 9 / 10];
    eprintln!(
        "{} of {} steps; turn {turn_vo:.4} vs {turn_golden:.4} rad; path {dist_vo:.3} vs {dist_golden:.3}; \
         median |Δθ − Δθ_golden| {median:.5} rad, p90 {p90:.5}",
        diffs.len(),
        steps.len()
    );
    // Measured: every step, median 0.0005 rad, p90 0.0016 rad, total within 0.002 rad.
    assert_eq!(diffs.len(), FRAMES - 1, "every step measured");
    assert!(median < 0.002 && p90 < 0.005, "median {median}, p90 {p90}");
    assert!(
        (turn_vo - turn_golden).abs() < 0.01,
        "{turn_vo} vs {turn_golden}"
    );
    // The path lengths (ceiling heights, through the README's lens and tilt) agree within 10 %
    // (measured 3.02 vs 3.20: the reference's own frame-to-frame jitter lengthens its path).
    assert!(
        (dist_vo / dist_golden - 1.0).abs() < 0.1,
        "{dist_vo} vs {dist_golden}"
    );
}
