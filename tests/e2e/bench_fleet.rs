//! The fleet benchmark's code path on a tiny fleet (figures are not checked
//! against targets here; `docs/benchmarks.md` has those).

use asterism::bench::fleet::{FleetOptions, run};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_fleet_benchmark_measures_a_small_fleet_and_writes_json() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("fleet.json");
    let opts = FleetOptions {
        robots: 3,
        rate_hz: 20.0,
        seconds: 0.5,
        json: Some(json.clone()),
        subscribers: 2,
    };
    let report = run(&opts).await.expect("benchmark runs");
    assert_eq!(
        report.observations, 30,
        "3 robots × 10 observations all answered"
    );
    assert_eq!(report.failed, 0);
    let f = &report.fanout;
    assert_eq!((f.subscribers, f.dropped), (2, 0));
    assert_eq!(
        f.min_pose_events, 30,
        "each subscriber saw every pose: {f:?}"
    );
    let l = &report.latency_ms;
    assert!(
        l.p50 > 0.0 && l.p50 <= l.p90 && l.p90 <= l.p99 && l.p99 <= l.max,
        "{l:?}"
    );
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(written["robots"], 3);
    assert_eq!(written["observations"], 30);
    assert!(written["machine"].as_str().unwrap().contains("cores"));
    let bad = FleetOptions { robots: 0, ..opts };
    assert!(
        run(&bad)
            .await
            .unwrap_err()
            .to_string()
            .contains("--robots")
    );
}
