//! The servers `asterism bench fleet` streams to: children this run started (one, or several
//! sharing one database), or an external one.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use crate::bench::child::{ChildArgs, ChildServer, cpu_seconds};

/// Which server the robots stream to.
#[derive(Debug, Clone)]
pub enum FleetServer {
    /// A child process: the `asterism` executable at this path run as `bench child-server`.
    Child(PathBuf),
    /// `servers` child processes of the `asterism` executable `exe` sharing the database `db`
    /// (a PostgreSQL URL when there are several); robot `i` streams to server `i mod servers`.
    Children {
        /// The `asterism` executable.
        exe: PathBuf,
        /// How many servers (1–8).
        servers: usize,
        /// Their database (a temporary SQLite file when `None`).
        db: Option<PathBuf>,
    },
    /// A server already running.
    External(External),
}

/// A server already running, at these addresses.
#[derive(Debug, Clone)]
pub struct External {
    /// REST address.
    pub http: SocketAddr,
    /// gRPC address.
    pub grpc: SocketAddr,
    /// An admin API key (the bench creates a map and its robots).
    pub api_key: String,
    /// Its process id, when it runs on this machine: its CPU time is then reported.
    pub pid: Option<u32>,
}

/// The admin key the bench's children share (a database that several of them open has one).
const CHILDREN_KEY: &str = "ak_bench_fleet_children_admin_key";

/// The servers under test.
pub(crate) enum Target {
    /// Children this run started, in robot order.
    Children(Vec<ChildServer>),
    /// A server already running.
    External(External),
}

impl Target {
    /// Starts what `server` names, children on the cores `cpus` lists (`taskset -c`) when given.
    pub(crate) async fn start(server: &FleetServer, cpus: Option<&str>) -> anyhow::Result<Self> {
        let on_cpus = ChildArgs {
            cpus: cpus.map(str::to_owned),
            ..ChildArgs::default()
        };
        Ok(match server {
            FleetServer::Child(exe) => {
                Self::Children(vec![ChildServer::spawn_with(exe, &on_cpus).await?])
            }
            FleetServer::Children { exe, servers, db } => {
                Self::Children(children(exe, *servers, db.as_deref(), on_cpus).await?)
            }
            FleetServer::External(e) => Self::External(e.clone()),
        })
    }

    /// REST and gRPC addresses and admin key of the server robot `i` streams to.
    pub(crate) fn addrs(&self, i: usize) -> (SocketAddr, SocketAddr, &str) {
        match self {
            Self::Children(c) => {
                let c = &c[i % c.len()];
                (c.http, c.grpc, &c.admin_key)
            }
            Self::External(e) => (e.http, e.grpc, &e.api_key),
        }
    }

    /// How many servers the robots are spread over.
    pub(crate) fn servers(&self) -> usize {
        match self {
            Self::Children(c) => c.len(),
            Self::External(_) => 1,
        }
    }

    /// What the report calls it.
    pub(crate) fn describe(&self) -> String {
        match self {
            Self::Children(c) if c.len() == 1 => "child process".into(),
            Self::Children(c) => format!("{} child processes on one database", c.len()),
            Self::External(e) => format!("external {}", e.http),
        }
    }

    /// CPU time the servers used so far (all children together), seconds, when known.
    pub(crate) fn cpu(&self) -> anyhow::Result<Option<f64>> {
        match self {
            Self::Children(c) => c
                .iter()
                .map(|c| cpu_seconds(c.pid()))
                .sum::<anyhow::Result<f64>>()
                .map(Some),
            Self::External(e) => e.pid.map(cpu_seconds).transpose(),
        }
    }

    /// The cores the (first) server may run on, when it runs on this machine.
    pub(crate) fn cpus(&self) -> Option<String> {
        let pid = match self {
            Self::Children(c) => c.first().map(ChildServer::pid),
            Self::External(e) => e.pid,
        }?;
        crate::bench::fleet::cpus_allowed(pid)
    }

    /// Stops the children.
    pub(crate) async fn stop(self) -> anyhow::Result<()> {
        if let Self::Children(children) = self {
            for c in children {
                c.stop().await?;
            }
        }
        Ok(())
    }
}

/// `n` children on `db` (one shared admin key), or one on a temporary database; `base` says
/// where they run.
async fn children(
    exe: &Path,
    n: usize,
    db: Option<&Path>,
    base: ChildArgs,
) -> anyhow::Result<Vec<ChildServer>> {
    anyhow::ensure!((1..=8).contains(&n), "--servers must be in 1..=8");
    let Some(db) = db else {
        anyhow::ensure!(
            n == 1,
            "--servers {n} needs --db postgres://… (one database they share)"
        );
        return Ok(vec![ChildServer::spawn_with(exe, &base).await?]);
    };
    let shared = n > 1;
    anyhow::ensure!(
        !shared || db.to_string_lossy().starts_with("postgres"),
        "--servers {n}: several servers share a PostgreSQL database, not a SQLite file"
    );
    let args = ChildArgs {
        db: Some(db.to_owned()),
        admin_key: Some(CHILDREN_KEY.into()),
        ..base
    };
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        out.push(ChildServer::spawn_with(exe, &args).await?);
    }
    Ok(out)
}
