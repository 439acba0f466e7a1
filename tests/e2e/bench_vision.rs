//! `asterism bench vision` end to end on a tiny run: frames rendered at both sizes, every kernel
//! timed, the OpenCV peer run on the same frames (CI installs opencv-python-headless), the JSON
//! written. The figures themselves are in `docs/benchmarks.md`; nothing here checks a time.

use asterism::bench::vision::{VisionOptions, run};

#[test]
fn bench_vision_times_every_kernel_beside_opencv() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("vision.json");
    let opts = VisionOptions {
        frames: 2,
        repeat: 1,
        points: 50,
        json: Some(json.clone()),
        ..VisionOptions::default()
    };
    let report = run(&opts).expect("bench runs");
    assert!(report.peer.starts_with("OpenCV"), "peer: {}", report.peer);
    assert_eq!(report.rows.len(), 18, "9 operations × 2 sizes");
    for r in &report.rows {
        assert!(r.asterism_ms > 0.0, "{r:?}");
        assert!(r.opencv_ms.is_some_and(|v| v > 0.0), "{r:?}");
    }
    let (ours, theirs) = &report.led_blobs;
    assert!(
        ours.iter().all(|&n| n > 0),
        "the frames show LEDs: {ours:?}"
    );
    assert_eq!(ours.len(), theirs.len());
    assert!(
        report
            .targets
            .iter()
            .any(|t| t.what.starts_with("LED detection"))
    );
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(written["rows"][0]["op"], "led_detection");
}

#[test]
fn bad_options_name_the_flag() {
    let opts = VisionOptions {
        frames: 1,
        ..VisionOptions::default()
    };
    assert!(run(&opts).unwrap_err().to_string().contains("--frames"));
}
