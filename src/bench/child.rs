//! A benchmark's server in a process of its own: this executable run again as
//! `asterism bench child-server`, so the load generator's work is not counted as the server's and
//! the server's CPU time can be read from its own process accounting.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::Duration;

use anyhow::Context;
use asterism_server::Application;
use asterism_server::config::Config;
use serde::{Deserialize, Serialize};
use tokio::io::{AsyncBufReadExt, AsyncReadExt, BufReader};
use tokio::process::{Child, Command};

/// What the child prints on its first line of standard output once it listens.
#[derive(Debug, Serialize, Deserialize)]
struct Ready {
    http: SocketAddr,
    grpc: SocketAddr,
    admin_key: String,
}

/// Longest the child may take to start listening, or to stop after its standard input closes.
const DEADLINE: Duration = Duration::from_secs(60);

/// A server running in a child process on a temporary database.
pub struct ChildServer {
    /// REST address.
    pub http: SocketAddr,
    /// gRPC address.
    pub grpc: SocketAddr,
    /// The admin API key of the fresh database.
    pub admin_key: String,
    child: Child,
    _dir: tempfile::TempDir,
}

impl ChildServer {
    /// Starts `EXE bench child-server` (`exe` is the `asterism` executable) on a fresh
    /// database and waits until it listens.
    pub async fn spawn(exe: &Path) -> anyhow::Result<Self> {
        let dir = tempfile::tempdir()?;
        let mut child = Command::new(exe)
            .args(["bench", "child-server", "--db"])
            .arg(dir.path().join("bench.db"))
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .kill_on_drop(true)
            .spawn()
            .with_context(|| format!("starting the benchmark server `{}`", exe.display()))?;
        let stdout = child.stdout.take().context("child stdout")?;
        let mut line = String::new();
        tokio::time::timeout(DEADLINE, BufReader::new(stdout).read_line(&mut line))
            .await
            .context("the benchmark server did not start within 60 s")??;
        let ready: Ready = serde_json::from_str(line.trim())
            .with_context(|| format!("the benchmark server's first line `{}`", line.trim()))?;
        Ok(Self {
            http: ready.http,
            grpc: ready.grpc,
            admin_key: ready.admin_key,
            child,
            _dir: dir,
        })
    }

    /// The child's process id.
    pub fn pid(&self) -> u32 {
        self.child.id().unwrap_or(0)
    }

    /// Closes the child's standard input (it stops gracefully) and waits for it.
    pub async fn stop(mut self) -> anyhow::Result<()> {
        drop(self.child.stdin.take());
        match tokio::time::timeout(DEADLINE, self.child.wait()).await {
            Ok(status) => {
                let status = status?;
                anyhow::ensure!(
                    status.success(),
                    "the benchmark server exited with {status}"
                );
                Ok(())
            }
            Err(_) => {
                self.child.kill().await?;
                anyhow::bail!("the benchmark server did not stop within 60 s; killed")
            }
        }
    }
}

/// The child's side: a server on `db` (ephemeral ports of 127.0.0.1), its addresses and admin key
/// printed as one JSON line, running until standard input closes.
pub async fn child_main(db: &Path) -> anyhow::Result<()> {
    let any = "127.0.0.1:0".parse()?;
    let config = Config {
        http_addr: any,
        grpc_addr: any,
        db: PathBuf::from(db),
        ..Config::default()
    };
    let app = Application::build(config).await?;
    let ready = Ready {
        http: app.http_addr(),
        grpc: app.grpc_addr(),
        admin_key: app
            .created_admin_key
            .clone()
            .context("admin key")?
            .expose()
            .to_owned(),
    };
    println!("{}", serde_json::to_string(&ready)?);
    app.run_until(async {
        // The parent closes standard input (or dies): stop.
        let mut sink = Vec::new();
        let _ = tokio::io::stdin().read_to_end(&mut sink).await;
    })
    .await
}

/// Clock ticks per second of `/proc/PID/stat`'s CPU times (`USER_HZ`, 100 on every Linux
/// architecture Asterism runs on).
const USER_HZ: f64 = 100.0;

/// CPU time (user + system, every thread, seconds) process `pid` has used so far, from
/// `/proc/PID/stat`; a 10 ms resolution.
pub fn cpu_seconds(pid: u32) -> anyhow::Result<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .with_context(|| format!("reading /proc/{pid}/stat"))?;
    parse_cpu_seconds(&stat).with_context(|| format!("parsing /proc/{pid}/stat"))
}

/// utime + stime (fields 14 and 15) of a `/proc/PID/stat` line, seconds. The command name
/// (field 2) may hold spaces and parentheses, so fields are counted after its last `)`.
fn parse_cpu_seconds(stat: &str) -> anyhow::Result<f64> {
    let rest = stat.rsplit_once(')').context("no `)` after the command")?.1;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    // `rest` starts at field 3 (state), so field n is fields[n - 3].
    let tick = |n: usize| -> anyhow::Result<f64> {
        Ok(fields
            .get(n - 3)
            .context("too few fields")?
            .parse::<u64>()? as f64)
    };
    Ok((tick(14)? + tick(15)?) / USER_HZ)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_time_is_utime_plus_stime_after_the_command_name() {
        let stat =
            "4242 (my (odd) name) S 1 4242 4242 0 -1 4194560 100 0 0 0 250 50 0 0 20 0 8 0 1 2 3";
        assert_eq!(parse_cpu_seconds(stat).unwrap(), 3.0);
        assert!(parse_cpu_seconds("4242 (x) S 1").is_err());
    }

    #[test]
    fn this_process_has_used_some_cpu() {
        let mut x = 0u64;
        for i in 0..20_000_000u64 {
            x = x.wrapping_mul(31).wrapping_add(i);
        }
        assert_ne!(x, 1);
        let s = cpu_seconds(std::process::id()).unwrap();
        assert!(s > 0.0 && s < 1e6, "{s}");
    }
}
