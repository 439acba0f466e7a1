//! The accuracy benchmark's code path on a small, fast run: the renderer,
//! the edge pipeline and the server's identification and EKF over real
//! gRPC. The figures are checked against loose bounds only; the targets and
//! the full suites are in `docs/benchmarks.md`.

use asterism::bench::accuracy::{AccuracyOptions, run};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_small_static_grid_localizes_within_loose_bounds_and_writes_json_and_plots() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("accuracy.json");
    let opts = AccuracyOptions {
        suite: "static-grid".into(),
        grid: 2,
        frames: Some(8),
        json: Some(json.clone()),
        plots: Some(dir.path().join("plots")),
        progress: false,
        ..AccuracyOptions::default()
    };
    let report = run(&opts).await.expect("benchmark runs");
    assert_eq!(
        report.runs.len(),
        4,
        "lamps on and off, without and with the IMU"
    );
    for r in &report.runs {
        assert_eq!((r.robots, r.frames), (4, 32), "{}", r.name);
        assert!(r.fixes >= 28, "{}: {} fixes of 32", r.name, r.fixes);
        assert_eq!(r.misidentified, 0, "{}", r.name);
        let fix = r.fix.position_m.as_ref().expect("fix errors");
        assert!(fix.mean < 0.03 && fix.max < 0.08, "{}: {fix:?}", r.name);
        let ekf = r.ekf.position_m.as_ref().expect("EKF errors");
        assert!(ekf.mean < 0.03, "{}: {ekf:?}", r.name);
        let theta = r.fix.orientation_deg.as_ref().expect("fix θ errors");
        assert!(theta.mean < 1.0, "{}: {theta:?}", r.name);
    }
    assert!(
        report
            .targets
            .iter()
            .any(|t| t.what == "misidentified landmarks" && t.passed)
    );
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(written["runs"][0]["suite"], "static-grid");
    assert!(
        written["runs"][0]["fix"]["position_m"]["rms"]
            .as_f64()
            .unwrap()
            > 0.0
    );
    assert!(written["machine"].as_str().unwrap().contains("cores"));
    // The covariances' honesty: NEES of fixes and EKF with their bands, and the relocalizations
    // of these robots, which nobody moves.
    let nees = &written["runs"][0]["fix_nees"];
    assert!(nees["n"].as_u64().unwrap() >= 28, "{nees}");
    let band = nees["band"].as_array().unwrap();
    assert!(
        band[0].as_f64().unwrap() < 3.0 && band[1].as_f64().unwrap() > 3.0,
        "{nees}"
    );
    assert!(written["runs"][0]["ekf_nees"]["mean"].as_f64().unwrap() > 0.0);
    assert!(written["runs"][0]["relocalizations"].is_u64());
    for what in [
        "fix NEES inside its 95 % band",
        "relocalizations of robots nobody moved",
    ] {
        assert!(report.targets.iter().any(|t| t.what == what), "{what}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_moving_robot_is_tracked_and_its_trajectory_plotted() {
    let dir = tempfile::tempdir().unwrap();
    let plots = dir.path().join("plots");
    let opts = AccuracyOptions {
        suite: "abcba".into(),
        frames: Some(90),
        plots: Some(plots.clone()),
        progress: false,
        ..AccuracyOptions::default()
    };
    let report = run(&opts).await.expect("benchmark runs");
    let r = &report.runs[0];
    assert_eq!(r.frames, 90);
    assert_eq!(r.misidentified, 0);
    let ekf = r.ekf.position_m.as_ref().expect("the EKF initializes");
    assert!(ekf.rms < 0.10, "{ekf:?}");
    let svg = std::fs::read_to_string(plots.join("abcba-a-b-c-b-a.svg")).unwrap();
    assert!(svg.contains("<svg") && svg.contains("EKF") && svg.contains("odometry"));
}

/// The optical-flow paper's two routes, cut to 300 frames each: visual odometry alone drifts
/// less than 2 % of the distance, every variant with landmarks stays within 15 cm, and nothing is
/// refused.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn visual_odometry_routes_drift_little_and_landmarks_bound_the_error() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("vo.json");
    let opts = AccuracyOptions {
        suite: "vo-corridor".into(),
        frames: Some(300),
        json: Some(json.clone()),
        plots: Some(dir.path().to_path_buf()),
        progress: false,
        ..AccuracyOptions::default()
    };
    let report = run(&opts).await.expect("benchmark runs");
    assert!(report.runs.is_empty());
    assert_eq!(report.vo.len(), 2);
    for r in &report.vo {
        assert_eq!((r.frames, r.variants.len()), (300, 6), "{}", r.name);
        assert!(r.distance_m > 3.0, "{}: {} m", r.name, r.distance_m);
        assert!(
            r.degraded_steps < 5,
            "{}: {} degraded",
            r.name,
            r.degraded_steps
        );
        for v in &r.variants {
            assert_eq!(v.refused, 0, "{} {:?}", r.name, v.odometry);
            if v.landmarks {
                assert!(v.max_error_m < 0.15, "{} {:?}: {v:?}", r.name, v.odometry);
            }
        }
        let visual = r
            .variants
            .iter()
            .find(|v| !v.landmarks && v.odometry == asterism_edge::agent::OdometryMode::Visual)
            .unwrap();
        assert!(visual.drift_pct < 2.0, "{}: {visual:?}", r.name);
        for kind in ["alone", "filter"] {
            let svg = std::fs::read_to_string(
                dir.path()
                    .join(format!("vo-corridor-{}-{kind}.svg", r.name)),
            )
            .unwrap();
            assert!(svg.contains("visual") && svg.contains("truth"), "{kind}");
        }
    }
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(written["vo"][1]["variants"][2]["odometry"], "visual");
    assert!(
        report
            .targets
            .iter()
            .any(|t| t.suite == "vo-corridor" && t.passed)
    );
}

#[tokio::test]
async fn bad_options_name_the_flag() {
    let opts = AccuracyOptions {
        grid: 0,
        ..AccuracyOptions::default()
    };
    assert!(run(&opts).await.unwrap_err().to_string().contains("--grid"));
    let opts = AccuracyOptions {
        suite: "fastest".into(),
        ..AccuracyOptions::default()
    };
    assert!(
        run(&opts)
            .await
            .unwrap_err()
            .to_string()
            .contains("unknown suite")
    );
}

/// The place-recognition suite on short panoramas (8 frames each): the rendered rooms are told
/// apart through the edge's words and the server's models on both feature paths, every camera
/// condition is scored, and the figures and targets land in the report.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn places_suite_recognizes_rendered_rooms() {
    use asterism_edge::vision::words::FeatureKind;
    let opts = AccuracyOptions {
        suite: "places".into(),
        frames: Some(8),
        progress: false,
        ..AccuracyOptions::default()
    };
    let report = run(&opts).await.expect("benchmark runs");
    assert_eq!(report.places.len(), 4, "two designs on two feature paths");
    let paper: Vec<_> = report
        .places
        .iter()
        .filter(|r| r.design == "paper")
        .collect();
    let paths: Vec<FeatureKind> = paper.iter().map(|r| r.features).collect();
    assert_eq!(paths, [FeatureKind::Binary, FeatureKind::Windows]);
    for r in &paper {
        assert_eq!(r.places, 3);
        for s in &r.scorings {
            assert_eq!(s.panoramas, 10, "{}", s.scoring);
            assert!(
                s.panoramas_correct >= 8,
                "{:?} {}: {s:?}",
                r.features,
                s.scoring
            );
            assert!(
                s.frame_accuracy_pct > 60.0,
                "{:?} {}: {s:?}",
                r.features,
                s.scoring
            );
            assert_eq!(s.controls.len(), 2);
            assert_eq!(s.conditions.len(), 7, "nominal and six camera conditions");
            assert!(
                s.conditions.iter().all(|c| c.frames > 0),
                "{:?}",
                s.conditions
            );
        }
    }
    // The binary path has a few hundred features a frame, the windows a few dozen.
    assert!(paper[0].features_per_frame > 2.0 * paper[1].features_per_frame);
    assert_eq!(
        report.place_queries.len(),
        6,
        "two vocabulary shapes, three model sizes"
    );
    assert!(report.targets.iter().any(|t| t.suite == "places"));
}

/// A failing command prints one message with its cause, never a backtrace.
#[test]
fn a_failed_bench_prints_one_message_without_a_backtrace() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_asterism"))
        .env("RUST_BACKTRACE", "1")
        .args(["bench", "accuracy", "--scenario", "no-such-scenario.toml"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("asterism: error: "), "{stderr}");
    assert!(
        stderr.contains("no-such-scenario"),
        "names the file: {stderr}"
    );
    assert!(!stderr.contains("backtrace"), "{stderr}");
}

/// `asterism bench survey-solver` on a small site: every solver gives the arrow solve's step, and
/// the report and plot are written.
#[test]
fn the_survey_solver_benchmark_agrees_with_its_peers_and_writes_json_and_a_plot() {
    use asterism::bench::survey_solver::{SolverOptions, run};
    let dir = tempfile::tempdir().unwrap();
    let opts = SolverOptions {
        sizes: vec![3],
        repeat: 1,
        max_dense_unknowns: 4000,
        json: Some(dir.path().join("solver.json")),
        plot: Some(dir.path().join("solver.svg")),
    };
    let report = run(&opts).expect("the benchmark runs");
    let row = &report.rows[0];
    assert_eq!((row.landmarks, row.leds), (9, 27), "{row:?}");
    assert!(row.dense_ms.is_some() && row.sparse_leds_first_ms.is_some());
    assert!(row.max_relative_difference < 1e-9, "{row:?}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("solver.json")).unwrap())
            .unwrap();
    assert_eq!(json["rows"][0]["unknowns"], row.unknowns);
    assert!(
        std::fs::read_to_string(dir.path().join("solver.svg"))
            .unwrap()
            .contains("<svg")
    );
    let bad = SolverOptions {
        sizes: vec![40],
        ..opts
    };
    assert!(run(&bad).unwrap_err().to_string().contains("--sizes"));
}
