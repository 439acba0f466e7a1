//! Scratch PostgreSQL databases for tests: on the server `ASTERISM_TEST_POSTGRES` names (a URL
//! whose user may create databases, as `.ci/run`'s cluster), or else on a cluster of this
//! process's own, started once through `tools/postgres.sh` on a free port and stopped by its
//! watcher when the process exits. Each [`fresh_database`] is a new, empty database.

use std::process::Command;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};

use sqlx::{Connection, Executor};

/// The environment variable naming the tests' PostgreSQL server.
pub const ENV: &str = "ASTERISM_TEST_POSTGRES";

/// The PostgreSQL server URL the tests create their databases on (maintenance database
/// included, e.g. `postgres://postgres@127.0.0.1:5432/postgres`).
pub fn server_url() -> &'static str {
    static URL: OnceLock<String> = OnceLock::new();
    URL.get_or_init(|| match std::env::var(ENV) {
        Ok(url) if !url.is_empty() => url,
        _ => start_own_cluster(),
    })
}

/// Starts this process's cluster (see the module doc) and returns its URL.
fn start_own_cluster() -> String {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../tools/postgres.sh");
    let dir = std::env::temp_dir().join(format!(
        "asterism-pg-{}-{}",
        std::process::id(),
        super::now_ns()
    ));
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port();
    let out = Command::new(script)
        .arg("start")
        .arg(&dir)
        .arg(port.to_string())
        .arg(std::process::id().to_string())
        .output()
        .unwrap_or_else(|e| panic!("{script}: {e} (install postgresql: tools/test-env.sh)"));
    assert!(
        out.status.success(),
        "{script} start failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .expect("a URL")
        .trim()
        .to_owned()
}

/// Creates a new, empty database on [`server_url`]'s server and returns its URL.
pub async fn fresh_database() -> String {
    static NEXT: AtomicU64 = AtomicU64::new(0);
    sqlx::any::install_default_drivers();
    let server = server_url();
    let name = format!(
        "t_{}_{}_{}",
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed),
        super::now_ns() % 1_000_000_007
    );
    let mut conn = sqlx::AnyConnection::connect(server)
        .await
        .unwrap_or_else(|e| panic!("connecting to the test PostgreSQL {server}: {e}"));
    conn.execute(sqlx::AssertSqlSafe(format!("CREATE DATABASE {name}")))
        .await
        .expect("creating a scratch database");
    conn.close().await.ok();
    let base = server.rsplit_once('/').map_or(server, |(b, _)| b);
    format!("{base}/{name}")
}
