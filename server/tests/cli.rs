//! The `asterism-server` binary as a user starts it: beside the edge's environment variables,
//! and with a configuration it refuses.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn server() -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_asterism-server"));
    cmd.env_remove("RUST_LOG")
        .args(["--http-addr", "127.0.0.1:0", "--grpc-addr", "127.0.0.1:0"]);
    cmd
}

#[test]
fn starts_beside_the_edge_s_environment_variables() {
    let dir = tempfile::tempdir().unwrap();
    let mut child = server()
        .env("ASTERISM_API_KEY", "x")
        .env("ASTERISM_ROBOT_TOKEN", "y")
        .arg("--db")
        .arg(dir.path().join("fleet.db"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The first start prints the admin key once the database is open and migrated.
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut started = false;
    while Instant::now() < deadline && !started {
        if let Ok(line) = rx.recv_timeout(Duration::from_millis(200)) {
            started = line.contains("created the admin API key");
        }
        if let Some(status) = child.try_wait().unwrap() {
            let mut err = String::new();
            std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
            panic!("the server exited ({status}): {err}");
        }
    }
    child.kill().unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(started, "no start within 60 s");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("ASTERISM_API_KEY") && stderr.contains("ignored"),
        "the ignored variables are named in a warning: {stderr}"
    );
}

#[test]
fn a_refused_configuration_prints_one_message_without_a_backtrace() {
    let dir = tempfile::tempdir().unwrap();
    let out = server()
        .env("RUST_BACKTRACE", "1")
        .env("ASTERISM_LOG_FORMAT", "xml")
        .arg("--db")
        .arg(dir.path().join("fleet.db"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("asterism-server: error: "), "{stderr}");
    assert!(stderr.contains("log_format"), "names the setting: {stderr}");
    assert!(!stderr.contains("backtrace"), "{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
}
