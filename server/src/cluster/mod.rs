//! Several servers on one database: which server runs each robot's filter, and how the others
//! learn of edits.
//!
//! A robot's filter runs on the server holding its lease (`robot_leases`): taken when the robot's
//! stream opens, renewed by the server's heartbeat while the stream is open, released when it
//! ends. A stream that reaches a server while another, live server holds the lease is refused
//! (`UNAVAILABLE`), and the edge tries its next address. A server takes a lease that lapsed at
//! once, and one whose holder is dead (stopped, silent for a lease time, or — on PostgreSQL — no
//! longer holding its liveness lock, which the database frees the moment that server's process
//! dies); it then continues from the robot's last durable state, read back from the database,
//! and the edge replays what was not acknowledged. Writes of robots' last poses are fenced on
//! the leases (`Store::fence_owner`), so a server that lost a robot cannot overwrite it.
//!
//! Every server answers REST for every robot: the robots it does not serve follow the database
//! (`sync`), as do maps, robots, API keys, place models and open surveys edited on other servers;
//! a survey solved on one server waits for the frames the others still hold (`surveys`).

mod heartbeat;
mod surveys;
mod sync;

use std::collections::{HashMap, HashSet};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use asterism_model::SettingError;
use serde::{Deserialize, Serialize};
use tokio::task::JoinHandle;

use crate::fleet::{Command, Fleet, RobotLink};
use crate::store::{Acquired, Engine, LeaseRecord, ServerRecord, Store};
pub use sync::Caches;

/// How long a stopped server's registration is kept, ns (a day).
const SERVERS_KEPT_NS: i64 = 86_400 * 1_000_000_000;

/// `[cluster]`: leases and the following of other servers' edits.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ClusterConfig {
    /// How long a robot's lease outlives its server's last heartbeat, seconds (2–300, default
    /// 10): the longest a robot waits for another server after its server stops answering
    /// without its process ending (a process that ends is noticed at once on PostgreSQL).
    pub lease_ttl_s: f64,
    /// How often a server looks for edits made on other servers and follows the robots it does
    /// not serve, milliseconds (100–10,000, default 500; PostgreSQL only: a SQLite file has one
    /// server).
    pub sync_interval_ms: u64,
    /// The name this server registers under, for people (default: the host name).
    pub name: Option<String>,
}

impl Default for ClusterConfig {
    fn default() -> Self {
        Self {
            lease_ttl_s: 10.0,
            sync_interval_ms: 500,
            name: None,
        }
    }
}

impl ClusterConfig {
    /// Checks the ranges; the error names the setting.
    pub fn validate(&self) -> Result<(), SettingError> {
        SettingError::in_range(
            "cluster.lease_ttl_s",
            self.lease_ttl_s,
            2.0..=300.0,
            "seconds",
        )?;
        SettingError::in_range(
            "cluster.sync_interval_ms",
            self.sync_interval_ms,
            100..=10_000,
            "milliseconds",
        )?;
        if let Some(n) = &self.name
            && (n.is_empty() || n.len() > 128 || n.chars().any(char::is_control))
        {
            return Err(SettingError::new(
                "cluster.name",
                "must be 1–128 printable characters",
            ));
        }
        Ok(())
    }
}

/// Why a stream may not run its robot here.
#[derive(Debug, thiserror::Error)]
pub enum ClaimError {
    /// Another, live server holds the robot's lease.
    #[error(
        "robot `{robot}` is served by server {owner} (lease held until {until}); connect to \
         another address"
    )]
    Held {
        /// The robot.
        robot: String,
        /// The holder, as `name (grpc address)`.
        owner: String,
        /// When the lease lapses unless renewed, RFC 3339.
        until: String,
    },
    /// The database failed.
    #[error("the robot's lease could not be taken: {0}")]
    Db(#[from] sqlx::Error),
}

/// This server's membership.
pub struct Cluster {
    store: Store,
    fleet: Arc<Fleet>,
    me: ServerRecord,
    ttl_ns: i64,
    sync_every: Duration,
    /// The claims of the open streams per robot on this server (never an empty set); a robot's
    /// lease is held while it has one. A lost lease clears the robot's claims, so a stream of
    /// it that ends later cannot take a newer stream's claim with it.
    streams: Mutex<HashMap<String, HashSet<u64>>>,
    /// The next claim's number.
    next_claim: AtomicU64,
    /// Taken by every change of this server's leases (claims, releases, the heartbeat), so none
    /// of them acts on what another is halfway through.
    claims: tokio::sync::Mutex<()>,
    /// Each robot's lease holder as last read (robots nobody serves are absent).
    owners: Mutex<HashMap<String, String>>,
    /// PostgreSQL: the connection holding this server's liveness lock.
    liveness: tokio::sync::Mutex<Option<sqlx::AnyConnection>>,
}

impl Cluster {
    /// Registers this server as `id` ([`new_server_id`]; the store's fence, see
    /// `Store::fence_owner`) listening for edges on `grpc_addr` and, on PostgreSQL, takes its
    /// liveness lock. On SQLite, the only server of its file, every earlier server's
    /// registration is marked stopped (it was this one before a restart).
    pub async fn join(
        store: Store,
        fleet: Arc<Fleet>,
        config: &ClusterConfig,
        (id, grpc_addr): (String, std::net::SocketAddr),
    ) -> anyhow::Result<Arc<Self>> {
        let now = store.clock_ns().await?;
        let key = rand::random_range(1..i32::MAX);
        let me = ServerRecord {
            id,
            name: config.name.clone().unwrap_or_else(host_name),
            grpc_addr: grpc_addr.to_string(),
            lock_key: (store.engine() == Engine::Postgres).then_some(i64::from(key)),
            started_ns: now,
            heartbeat_ns: now,
            stopped_ns: None,
        };
        let liveness = store.hold_liveness_lock(key).await?;
        if store.engine() == Engine::Sqlite {
            for s in store.servers().await? {
                if s.stopped_ns.is_none() {
                    store.stop_server(&s.id, now).await?;
                }
            }
        }
        store.register_server(&me).await?;
        // Registrations of servers stopped more than a day ago are history nobody reads.
        store.prune_servers(now - SERVERS_KEPT_NS).await?;
        tracing::info!(server = %me.id, name = %me.name, engine = ?store.engine(), "server registered");
        Ok(Arc::new(Self {
            store,
            fleet,
            ttl_ns: (config.lease_ttl_s * 1e9) as i64,
            sync_every: Duration::from_millis(config.sync_interval_ms),
            me,
            streams: Mutex::default(),
            next_claim: AtomicU64::new(1),
            claims: tokio::sync::Mutex::new(()),
            owners: Mutex::default(),
            liveness: tokio::sync::Mutex::new(liveness),
        }))
    }

    /// The server holding `robot_id`'s lease as last read, if any.
    pub fn owner_of(&self, robot_id: &str) -> Option<String> {
        lock(&self.owners).get(robot_id).cloned()
    }

    /// Takes `robot`'s lease for a stream opening on this server. When this server takes it
    /// from another (or afresh), the robot's actor first continues from its last durable state
    /// in the database. Returns the stream's claim, which must be given back with
    /// [`Cluster::stream_ended`].
    pub async fn claim(&self, robot: &RobotLink) -> Result<u64, ClaimError> {
        let id = robot.record.id.as_str();
        let _claims = self.claims.lock().await;
        self.take(robot).await?;
        let claim = self.next_claim.fetch_add(1, Ordering::Relaxed);
        lock(&self.streams)
            .entry(id.to_owned())
            .or_default()
            .insert(claim);
        Ok(claim)
    }

    /// Makes this server the robot's last lease holder for an operator's pose while no stream
    /// of it is open anywhere (so the pose it stores is not refused by the fence and the next
    /// server to take the robot continues from it); `Held` while another live server streams it.
    /// The lease is held until [`Cluster::pose_stored`], so no other server takes the robot
    /// before the pose is in the database.
    pub async fn claim_for_pose(&self, robot: &RobotLink) -> Result<(), ClaimError> {
        let _claims = self.claims.lock().await;
        self.take(robot).await
    }

    /// The operator's pose of [`Cluster::claim_for_pose`] is stored (or given up): the lease
    /// goes unless a stream of the robot opened here meanwhile (a lease left held lapses, and
    /// the heartbeat releases it).
    pub async fn pose_stored(&self, robot_id: &str) {
        let _claims = self.claims.lock().await;
        if lock(&self.streams).contains_key(robot_id) {
            return;
        }
        if let Err(e) = self.store.release_lease(robot_id, &self.me.id).await {
            tracing::warn!(robot = %robot_id, error = %e, "robot lease not released after an operator's pose; the next heartbeat releases it");
        }
    }

    /// Asks for the lease; frees a dead holder's leases once and asks again.
    async fn take(&self, robot: &RobotLink) -> Result<(), ClaimError> {
        let id = robot.record.id.as_str();
        let mut freed = false;
        loop {
            let now = self.store.clock_ns().await?;
            let got = self
                .store
                .acquire_lease(id, &self.me.id, now, now + self.ttl_ns)
                .await?;
            match got {
                Acquired::Renewed => {
                    lock(&self.owners).insert(id.to_owned(), self.me.id.clone());
                    return Ok(());
                }
                Acquired::Taken { epoch, from } => {
                    tracing::info!(robot = %id, epoch, from = from.as_deref().unwrap_or("nobody"), "robot lease taken");
                    lock(&self.owners).insert(id.to_owned(), self.me.id.clone());
                    self.continue_from_store(robot, false).await?;
                    return Ok(());
                }
                Acquired::Held(lease) if !freed && self.is_dead(&lease.owner, now).await? => {
                    tracing::warn!(robot = %id, dead = %lease.owner, "lease holder is dead; its leases are freed");
                    self.store.stop_server(&lease.owner, now).await?;
                    freed = true;
                }
                Acquired::Held(lease) => return Err(self.held(id, &lease).await),
            }
        }
    }

    /// Restores `robot`'s actor from its stored last pose, which also ends any stream of it
    /// here; a robot with none is restarted afresh when `afresh`, else left as it is (nobody
    /// stored a state it should continue from).
    async fn continue_from_store(
        &self,
        robot: &RobotLink,
        afresh: bool,
    ) -> Result<(), sqlx::Error> {
        let pose = self.store.last_pose(&robot.record.id).await?;
        if pose.is_none() && !afresh {
            return Ok(());
        }
        let (reply, done) = tokio::sync::oneshot::channel();
        let restore = Command::Restore {
            pose: pose.map(Box::new),
            reply: Some(reply),
        };
        if robot.inbox.send(restore).await.is_ok() {
            let _ = done.await;
        }
        Ok(())
    }

    /// Whether server `id` is dead at `now_ns`: unknown, stopped, silent for a lease time, or
    /// (PostgreSQL) without its liveness lock.
    async fn is_dead(&self, id: &str, now_ns: i64) -> Result<bool, sqlx::Error> {
        let Some(s) = self.store.servers().await?.into_iter().find(|s| s.id == id) else {
            return Ok(true);
        };
        self.record_is_dead(&s, now_ns).await
    }

    /// Whether the server registered as `s` is dead at `now_ns` (see [`Cluster::is_dead`]).
    async fn record_is_dead(&self, s: &ServerRecord, now_ns: i64) -> Result<bool, sqlx::Error> {
        if s.stopped_ns.is_some() || s.heartbeat_ns < now_ns - self.ttl_ns {
            return Ok(true);
        }
        match s.lock_key.and_then(|k| i32::try_from(k).ok()) {
            Some(key) => Ok(self.store.liveness_lock_held(key).await? == Some(false)),
            None => Ok(false),
        }
    }

    /// The refusal naming the live holder of `lease`.
    async fn held(&self, robot: &str, lease: &LeaseRecord) -> ClaimError {
        let servers = self.store.servers().await.unwrap_or_default();
        let owner = servers.iter().find(|s| s.id == lease.owner).map_or_else(
            || lease.owner.clone(),
            |s| format!("{} ({}, {})", s.id, s.name, s.grpc_addr),
        );
        ClaimError::Held {
            robot: robot.to_owned(),
            owner,
            until: crate::clock::rfc3339(lease.expires_ns).unwrap_or_default(),
        }
    }

    /// A stream of `robot_id` whose [`Cluster::claim`] was `claim` ended; the last one releases
    /// the lease (in the background), so another server may take the robot at once. A claim the
    /// heartbeat cleared (the lease was lost meanwhile) releases nothing.
    pub fn stream_ended(self: &Arc<Self>, robot_id: &str, claim: u64) {
        if !self.forget_stream(robot_id, claim) {
            return;
        }
        let cluster = self.clone();
        let robot = robot_id.to_owned();
        tokio::spawn(async move {
            let _claims = cluster.claims.lock().await;
            // A new stream may have claimed the robot again meanwhile: it keeps the lease.
            if lock(&cluster.streams).contains_key(&robot) {
                return;
            }
            {
                let mut owners = lock(&cluster.owners);
                if owners.get(&robot) == Some(&cluster.me.id) {
                    owners.remove(&robot);
                }
            }
            match cluster.store.release_lease(&robot, &cluster.me.id).await {
                Ok(released) => tracing::debug!(robot = %robot, released, "robot lease released"),
                Err(e) => {
                    tracing::warn!(robot = %robot, error = %e, "robot lease not released; the next heartbeat releases it")
                }
            }
        });
    }

    /// Gives back `claim` of `robot_id`; whether it was the robot's last (a claim already
    /// cleared is not).
    fn forget_stream(&self, robot_id: &str, claim: u64) -> bool {
        give_back(&mut lock(&self.streams), robot_id, claim)
    }

    /// Runs the heartbeat (every fifth of the lease time) and, on PostgreSQL, the following of
    /// other servers' edits (`sync_interval_ms`), each in a task of its own, until aborted.
    pub fn spawn(self: &Arc<Self>, caches: Caches) -> JoinHandle<()> {
        let cluster = self.clone();
        tokio::spawn(async move {
            let beating = cluster.clone();
            let beat = tokio::spawn(async move {
                let every = Duration::from_nanos((beating.ttl_ns / 5).max(1) as u64);
                let mut tick = tokio::time::interval(every);
                tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
                loop {
                    tick.tick().await;
                    beating.heartbeat().await;
                }
            });
            // Aborting this task drops the guard, which ends the heartbeat too.
            let _beat = AbortOnDrop(beat);
            if cluster.store.engine() != Engine::Postgres {
                return std::future::pending().await;
            }
            let mut tick = tokio::time::interval(cluster.sync_every);
            tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            let mut state = sync::Seen::starting_from(&caches);
            loop {
                tick.tick().await;
                if let Err(e) = sync::run(&cluster, &caches, &mut state).await {
                    tracing::warn!(error = %e, "following other servers' edits failed");
                }
            }
        })
    }

    /// Leaves the cluster at shutdown: marks this server stopped, which lets its leases lapse
    /// at once, and drops the liveness lock.
    pub async fn leave(&self) {
        let stop = async {
            let now = self.store.clock_ns().await?;
            self.store.stop_server(&self.me.id, now).await
        };
        if let Err(e) = stop.await {
            tracing::warn!(error = %e, "could not mark this server stopped; its leases lapse");
        }
        if let Some(c) = self.liveness.lock().await.take() {
            let _ = sqlx::Connection::close(c).await;
        }
    }
}

/// A new server id: 16 random hex digits (a restarted server is a new one).
pub fn new_server_id() -> String {
    format!("{:016x}", rand::random::<u64>())
}

/// The host name, or `asterism` when it cannot be read.
fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .or_else(|_| std::fs::read_to_string("/etc/hostname"))
        .map(|s| s.trim().to_owned())
        .ok()
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "asterism".into())
}

/// Aborts its task when dropped.
struct AbortOnDrop(JoinHandle<()>);

impl Drop for AbortOnDrop {
    fn drop(&mut self) {
        self.0.abort();
    }
}

/// Removes `claim` from `robot_id`'s claims in `streams` (dropping the robot once it has none);
/// whether that was its last claim. A claim not there (cleared when the lease was lost) changes
/// nothing.
fn give_back(streams: &mut HashMap<String, HashSet<u64>>, robot_id: &str, claim: u64) -> bool {
    let Some(claims) = streams.get_mut(robot_id) else {
        return false;
    };
    if !claims.remove(&claim) {
        return false;
    }
    if claims.is_empty() {
        streams.remove(robot_id);
        return true;
    }
    false
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_out_of_range_are_refused_naming_them() {
        assert!(ClusterConfig::default().validate().is_ok());
        let bad = [
            (
                ClusterConfig {
                    lease_ttl_s: 1.0,
                    ..Default::default()
                },
                "cluster.lease_ttl_s",
            ),
            (
                ClusterConfig {
                    lease_ttl_s: f64::NAN,
                    ..Default::default()
                },
                "cluster.lease_ttl_s",
            ),
            (
                ClusterConfig {
                    sync_interval_ms: 50,
                    ..Default::default()
                },
                "cluster.sync_interval_ms",
            ),
            (
                ClusterConfig {
                    name: Some(String::new()),
                    ..Default::default()
                },
                "cluster.name",
            ),
            (
                ClusterConfig {
                    name: Some("a\nb".into()),
                    ..Default::default()
                },
                "cluster.name",
            ),
        ];
        for (config, field) in bad {
            let e = config.validate().unwrap_err();
            assert_eq!(e.field, field, "{e}");
        }
    }

    /// Two streams of one robot: the lease goes with the last. A stream whose claim the
    /// heartbeat cleared (the lease was lost) and that ends after a new stream claimed the robot
    /// again takes nothing of the new claim.
    #[test]
    fn a_claim_given_back_late_leaves_a_newer_claim_alone() {
        let mut streams: HashMap<String, HashSet<u64>> = HashMap::new();
        streams.entry("rb".into()).or_default().extend([1, 2]);
        assert!(!give_back(&mut streams, "rb", 1), "stream 2 still holds it");
        assert!(give_back(&mut streams, "rb", 2), "the last stream releases");
        assert!(streams.is_empty());

        streams.entry("rb".into()).or_default().insert(3);
        streams.remove("rb"); // the heartbeat: lease lost
        streams.entry("rb".into()).or_default().insert(4); // a new stream claims it again
        assert!(
            !give_back(&mut streams, "rb", 3),
            "the old stream releases nothing"
        );
        assert_eq!(streams["rb"], HashSet::from([4]));
        assert!(!give_back(&mut streams, "other", 4));
        assert!(give_back(&mut streams, "rb", 4));
    }

    #[test]
    fn server_ids_are_sixteen_hex_digits_and_differ() {
        let (a, b) = (new_server_id(), new_server_id());
        assert_eq!(a.len(), 16);
        assert!(a.chars().all(|c| c.is_ascii_hexdigit()));
        assert_ne!(a, b);
    }
}
