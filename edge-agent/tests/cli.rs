//! The `asterism-edge` binary as a user runs it: `sim --print-map` prints the scenario's map and
//! needs no server, and a failure is one `error: …` line with its causes and exit status 1 (2 for
//! a bad command line) — never a backtrace or a `Debug` dump, even with `RUST_BACKTRACE` set.

use std::process::{Command, Output};

use asterism_model::map::MapDocument;

/// Runs the binary with `args`, without the environment's keys and with backtraces enabled.
fn edge(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_asterism-edge"))
        .args(args)
        .env_remove("ASTERISM_ROBOT_TOKEN")
        .env_remove("ASTERISM_API_KEY")
        .env("RUST_BACKTRACE", "1")
        .output()
        .expect("asterism-edge runs")
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A failure's stderr: one line, `error: ` first, no backtrace or Debug form.
fn assert_one_error_line(out: &Output, starts: &str) {
    let err = stderr(out);
    assert!(err.starts_with(starts), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    for debug in ["Caused by", "backtrace", "Error {", "Os {"] {
        assert!(!err.contains(debug), "{debug:?} in {err}");
    }
}

#[test]
fn print_map_prints_the_scenarios_map_document() {
    let out = edge(&["sim", "--scenario", "abcba", "--print-map"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let printed: MapDocument = serde_json::from_slice(&out.stdout).expect("a map document");
    let scenario = asterism_edge::cli::load_scenario("abcba").unwrap();
    assert_eq!(printed, scenario.map_document);
}

#[test]
fn failures_print_one_error_line_and_exit_with_status_1() {
    let out = edge(&["sim", "--scenario", "/nonexistent/lab.toml", "--print-map"]);
    assert_eq!(out.status.code(), Some(1));
    assert_one_error_line(&out, "error: scenario /nonexistent/lab.toml: ");

    let out = edge(&["sim", "--scenario", "abcba", "--robot-id", "sim-1"]);
    assert_eq!(out.status.code(), Some(1));
    assert_one_error_line(&out, "error: sim needs the robot's --token");
}

#[test]
fn a_bad_log_filter_is_a_usage_error() {
    let out = edge(&[
        "--log-level",
        "edge=nonsense",
        "sim",
        "--scenario",
        "abcba",
        "--print-map",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert_one_error_line(&out, "error: --log-level `edge=nonsense`: ");
}
