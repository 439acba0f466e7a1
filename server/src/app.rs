//! The application: opens the database, restores maps, robots and their last
//! poses, binds both listeners and runs until told to stop, then shuts down
//! in order so nothing is lost (the pose history is flushed last).

use std::collections::HashMap;
use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::Context;
use tokio::net::TcpListener;
use tokio::sync::{mpsc, watch};
use tokio::task::JoinHandle;

use crate::clock::{Clock, SystemClock};
use crate::cluster::{self, Cluster};
use crate::config::Config;
use crate::fleet::{Fleet, MapSnapshot, PlaceSource, history};
use crate::grpc::EdgeLinkService;
use crate::http::{self, AppState};
use crate::keys::KeyCache;
use crate::places::PlaceModels;
use crate::secret::{self, Secret};
use crate::store::{ApiKeyRecord, Role, Store, now_ns};
use crate::tls::{self, Side, Tls};
use crate::vda5050;

/// How long each server may take to finish its connections at shutdown.
const DRAIN: Duration = Duration::from_secs(5);

/// A built server, listening on both addresses.
pub struct Application {
    /// The REST listener, until the server starts.
    http: Option<TcpListener>,
    /// The gRPC listener, until the server starts.
    grpc: Option<TcpListener>,
    state: AppState,
    history: JoinHandle<()>,
    /// The survey frames' writer.
    survey_writer: JoinHandle<()>,
    config: Config,
    /// The listeners' TLS, when configured.
    tls: Option<Arc<Tls>>,
    /// VDA 5050 over MQTT, when enabled.
    mqtt: Option<vda5050::Settings>,
    /// The admin key created at this start, if the database had no key.
    pub created_admin_key: Option<Secret>,
    /// This server's membership of the servers sharing its database.
    cluster: Arc<Cluster>,
}

impl Application {
    /// Builds the server with the system clock.
    pub async fn build(config: Config) -> anyhow::Result<Self> {
        Self::build_with_clock(config, Arc::new(SystemClock)).await
    }

    /// Builds the server with an injected clock (tests drive time by hand).
    pub async fn build_with_clock(config: Config, clock: Arc<dyn Clock>) -> anyhow::Result<Self> {
        config
            .validate()
            .map_err(|e| anyhow::anyhow!("invalid configuration: {e}"))?;
        let tls = match &config.tls {
            Some(t) => Some(Arc::new(Tls::load(t)?)),
            None => {
                warn_plain(&config);
                None
            }
        };
        let mqtt = match config.mqtt.enabled {
            true => Some(vda5050::Settings::new(&config.mqtt).map_err(|e| anyhow::anyhow!(e))?),
            false => None,
        };
        let server_id = cluster::new_server_id();
        let store = Store::open_with(&config.db, &config.storage)
            .await?
            .fence_owner(&server_id);
        let created_admin_key = bootstrap_admin_key(&store, config.admin_key.as_ref()).await?;
        let keys = Arc::new(KeyCache::new(&store.list_keys().await?));
        let (fleet, places, history, survey_writer) = start_fleet(&config, &store, clock).await?;
        restore(&store, &fleet).await?;
        let http = TcpListener::bind(config.http_addr)
            .await
            .with_context(|| format!("binding the HTTP address {}", config.http_addr))?;
        let grpc = TcpListener::bind(config.grpc_addr)
            .await
            .with_context(|| format!("binding the gRPC address {}", config.grpc_addr))?;
        let cluster = Cluster::join(
            store.clone(),
            fleet.clone(),
            &config.cluster,
            (server_id, grpc.local_addr().unwrap_or(config.grpc_addr)),
        )
        .await?;
        let state = AppState {
            store,
            fleet,
            keys: keys.clone(),
            locks: Arc::new(crate::http::locks::KeyedLocks::default()),
            places,
            stream_tokens: Arc::new(http::StreamTokens::new(
                keys.clone(),
                config.limits.max_stream_tokens_per_key,
                config.limits.max_stream_tokens,
            )),
            limits: config.limits.clone(),
            metrics: config.metrics.clone(),
            ready: Arc::new(AtomicBool::new(true)),
            cluster: cluster.clone(),
        };
        Ok(Self {
            http: Some(http),
            grpc: Some(grpc),
            state,
            history,
            survey_writer,
            config,
            tls,
            mqtt,
            created_admin_key,
            cluster,
        })
    }

    /// The listeners' TLS (to reload its files by hand; SIGHUP does the same).
    pub fn tls(&self) -> Option<Arc<Tls>> {
        self.tls.clone()
    }

    /// The bound REST address (useful when the port was 0).
    pub fn http_addr(&self) -> SocketAddr {
        self.http
            .as_ref()
            .and_then(|l| l.local_addr().ok())
            .unwrap_or(self.config.http_addr)
    }

    /// The bound gRPC address.
    pub fn grpc_addr(&self) -> SocketAddr {
        self.grpc
            .as_ref()
            .and_then(|l| l.local_addr().ok())
            .unwrap_or(self.config.grpc_addr)
    }

    /// Serves until `shutdown` completes, then stops gracefully: stops
    /// accepting, ends the robot actors and streams, flushes the pose history
    /// and closes the database.
    pub async fn run_until(
        mut self,
        shutdown: impl Future<Output = ()> + Send,
    ) -> anyhow::Result<()> {
        let (stop_tx, stop_rx) = watch::channel(false);
        let tasks = self.start(stop_rx)?;
        let scheme = if self.tls.is_some() {
            "TLS"
        } else {
            "plain TCP"
        };
        tracing::info!(http = %self.config.http_addr, grpc = %self.config.grpc_addr, transport = scheme, "asterism-server running");
        shutdown.await;
        self.shut_down(tasks, stop_tx).await;
        Ok(())
    }

    /// Starts the listeners' servers and the background tasks; they stop when `stop` turns true.
    fn start(&mut self, stop: watch::Receiver<bool>) -> anyhow::Result<Tasks> {
        let router = http::router(self.state.clone());
        let limits = &self.config.limits;
        let conn_limits = tls::ConnLimits {
            max_connections: limits.max_connections,
            idle_timeout: std::time::Duration::from_secs(limits.idle_timeout_s),
            max_per_address: limits.max_connections_per_address,
            max_handshakes_per_address: limits.max_handshakes_per_address,
        };
        let (http_in, http_accept) = tls::accept(
            self.http.take().context("the REST listener was taken")?,
            self.tls.clone(),
            (Side::Rest, false),
            conn_limits,
        )?;
        // Nagle off on the edge link: an observation's answer is a few small HTTP/2 frames,
        // which Nagle and delayed ACKs would otherwise hold for up to 40 ms.
        let (grpc_in, grpc_accept) = tls::accept(
            self.grpc.take().context("the gRPC listener was taken")?,
            self.tls.clone(),
            (Side::Grpc, true),
            conn_limits,
        )?;
        let membership = self.cluster.spawn(cluster::Caches {
            keys: self.state.keys.clone(),
            places: self.state.places.clone(),
        });
        let mqtt = self.config.mqtt.enabled.then(|| {
            tracing::info!(host = %self.config.mqtt.host, port = self.config.mqtt.port, version = %self.config.mqtt.version, "VDA 5050 over MQTT on");
            vda5050::spawn(
                self.state.fleet.clone(),
                self.mqtt.take().expect("MQTT settings checked at build"),
                self.state.fleet.clock().clone(),
                stop.clone(),
            )
        });
        let header_read_timeout = Duration::from_secs(self.config.limits.header_read_timeout_s);
        let http = tokio::spawn(http::serve(
            http_in,
            router,
            header_read_timeout,
            stopped(stop.clone()),
        ));
        Ok(Tasks {
            http,
            grpc: self.spawn_grpc(grpc_in, stop),
            mqtt,
            membership,
            background: vec![
                http_accept,
                grpc_accept,
                tls::reload_on_hangup(self.tls.clone()),
                self.state.store.spawn_checkpointer(),
                self.state.fleet.spawn_health_watch(),
            ],
        })
    }

    /// The edge link's gRPC server on `incoming`, until `stop` turns true.
    fn spawn_grpc(
        &self,
        incoming: tls::Incoming,
        stop: watch::Receiver<bool>,
    ) -> JoinHandle<Result<(), tonic::transport::Error>> {
        let limits = &self.config.limits;
        let service = EdgeLinkService::new(
            self.state.fleet.clone(),
            limits.max_leds_per_observation,
            limits.max_clock_skew_s,
        )
        .with_config(&self.config.edge_link)
        .with_cluster(self.cluster.clone())
        .into_server(limits.max_grpc_message_bytes);
        tokio::spawn(
            tonic::transport::Server::builder()
                // HTTP/2 pings find edges that vanished without closing (a robot powered off
                // mid-stream, a half-open TCP connection) and end their connections.
                .http2_keepalive_interval(Some(self.config.edge_link.keepalive_interval()))
                .http2_keepalive_timeout(Some(self.config.edge_link.keepalive_timeout()))
                // Wider receive windows: an edge's observations (a few hundred bytes each) are
                // granted back in one WINDOW_UPDATE per 128 KiB (some 300 observations) instead
                // of one per 32 KiB of the default 64 KiB window, on the stream and on the
                // connection; what one connection can make the server buffer stays bounded.
                .initial_stream_window_size(Some(EDGE_STREAM_WINDOW))
                .initial_connection_window_size(Some(EDGE_CONNECTION_WINDOW))
                .add_service(service)
                .serve_with_incoming_shutdown(incoming.into_stream(), stopped(stop)),
        )
    }

    /// Shuts down in order so nothing is lost: streams and connections first, then the robots,
    /// the writers (the pose history last), the lease registration and the database.
    async fn shut_down(self, tasks: Tasks, stop: watch::Sender<bool>) {
        tracing::info!("shutting down");
        self.state.ready.store(false, Ordering::Relaxed);
        // No more following or heartbeats: the robots stop here, their leases go with their streams.
        tasks.membership.abort();
        // Live streams end first, so HTTP connections can drain.
        self.state.fleet.events().close();
        let _ = stop.send(true);
        finish("HTTP", tasks.http).await;
        if let Some(task) = tasks.mqtt
            && let Err(e) = task.await
        {
            tracing::error!(error = %e, "VDA 5050 publisher failed");
        }
        self.state.fleet.shutdown().await;
        finish("gRPC", tasks.grpc).await;
        for task in tasks.background {
            task.abort();
        }
        self.state.fleet.surveys().finish();
        if let Err(e) = self.survey_writer.await {
            tracing::error!(error = %e, "survey frame writer failed");
        }
        drop(self.state.fleet);
        if let Err(e) = self.history.await {
            tracing::error!(error = %e, "pose history writer failed");
        }
        // Last, once every pose is stored: another server may take the robots at once.
        self.cluster.leave().await;
        self.state.store.close().await;
        tracing::info!("stopped");
    }
}

/// The HTTP/2 receive window of one edge stream, bytes (a robot has one stream a connection).
const EDGE_STREAM_WINDOW: u32 = 256 << 10;
/// The HTTP/2 receive window of one edge connection, bytes.
const EDGE_CONNECTION_WINDOW: u32 = 256 << 10;

/// What a running server has started.
struct Tasks {
    /// The REST server.
    http: JoinHandle<std::io::Result<()>>,
    /// The edge link's gRPC server.
    grpc: JoinHandle<Result<(), tonic::transport::Error>>,
    /// The VDA 5050 publisher, when enabled.
    mqtt: Option<JoinHandle<()>>,
    /// Following the other servers and the lease heartbeat.
    membership: JoinHandle<()>,
    /// Accept loops, certificate reloads, WAL checkpoints and the map-health watch.
    background: Vec<JoinHandle<()>>,
}

/// Resolves once `stop` turns true.
async fn stopped(mut stop: watch::Receiver<bool>) {
    let _ = stop.wait_for(|s| *s).await;
}

/// The fleet on `store`, with its pose-history writer, its survey recorder (the surveys still
/// recording reopened) and its place models; returns it with the place models and the two
/// writers' tasks (the robots are restored afterwards).
async fn start_fleet(
    config: &Config,
    store: &Store,
    clock: Arc<dyn Clock>,
) -> anyhow::Result<(Arc<Fleet>, Arc<PlaceModels>, JoinHandle<()>, JoinHandle<()>)> {
    let (history_tx, history_rx) = mpsc::channel(history::CHANNEL_ROWS);
    let metrics = Arc::new(crate::metrics::Metrics::new());
    let history = history::spawn(
        store.clone(),
        history_rx,
        config.history.clone(),
        metrics.clone(),
    );
    let interval_ns =
        i64::try_from(config.history.min_interval_ms.saturating_mul(1_000_000)).unwrap_or(i64::MAX);
    let (surveys, survey_writer) = crate::fleet::recorder::SurveyRecorder::spawn(store.clone());
    for open in store.recording_surveys().await? {
        surveys.open(&open.map_id, &open.id);
    }
    let places = Arc::new(PlaceModels::default());
    let fleet = Arc::new(
        Fleet::new(config.filter.clone(), clock, history_tx, interval_ns)
            .with_metrics(metrics)
            .with_surveys(surveys)
            .with_places(PlaceSource {
                store: store.clone(),
                models: places.clone(),
            }),
    );
    Ok((fleet, places, history, survey_writer))
}

/// Warns about each listener bound beyond the loopback interface without TLS: robot traffic and
/// API keys would cross the network in clear text.
fn warn_plain(config: &Config) {
    for (name, addr) in [
        ("http_addr", config.http_addr),
        ("grpc_addr", config.grpc_addr),
    ] {
        if !addr.ip().is_loopback() {
            tracing::warn!(setting = name, %addr, "listening beyond the loopback interface without TLS: configure [tls] cert and key");
        }
    }
}

async fn finish<E: std::fmt::Display>(name: &str, task: JoinHandle<Result<(), E>>) {
    let abort = task.abort_handle();
    match tokio::time::timeout(DRAIN, task).await {
        Ok(Ok(Ok(()))) => {}
        Ok(Ok(Err(e))) => tracing::error!(error = %e, "{name} server failed"),
        Ok(Err(e)) => tracing::error!(error = %e, "{name} server task failed"),
        Err(_) => {
            tracing::warn!("{name} connections still open after {DRAIN:?}; closing them");
            abort.abort();
        }
    }
}

/// Creates the first admin key when the database has none: the configured one,
/// or a new one that the caller prints once.
async fn bootstrap_admin_key(
    store: &Store,
    configured: Option<&Secret>,
) -> anyhow::Result<Option<Secret>> {
    if !store.list_keys().await?.is_empty() {
        return Ok(None);
    }
    let (key, generated) = match configured {
        Some(k) => (k.clone(), false),
        None => (secret::generate("ak_"), true),
    };
    let record = ApiKeyRecord {
        id: "admin".into(),
        role: Role::Admin,
        key_hash: secret::hash(key.expose()),
        created_ns: now_ns(),
    };
    store
        .insert_key(&record)
        .await
        .context("storing the first admin key")?;
    tracing::info!(generated, "first admin API key installed");
    Ok(generated.then_some(key))
}

/// Loads every map and starts every robot with its last pose.
async fn restore(store: &Store, fleet: &Fleet) -> anyhow::Result<()> {
    let ids = store.map_ids().await?;
    for id in &ids {
        if let Some(rec) = store.get_map(id).await? {
            let snapshot = MapSnapshot::build(&rec.doc, rec.version)
                .with_context(|| format!("stored map `{id}` no longer builds an index"))?;
            fleet.set_map(snapshot);
        }
    }
    let mut poses: HashMap<String, _> = store
        .last_poses()
        .await?
        .into_iter()
        .map(|p| (p.robot_id.clone(), p))
        .collect();
    let robots = store.list_robots().await?;
    let restored = poses.len();
    for r in robots.iter().cloned() {
        let pose = poses.remove(&r.id);
        fleet
            .add_robot(r, pose)
            .context("starting a stored robot")?;
    }
    tracing::info!(
        maps = ids.len(),
        robots = robots.len(),
        poses = restored,
        "state restored"
    );
    Ok(())
}

/// Completes on SIGINT (Ctrl-C) or SIGTERM.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(e) => {
                tracing::error!(error = %e, "cannot listen for SIGTERM");
                std::future::pending::<()>().await;
            }
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => tracing::info!("SIGINT received"),
        _ = term => tracing::info!("SIGTERM received"),
    }
}
