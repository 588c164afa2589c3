//! Putting the server together and taking it apart: open memory, start the step writer, build the
//! registry and router, listen, and on the shutdown signal stop in order — stop accepting, close
//! every WebSocket, stop every episode actor, flush the step writer, checkpoint and close SQLite.
//! `salm serve` and the integration tests both start the server through `Server::start`.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::Duration;

use metrics_exporter_prometheus::{Matcher, PrometheusBuilder, PrometheusHandle};
use tokio::sync::watch;
use tokio::task::JoinHandle;

use crate::api::{self, AppState, ws::FrameLimits};
use crate::config::Settings;
use crate::episode::{Registry, RegistryConfig, Replica, token_digest};
use crate::guidance::GuidanceParser;
use crate::guidance::offline::OfflineParser;
use crate::llm::config::LlmBackend;
use crate::llm::prompts::Prompts;
use crate::memory::demos::DemoBank;
use crate::memory::{DbLocation, MemoryError, StepWriter, Store, WriterSettings};
use crate::metric_names;
use crate::navigator::LanguageBlocks;

/// Demonstrations loaded into memory at start for T_H lookups.
const MAX_DEMONSTRATIONS: u32 = 20_000;
use crate::control::Method;
use crate::navigator::{self, NavigatorConfig};

#[derive(Debug, thiserror::Error)]
pub enum AppError {
    #[error("memory: {0}")]
    Memory(#[from] MemoryError),
    /// The database the `db` setting names cannot be opened (unreachable, refused, not migratable).
    #[error("setting `db` ({db}): {source}")]
    Db { db: DbLocation, source: MemoryError },
    #[error("cannot listen on {addr}: {source}")]
    Bind { addr: SocketAddr, source: std::io::Error },
    #[error("registering this replica in the database: {0}")]
    Lease(String),
    #[error("default method: {0}")]
    Method(String),
    #[error("default language backend `{0}` has no guidance parser")]
    Llm(String),
    #[error("language backend: {0}")]
    LlmConfig(#[from] crate::llm::config::LlmConfigError),
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
}

/// The guidance parsers every server has: the offline grammar, under `offline`.
pub fn default_parsers() -> BTreeMap<String, Arc<dyn GuidanceParser>> {
    let offline: Arc<dyn GuidanceParser> = Arc::new(OfflineParser::new());
    BTreeMap::from([("offline".to_string(), offline)])
}

/// The Prometheus recorder, installed once per process (metrics are process-global).
pub fn metrics_handle() -> PrometheusHandle {
    static HANDLE: OnceLock<PrometheusHandle> = OnceLock::new();
    HANDLE
        .get_or_init(|| {
            // Command latency buckets from 50 µs to 1 s: the target (p99 <= 5 ms) sits mid-range.
            let buckets =
                [0.00005, 0.0001, 0.00025, 0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 1.0];
            let builder = PrometheusBuilder::new()
                .set_buckets_for_metric(Matcher::Suffix("_seconds".to_string()), &buckets)
                .expect("bucket list is not empty");
            let recorder = builder.build_recorder();
            let handle = recorder.handle();
            // Another recorder (a test harness's) may already be installed; rendering then shows
            // only what this one saw, which is nothing, but the server still runs.
            if metrics::set_global_recorder(recorder).is_err() {
                tracing::warn!("a metrics recorder was already installed; /metrics will be empty");
            }
            metric_names::describe();
            handle
        })
        .clone()
}

/// How often the retention job looks for ended episodes past `retention_days`.
const RETENTION_EVERY: std::time::Duration = std::time::Duration::from_secs(3600);

/// A running server.
pub struct Server {
    pub addr: SocketAddr,
    trigger: watch::Sender<bool>,
    task: JoinHandle<()>,
    ready: Arc<AtomicBool>,
    drain: std::time::Duration,
}

impl Server {
    /// Opens memory, binds `settings.bind` and serves until `shutdown` is called (or the future
    /// from `wait` is dropped with the runtime).
    pub async fn start(
        settings: &Settings,
        parsers: BTreeMap<String, Arc<dyn GuidanceParser>>,
    ) -> Result<Server, AppError> {
        Self::start_with_llm(settings, parsers, &LlmBackend::Offline).await
    }

    /// As `start`, with the language blocks (guidance parser, LNM, LFM) of `backend` as the default;
    /// on `openai` the offline parser stays available to episodes that ask for it, and every LLM
    /// call is recorded in memory.
    pub async fn start_with_llm(
        settings: &Settings,
        mut parsers: BTreeMap<String, Arc<dyn GuidanceParser>>,
        backend: &LlmBackend,
    ) -> Result<Server, AppError> {
        settings.check()?;
        let store = Store::connect(&settings.db)
            .await
            .map_err(|source| AppError::Db { db: settings.db.clone(), source })?;
        let (writer, writer_task) = StepWriter::spawn(
            store.clone(),
            WriterSettings {
                queue: settings.step_queue,
                batch: settings.step_batch,
                commit_interval: Duration::from_millis(settings.step_commit_ms),
                flush_bound: settings.step_flush(),
            },
        );
        let (blocks, language) = language_blocks(settings, backend, &writer)?;
        parsers.entry(backend.name().to_string()).or_insert_with(|| blocks.parser.clone());
        let default_llm = backend.name().to_string();
        if !parsers.contains_key(&default_llm) {
            return Err(AppError::Llm(default_llm));
        }
        let (navigator, default_method) = navigation(settings, &store, blocks).await?;
        let listener = tokio::net::TcpListener::bind(settings.bind)
            .await
            .map_err(|source| AppError::Bind { addr: settings.bind, source })?;
        let addr = listener.local_addr().map_err(|source| AppError::Bind { addr: settings.bind, source })?;
        let replica = Arc::new(replica(settings, addr));
        // Registered before the first episode names it as its lease owner.
        replica.heartbeat(&store).await.map_err(|e| AppError::Lease(e.to_string()))?;
        let config =
            registry_config(settings, default_method, default_llm, navigator, language, replica.clone());
        let registry = Arc::new(Registry::new(store.clone(), writer.clone(), parsers, config));
        let heartbeat = registry.spawn_heartbeat();
        let (trigger, shutdown) = watch::channel(false);
        registry.spawn_idle_expiry(shutdown.clone());
        let ready = Arc::new(AtomicBool::new(true));
        let metrics = metrics_handle();
        let router =
            api::router(app_state(settings, registry.clone(), metrics.clone(), &shutdown, &ready), settings);
        let running = Running {
            listener,
            router,
            connection_limits: api::listener::ConnectionLimits {
                header_timeout: std::time::Duration::from_millis(settings.header_timeout_ms),
                max_connections: settings.max_connections,
            },
            registry,
            heartbeat,
            retention: spawn_retention(settings, &store),
            replica: replica.clone(),
            store,
            writer,
            writer_task,
            metrics,
            ready: ready.clone(),
        };
        let task = tokio::spawn(running.serve(shutdown));
        tracing::info!(%addr, replica = %replica.id, "listening");
        let drain = std::time::Duration::from_millis(settings.shutdown_drain_ms);
        Ok(Server { addr, trigger, task, ready, drain })
    }

    /// Begins graceful shutdown and waits until storage is flushed and closed.
    pub async fn shutdown(self) {
        let _ = self.trigger.send(true);
        let _ = self.task.await;
    }

    /// Drains, then shuts down gracefully: `/readyz` answers 503 for `shutdown_drain_ms` while
    /// every other route (WebSockets included) is still served, then the listener closes.
    pub async fn drain_then_shutdown(self) {
        self.ready.store(false, Ordering::Relaxed);
        tracing::info!(drain_ms = self.drain.as_millis() as u64, "draining: /readyz answers 503");
        tokio::time::sleep(self.drain).await;
        self.shutdown().await;
    }

    /// Serves until SIGINT or SIGTERM, then drains and shuts down gracefully.
    pub async fn run_until_signal(self) {
        wait_for_signal().await;
        tracing::info!("signal received; shutting down");
        self.drain_then_shutdown().await;
    }
}

/// The language blocks of `backend` (the default), and every backend's an episode may ask for: the
/// offline blocks are always there, whatever the default.
fn language_blocks(
    settings: &Settings,
    backend: &LlmBackend,
    writer: &StepWriter,
) -> Result<(LanguageBlocks, BTreeMap<String, LanguageBlocks>), AppError> {
    let prompts = Arc::new(Prompts::embedded());
    let blocks =
        LanguageBlocks::new(backend, prompts.clone(), Arc::new(writer.clone()), settings.time_step_s)?;
    let mut language = BTreeMap::from([(backend.name().to_string(), blocks.clone())]);
    if backend.name() != "offline" {
        let offline = LanguageBlocks::new(
            &LlmBackend::Offline,
            prompts,
            Arc::new(writer.clone()),
            settings.time_step_s,
        )?;
        language.insert("offline".to_string(), offline);
    }
    Ok((blocks, language))
}

/// The navigators' configuration (models loaded, demonstrations read) and the default method: SALM
/// itself when its model loaded; otherwise the best method that needs no model and still honours
/// the preferences (the paper's `orca` takes only the goal).
async fn navigation(
    settings: &Settings,
    store: &Store,
    blocks: LanguageBlocks,
) -> Result<(NavigatorConfig, Method), AppError> {
    let mut nav_cfg = NavigatorConfig {
        time_step: settings.time_step_s,
        mode: settings.default_mode,
        language: Some(blocks),
        demos: Some(Arc::new(DemoBank::new(store.demonstrations(MAX_DEMONSTRATIONS).await?))),
        ..NavigatorConfig::default()
    };
    let paths = navigator::ModelPaths {
        rlnm: &settings.rlnm_model,
        navistar: &settings.navistar_model,
        cadrl: &settings.cadrl_model,
        srnn: &settings.srnn_model,
        library: settings.ort_library.as_deref(),
        batch_wait: std::time::Duration::from_micros(settings.rlnm_batch_wait_us),
    };
    for problem in navigator::load_models(&Method::ALL, paths, &mut nav_cfg) {
        tracing::warn!("{problem}; the methods that need this model are unavailable");
    }
    let default_method = match &settings.default_method {
        Some(m) => *m,
        None if nav_cfg.rlnm.is_some() => Method::Salm,
        None => {
            tracing::warn!("no RLNM model: episodes default to `orca-social` instead of `salm`");
            Method::OrcaSocial
        }
    };
    navigator::build(default_method, &nav_cfg).map_err(|e| AppError::Method(e.to_string()))?;
    Ok((nav_cfg, default_method))
}

/// This process as a replica, reachable at `replica_url` or, unsaid, at the address it listens on
/// (unless that is unspecified); handovers go over the API.
fn replica(settings: &Settings, addr: SocketAddr) -> Replica {
    let url = settings
        .replica_url
        .clone()
        .or_else(|| (!addr.ip().is_unspecified()).then(|| format!("http://{addr}")));
    let lease = std::time::Duration::from_millis(settings.lease_ms);
    Replica::new(url, lease, Arc::new(api::handover::HttpHandover::new()))
}

/// The registry's limits and defaults from the settings, with what was built at start.
fn registry_config(
    settings: &Settings,
    default_method: Method,
    default_llm: String,
    navigator: NavigatorConfig,
    language: BTreeMap<String, LanguageBlocks>,
    replica: Arc<Replica>,
) -> RegistryConfig {
    RegistryConfig {
        default_method,
        default_mode: settings.default_mode,
        default_llm,
        max_active: settings.max_active_episodes,
        max_text_chars: settings.max_feedback_chars,
        outbox_capacity: settings.ws_outbox,
        feedback_queue: settings.feedback_queue,
        max_watchers: settings.max_watchers_per_episode,
        command_valid_for_s: settings.command_valid_for_s,
        feedback_rate: crate::episode::Rate {
            per_minute: settings.feedback_per_minute,
            burst: settings.feedback_burst,
        },
        client_limits: crate::episode::ClientLimits {
            max_active: settings.max_episodes_per_client,
            per_minute: settings.creations_per_minute_per_client,
        },
        idle_after: (settings.episode_idle_s > 0)
            .then(|| std::time::Duration::from_secs(settings.episode_idle_s)),
        navigator,
        language,
        replica,
    }
}

/// What the API's handlers share.
fn app_state(
    settings: &Settings,
    registry: Arc<Registry>,
    metrics: PrometheusHandle,
    shutdown: &watch::Receiver<bool>,
    ready: &Arc<AtomicBool>,
) -> AppState {
    AppState {
        registry,
        metrics,
        frame_limits: FrameLimits {
            max_bytes: settings.ws_max_frame_bytes,
            max_humans: settings.max_humans,
            max_text_chars: settings.max_feedback_chars,
            frames_per_s: settings.ws_frames_per_s,
            watch_send_timeout: std::time::Duration::from_millis(settings.watch_send_timeout_ms),
        },
        public_url: settings.public_url.clone(),
        admin_token_sha256: settings.admin_token.as_ref().map(|t| token_digest(&t.0)),
        create_token_sha256: settings.create_token.as_ref().map(|t| token_digest(&t.0)),
        shutdown: shutdown.clone(),
        ready: ready.clone(),
    }
}

/// The retention job, when `retention_days` is set: every `RETENTION_EVERY` it deletes the episodes
/// that ended longer ago.
fn spawn_retention(settings: &Settings, store: &Store) -> Option<JoinHandle<()>> {
    (settings.retention_days > 0).then(|| {
        let store = store.clone();
        let keep_ms = i64::from(settings.retention_days) * 86_400_000;
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(RETENTION_EVERY);
            loop {
                tick.tick().await;
                match store.delete_ended_before(crate::memory::now_ms() - keep_ms).await {
                    Ok(0) => {}
                    Ok(n) => {
                        metrics::counter!(metric_names::EPISODES_DELETED).increment(n);
                        tracing::info!(episodes = n, "retention: deleted ended episodes");
                    }
                    Err(e) => tracing::warn!(error = %e, "retention pass failed; the next one retries"),
                }
            }
        })
    })
}

/// A started server's parts, served until the shutdown signal and then taken apart in order.
struct Running {
    listener: tokio::net::TcpListener,
    router: axum::Router,
    connection_limits: api::listener::ConnectionLimits,
    registry: Arc<Registry>,
    heartbeat: JoinHandle<()>,
    retention: Option<JoinHandle<()>>,
    replica: Arc<Replica>,
    store: Store,
    writer: StepWriter,
    writer_task: JoinHandle<()>,
    metrics: PrometheusHandle,
    ready: Arc<AtomicBool>,
}

impl Running {
    /// Serves until `stop` turns true; then stops accepting, stops every episode (each gives its
    /// lease up), retires this replica's row, flushes the step writer and closes the store.
    async fn serve(self, mut stop: watch::Receiver<bool>) {
        // Histograms and summaries age out only when upkeep runs; without an HTTP listener
        // nothing else runs it.
        let upkeep_handle = self.metrics.clone();
        let upkeep = tokio::spawn(async move {
            let mut tick = tokio::time::interval(std::time::Duration::from_secs(5));
            loop {
                tick.tick().await;
                upkeep_handle.run_upkeep();
            }
        });
        let ready = self.ready.clone();
        let signal = async move {
            let _ = stop.wait_for(|s| *s).await;
            ready.store(false, Ordering::Relaxed);
        };
        api::listener::serve(self.listener, self.router, self.connection_limits, signal).await;
        if let Some(job) = self.retention {
            job.abort();
        }
        self.registry.shutdown().await;
        // Every actor has given its lease up; the row goes, with any long-dead replica's.
        self.heartbeat.abort();
        let day_ago = crate::memory::now_ms() - 86_400_000;
        if let Err(e) = self.store.retire_replica(&self.replica.id, day_ago).await {
            tracing::warn!(error = %e, "could not remove this replica's row; it expires by itself");
        }
        if let Err(e) = self.writer.close().await {
            tracing::warn!(error = %e, "step writer was already closed");
        }
        let _ = self.writer_task.await;
        self.store.close().await;
        upkeep.abort();
        tracing::info!("shut down cleanly");
    }
}

/// Waits for SIGINT (Ctrl-C) or SIGTERM.
pub async fn wait_for_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {},
        _ = term => {},
    }
}
