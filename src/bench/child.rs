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
use asterism_server::secret::Secret;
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

/// How to start a child server; the defaults give a fresh temporary database on ephemeral ports.
#[derive(Debug, Clone, Default)]
pub struct ChildArgs {
    /// The SQLite file (a temporary one when `None`).
    pub db: Option<PathBuf>,
    /// The first admin key of a fresh database (generated when `None`); the child reports it.
    pub admin_key: Option<String>,
    /// REST address (an ephemeral port of 127.0.0.1 when `None`).
    pub http: Option<SocketAddr>,
    /// gRPC address (an ephemeral port of 127.0.0.1 when `None`).
    pub grpc: Option<SocketAddr>,
    /// Keep a history row of every observation (`history.min_interval_ms = 0`).
    pub every_observation: bool,
    /// The cores the child runs on, a `taskset -c` list (e.g. `0`); `None` leaves it free.
    pub cpus: Option<String>,
    /// `limits.max_connections_per_address` (the server's default when `None`): a load
    /// generator on this machine connects every robot from one address.
    pub max_connections_per_address: Option<usize>,
}

/// A server running in a child process.
pub struct ChildServer {
    /// REST address.
    pub http: SocketAddr,
    /// gRPC address.
    pub grpc: SocketAddr,
    /// An admin API key.
    pub admin_key: String,
    child: Child,
    _dir: Option<tempfile::TempDir>,
}

impl ChildServer {
    /// Starts `EXE bench child-server` (`exe` is the `asterism` executable) on a fresh
    /// temporary database and waits until it listens.
    pub async fn spawn(exe: &Path) -> anyhow::Result<Self> {
        Self::spawn_with(exe, &ChildArgs::default()).await
    }

    /// Starts `EXE bench child-server` as `args` say and waits until it listens.
    pub async fn spawn_with(exe: &Path, args: &ChildArgs) -> anyhow::Result<Self> {
        let (dir, db) = match &args.db {
            Some(db) => (None, db.clone()),
            None => {
                let dir = tempfile::tempdir()?;
                let db = dir.path().join("bench.db");
                (Some(dir), db)
            }
        };
        // `taskset` runs the executable in its own place (same process id), on those cores.
        let mut cmd = match &args.cpus {
            Some(cpus) => {
                let mut c = Command::new("taskset");
                c.arg("-c").arg(cpus).arg(exe);
                c
            }
            None => Command::new(exe),
        };
        cmd.args(["bench", "child-server", "--db"]).arg(db);
        if let Some(key) = &args.admin_key {
            cmd.arg("--admin-key").arg(key);
        }
        for (flag, addr) in [("--http-addr", args.http), ("--grpc-addr", args.grpc)] {
            if let Some(addr) = addr {
                cmd.arg(flag).arg(addr.to_string());
            }
        }
        if args.every_observation {
            cmd.arg("--every-observation");
        }
        if let Some(n) = args.max_connections_per_address {
            cmd.arg("--max-connections-per-address").arg(n.to_string());
        }
        let mut child = cmd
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

    /// Kills the child with SIGKILL (no graceful stop, nothing flushed) and reaps it.
    pub async fn kill(mut self) -> anyhow::Result<()> {
        self.child.kill().await?;
        Ok(())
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

/// The child's flags (`asterism bench child-server …`).
#[derive(Debug, Clone, clap::Args)]
pub struct ChildFlags {
    /// Its SQLite file.
    #[arg(long)]
    pub db: PathBuf,
    /// The first admin key of a fresh database.
    #[arg(long)]
    pub admin_key: Option<String>,
    /// REST address.
    #[arg(long, default_value = "127.0.0.1:0")]
    pub http_addr: SocketAddr,
    /// gRPC address.
    #[arg(long, default_value = "127.0.0.1:0")]
    pub grpc_addr: SocketAddr,
    /// Keep a history row of every observation.
    #[arg(long)]
    pub every_observation: bool,
    /// `limits.max_connections_per_address`.
    #[arg(long)]
    pub max_connections_per_address: Option<usize>,
}

/// The child's side: a server as `flags` say, its addresses and an admin key printed as one
/// JSON line, running until standard input closes.
pub async fn child_main(flags: &ChildFlags) -> anyhow::Result<()> {
    let mut config = Config {
        http_addr: flags.http_addr,
        grpc_addr: flags.grpc_addr,
        db: flags.db.clone(),
        admin_key: flags.admin_key.clone().map(Secret::new),
        ..Config::default()
    };
    if flags.every_observation {
        config.history.min_interval_ms = 0;
    }
    if let Some(n) = flags.max_connections_per_address {
        config.limits.max_connections_per_address = n;
    }
    let app = Application::build(config).await?;
    let admin_key = match (&app.created_admin_key, &flags.admin_key) {
        (Some(created), _) => created.expose().to_owned(),
        (None, Some(given)) => given.clone(),
        (None, None) => anyhow::bail!("the database has keys already: pass --admin-key"),
    };
    let ready = Ready {
        http: app.http_addr(),
        grpc: app.grpc_addr(),
        admin_key,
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
