//! The fleet benchmark's code path on a tiny fleet (figures are not checked
//! against targets here; `docs/benchmarks.md` has those).

use asterism::bench::fleet::{External, FleetOptions, FleetServer, run};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_fleet_benchmark_measures_a_small_fleet_and_writes_json() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("fleet.json");
    let exe = std::path::PathBuf::from(env!("CARGO_BIN_EXE_asterism"));
    let opts = FleetOptions {
        server: FleetServer::Child(exe),
        readers: 2,
        robots: 3,
        rate_hz: 20.0,
        seconds: 0.5,
        json: Some(json.clone()),
        subscribers: 2,
        server_cpus: None,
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
    assert_eq!(report.server, "child process");
    let cpu = report
        .server_cpu_us_per_obs
        .expect("the child's CPU time is read");
    assert!((0.0..1e6).contains(&cpu), "{cpu}");
    assert!(report.applied_share > 0.5, "{}", report.applied_share);
    assert!(
        report.fixed_share > 0.5,
        "robots localize: {}",
        report.fixed_share
    );
    assert!(report.reads.reads > 0, "{:?}", report.reads);
    assert_eq!(report.reads.failed, 0);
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

/// `--external`: the bench streams to a server it did not start (here one in this process, whose
/// CPU time is then this process's) and reports its CPU time from the given process id.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_fleet_benchmark_streams_to_an_external_server() {
    let app = crate::harness::spawn_app().await;
    let opts = FleetOptions {
        server: FleetServer::External(External {
            http: app.http,
            grpc: app.grpc,
            api_key: crate::harness::ADMIN_KEY.into(),
            pid: Some(std::process::id()),
        }),
        robots: 2,
        rate_hz: 20.0,
        seconds: 0.5,
        json: None,
        subscribers: 0,
        readers: 1,
        server_cpus: None,
    };
    let first = run(&opts).await.expect("benchmark runs");
    assert_eq!((first.observations, first.failed), (20, 0));
    assert!(first.server.starts_with("external 127.0.0.1:"));
    assert!(first.server_cpu_s.is_some_and(|c| c >= 0.0));
    // A second run on the same server uses ids of its own.
    let second = run(&FleetOptions {
        server: FleetServer::External(External {
            http: app.http,
            grpc: app.grpc,
            api_key: crate::harness::ADMIN_KEY.into(),
            pid: None,
        }),
        ..opts
    })
    .await
    .expect("a second run on the same server");
    assert_eq!(second.observations, 20);
    assert_eq!(second.server_cpu_s, None);
    app.stop().await;
}

/// `bench writes` on a handful of writers: every edit answered, latencies ordered, JSON written.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_writes_benchmark_times_concurrent_map_edits() {
    use asterism::bench::writes::{WritesOptions, run};
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("writes.json");
    let opts = WritesOptions {
        exe: std::path::PathBuf::from(env!("CARGO_BIN_EXE_asterism")),
        writers: 4,
        seconds: 1.0,
        rate: 0.0,
        json: Some(json.clone()),
    };
    let report = run(&opts).await.expect("benchmark runs");
    let (e, c) = (&report.landmark_edits, &report.map_create_delete);
    assert!(e.ok >= 8 && c.ok >= 2, "{e:?} {c:?}");
    assert_eq!((e.failed, c.failed), (0, 0));
    let l = &e.latency_ms;
    assert!(l.p50 > 0.0 && l.p50 <= l.p99 && l.p99 <= l.max, "{l:?}");
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(written["writers"], 4);
    // At a fixed rate each writer starts at most `rate × seconds` rounds.
    let paced = WritesOptions {
        rate: 20.0,
        json: None,
        ..opts.clone()
    };
    let report = run(&paced).await.expect("paced benchmark runs");
    let n = report.landmark_edits.ok;
    assert!((40..=80).contains(&n), "{n} edits at 4 × 20 per second");
    let bad = WritesOptions { writers: 0, ..opts };
    assert!(
        run(&bad)
            .await
            .unwrap_err()
            .to_string()
            .contains("--writers")
    );
}

/// `bench soak` for a few seconds: robots reconnect, the server is killed with SIGKILL and
/// restarted half-way, and every acknowledged observation is in the stored history once.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_soak_benchmark_loses_and_duplicates_nothing_through_a_crash() {
    use asterism::bench::soak::{SoakOptions, run};
    let opts = SoakOptions {
        exe: std::path::PathBuf::from(env!("CARGO_BIN_EXE_asterism")),
        robots: 3,
        minutes: 0.15,
        rate_hz: 10.0,
        sample_s: 1.0,
        seed: 7,
        json: None,
    };
    let r = run(&opts).await.expect("soak runs");
    assert!(r.acknowledged > 100, "{r:?}");
    assert_eq!((r.lost, r.duplicated), (0, 0), "{r:?}");
    assert!(
        r.connections >= 6,
        "each robot reconnects after the restart: {r:?}"
    );
    assert!(
        r.samples.iter().any(|s| s.run == 2),
        "the second server was sampled"
    );
    assert!(r.max_fds > 0);
    let bad = SoakOptions { robots: 0, ..opts };
    assert!(
        run(&bad)
            .await
            .unwrap_err()
            .to_string()
            .contains("--robots")
    );
}
