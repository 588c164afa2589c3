//! The registry: which episodes are running, and the only place episodes are created, revived and
//! ended. Its map is touched when a request or connection first finds its episode, never per
//! observation. After a restart, or on another replica sharing the database, an active episode is
//! revived from memory on first use, with its latest guidance and its step numbering continuing,
//! once this replica holds its lease (`lease`).

use std::collections::{BTreeMap, HashMap};
use std::net::IpAddr;
use std::sync::{Arc, RwLock};

use crowdsim::guidance::{GOAL_COORD_RANGE, GuidanceError};
use crowdsim::{Guidance, Point};
use sha2::{Digest, Sha256};
use tokio::task::JoinHandle;

use super::actor::{ActorInit, Bucket, EpisodeMeta, StopReason, spawn};
use super::feedback::{Sentence, interpret};
use super::lease::Replica;
use super::protections::Guards;
use super::{CreateEpisode, EpisodeError, EpisodeHandle, EpisodeView, MemoryCursor, MemoryPage, Watcher};
use crate::control::{Method, Mode, Navigator};
use crate::guidance::GuidanceParser;
use crate::memory::{Channel, EpisodeRow, EpisodeStatus, NewEpisode, StepWriter, Store, now_ms};
use crate::metric_names;
use crate::navigator::LanguageBlocks;
use crate::navigator::{self, NavigatorConfig};
use crate::recording::{self, EpisodeMemory, RecordingError};

/// Most landmarks one episode may name, and the longest name.
const MAX_LANDMARKS: usize = 256;
const MAX_LANDMARK_NAME: usize = 64;

#[derive(Debug, Clone)]
pub struct RegistryConfig {
    pub default_method: Method,
    pub default_mode: Mode,
    pub default_llm: String,
    pub max_active: usize,
    pub max_text_chars: usize,
    pub outbox_capacity: usize,
    pub feedback_queue: usize,
    pub feedback_rate: super::Rate,
    /// Most viewers of one episode's watch stream at once.
    pub max_watchers: usize,
    /// Every command's lifetime, seconds (`valid_for_s`).
    pub command_valid_for_s: f64,
    pub client_limits: ClientLimits,
    /// Episodes idle this long (no socket, no call) are ended; `None` never.
    pub idle_after: Option<std::time::Duration>,
    pub navigator: NavigatorConfig,
    /// The language blocks of each backend an episode may choose (`llm`), for its navigator; a
    /// backend missing here uses `navigator.language`.
    pub language: BTreeMap<String, LanguageBlocks>,
    /// This process among the replicas sharing the database.
    pub replica: Arc<Replica>,
}

/// What one client address may do: hold `max_active` episodes and create `per_minute` (`0`: no
/// limit).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClientLimits {
    pub max_active: usize,
    pub per_minute: u32,
}

/// An episode found by id.
pub enum Lookup {
    Active(Arc<EpisodeHandle>),
    Ended(Box<EpisodeRow>),
}

/// What a caller's token opens of one episode. A token that opens nothing is told the episode does
/// not exist (404), as for an unknown id, so a guessed id learns nothing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    Granted,
    /// The episode's watch token, on a call that steers it (403).
    ReadOnly,
    Denied,
}

impl Access {
    fn check(self, id: &str) -> Result<(), EpisodeError> {
        match self {
            Access::Granted => Ok(()),
            Access::ReadOnly => Err(EpisodeError::Forbidden),
            Access::Denied => Err(EpisodeError::NotFound(id.to_string())),
        }
    }
}

/// What opens an episode, as digests: its control token, and its read-only watch token (none for
/// an episode stored before there were watch tokens).
#[derive(Debug, Clone, Copy)]
pub struct Keys<'a> {
    pub token_sha256: &'a str,
    pub watch_token_sha256: Option<&'a str>,
}

impl<'a> Keys<'a> {
    fn of_meta(m: &'a EpisodeMeta) -> Keys<'a> {
        Keys { token_sha256: &m.token_sha256, watch_token_sha256: m.watch_token_sha256.as_deref() }
    }

    fn of_row(r: &'a EpisodeRow) -> Keys<'a> {
        Keys { token_sha256: &r.token_sha256, watch_token_sha256: r.watch_token_sha256.as_deref() }
    }
}

/// What `create` hands back; the token is shown this once and stored only as a digest.
#[derive(Debug, Clone)]
pub struct Created {
    pub id: String,
    pub token: String,
    /// Opens the episode's read-only views (its watch stream, memory and state), nothing else.
    pub watch_token: String,
    pub guidance: Guidance,
    pub method: Method,
    pub mode: Mode,
    pub llm: String,
    pub kinematics: crowdsim::Kinematics,
    /// What the opening request was understood as, when there was one.
    pub understood: Option<String>,
}

pub struct Registry {
    episodes: RwLock<HashMap<String, Arc<EpisodeHandle>>>,
    /// Episodes whose actor is stopping here, until it has stopped, stored its protections and
    /// given its lease up: a call that finds one waits for that, then looks again, so an episode
    /// never runs twice and the next actor starts from everything the last one stored.
    settling: Arc<std::sync::Mutex<HashMap<String, tokio::sync::watch::Receiver<bool>>>>,
    stopping: std::sync::Mutex<Vec<JoinHandle<()>>>,
    store: Store,
    writer: StepWriter,
    parsers: BTreeMap<String, Arc<dyn GuidanceParser>>,
    cfg: RegistryConfig,
    /// Each client address's creation rate.
    creations: std::sync::Mutex<HashMap<IpAddr, Bucket>>,
}

/// SHA-256 (hex) of a bearer token, as stored.
pub fn token_digest(token: &str) -> String {
    Sha256::digest(token.as_bytes()).iter().map(|b| format!("{b:02x}")).collect()
}

impl Registry {
    /// `parsers` maps each language backend name (`offline`, ...) to its guidance parser.
    pub fn new(
        store: Store,
        writer: StepWriter,
        parsers: BTreeMap<String, Arc<dyn GuidanceParser>>,
        cfg: RegistryConfig,
    ) -> Registry {
        Registry {
            episodes: RwLock::new(HashMap::new()),
            settling: Arc::default(),
            stopping: std::sync::Mutex::new(Vec::new()),
            store,
            writer,
            parsers,
            creations: std::sync::Mutex::new(HashMap::new()),
            cfg,
        }
    }

    /// One page of an episode's memory: up to `limit` guidance versions, feedback sentences and
    /// steps after `at`. Read-your-writes: steps the writer still holds are committed first. The
    /// caller has been checked with `check_access`.
    pub async fn memory_page(
        &self,
        id: &str,
        at: MemoryCursor,
        limit: u32,
    ) -> Result<MemoryPage, EpisodeError> {
        self.writer.flush().await?;
        let steps = self.store.steps(id, at.steps_after, limit).await?;
        let guidance_versions = self.store.guidance_versions_after(id, at.versions_after, limit).await?;
        let feedback = self.store.feedback_after(id, at.feedback_after, limit).await?;
        fn next<T, K>(rows: &[T], limit: u32, key: impl Fn(&T) -> K) -> Option<K> {
            (rows.len() as u32 == limit).then(|| rows.last().map(key)).flatten()
        }
        Ok(MemoryPage {
            episode_id: id.to_string(),
            next_after: next(&steps, limit, |s| s.seq),
            next_versions_after: next(&guidance_versions, limit, |v| v.version),
            next_feedback_after: next(&feedback, limit, |f| f.id),
            guidance_versions,
            feedback,
            steps,
        })
    }

    /// The episode's recording, an MCAP file of everything its memory holds
    /// (`crate::recording`). Read-your-writes, like `memory_page`; the caller has been checked with
    /// `check_access`.
    pub async fn recording(&self, id: &str) -> Result<Vec<u8>, EpisodeError> {
        self.writer.flush().await?;
        let memory = EpisodeMemory::read(&self.store, id)
            .await?
            .ok_or_else(|| EpisodeError::NotFound(id.to_string()))?;
        recording::write(&memory).map_err(|e| match e {
            RecordingError::Memory(e) => EpisodeError::Store(e),
            other => EpisodeError::Recording(other.to_string()),
        })
    }

    /// The latest `limit` episodes, newest first, live or ended.
    pub async fn episodes(&self, limit: u32) -> Result<Vec<EpisodeRow>, EpisodeError> {
        Ok(self.store.episodes(limit).await?)
    }

    /// The secret digest of live replica `replica` of this database (`Replica::credentials`).
    pub async fn replica_secret(&self, replica: &str) -> Result<Option<String>, EpisodeError> {
        Ok(self.store.replica_secret(replica, now_ms()).await?)
    }

    /// Whether storage answers (readiness).
    pub async fn storage_ready(&self) -> Result<(), EpisodeError> {
        Ok(self.store.ping().await?)
    }

    pub fn active_count(&self) -> usize {
        self.read().len()
    }

    /// Creates an episode for `client` (its address, when known), within the server's and the
    /// client's limits.
    pub async fn create(&self, req: CreateEpisode, client: Option<IpAddr>) -> Result<Created, EpisodeError> {
        if self.active_count() >= self.cfg.max_active {
            return Err(EpisodeError::Busy(format!(
                "{} episodes are active; end one first",
                self.cfg.max_active
            )));
        }
        if let Some(ip) = client {
            self.admit_client(ip)?;
        }
        let landmarks = req.landmarks.unwrap_or_default();
        check_landmarks(&landmarks)?;
        if let Some(text) = &req.request {
            self.check_text("`request`", text)?;
        }
        let method = match &req.method {
            Some(name) => name.parse::<Method>().map_err(|e| EpisodeError::UnknownMethod(e.to_string()))?,
            None => self.cfg.default_method,
        };
        let mode = req.mode.unwrap_or(self.cfg.default_mode);
        let llm = req.llm.unwrap_or_else(|| self.cfg.default_llm.clone());
        let kinematics = req.kinematics.unwrap_or_default();
        kinematics
            .validate()
            .map_err(|(field, message)| EpisodeError::Invalid(format!("kinematics.{field} {message}")))?;
        let parser = self.parser(&llm)?;
        let navigator = navigator::build(method, &self.navigator_config(mode, &llm, kinematics))
            .map_err(|e| EpisodeError::UnknownMethod(e.to_string()))?;
        let prefs = req.preferences.unwrap_or_default();
        let defaults = Guidance::default_for(req.task);
        let guidance = Guidance::new(
            req.task,
            req.goal,
            req.user_id,
            prefs.social_distance_m.unwrap_or(defaults.social_distance_m),
            prefs.max_speed.unwrap_or(defaults.max_speed),
            prefs.norm.unwrap_or(defaults.norm),
            prefs.follow_distance_m.unwrap_or(defaults.follow_distance_m),
        )
        .map_err(invalid_guidance)?;

        let id = uuid::Uuid::new_v4().to_string();
        let token = new_token();
        let token_sha256 = token_digest(&token);
        let watch_token = new_token();
        let watch_token_sha256 = token_digest(&watch_token);
        let created_at_ms = now_ms();
        self.store
            .create_episode(
                &NewEpisode {
                    id: &id,
                    token_sha256: &token_sha256,
                    task: req.task,
                    method,
                    mode,
                    llm: &llm,
                    landmarks: &landmarks,
                    kinematics,
                    created_at_ms,
                    lease_owner: &self.cfg.replica.id,
                    client_addr: client,
                    watch_token_sha256: &watch_token_sha256,
                },
                &guidance,
            )
            .await?;
        let mut history = vec![guidance];
        let mut understood = None;
        if let Some(text) = &req.request {
            let sentence = Sentence {
                episode_id: &id,
                text,
                channel: Channel::Request,
                history: &history,
                landmarks: &landmarks,
                observation: None,
            };
            let done = interpret(parser.as_ref(), &self.store, sentence).await?;
            if !done.changed.is_empty() {
                history.push(done.guidance);
            }
            understood = Some(done.understood);
        }
        let current = history.last().cloned().expect("history starts with version 1");
        let meta = EpisodeMeta {
            id: Arc::from(id.as_str()),
            token_sha256,
            watch_token_sha256: Some(watch_token_sha256),
            task: req.task,
            method,
            mode,
            llm: llm.clone(),
            landmarks: Arc::new(landmarks),
            kinematics,
            created_at_ms,
            client,
        };
        let fresh = (Guards::new(self.cfg.feedback_rate), super::Counters::default());
        let handle = spawn(self.actor_init(meta, history, navigator, parser, 0, fresh));
        self.write().insert(id.clone(), handle);
        metrics::gauge!(metric_names::EPISODES_ACTIVE).set(self.active_count() as f64);
        tracing::info!(episode = %id, method = %method, mode = mode.as_str(), "episode created");
        Ok(Created { id, token, watch_token, guidance: current, method, mode, llm, kinematics, understood })
    }

    /// The running episode `id`, reviving it from memory if the server restarted since.
    /// Whether `may` accepts episode `id`'s token digest, without reviving it (for reads of its
    /// memory).
    pub async fn check_access(&self, id: &str, may: impl Fn(Keys) -> Access) -> Result<(), EpisodeError> {
        let active = self.read().get(id).map(|h| may(Keys::of_meta(&h.meta)));
        let access = match active {
            Some(access) => access,
            None => {
                let row =
                    self.store.episode(id).await?.ok_or_else(|| EpisodeError::NotFound(id.to_string()))?;
                may(Keys::of_row(&row))
            }
        };
        access.check(id)
    }

    /// The episode `id`, when `may` accepts its token digest (the caller's authorisation). An
    /// active episode that is not in memory (after a restart) is revived, but only for a caller
    /// who may use it and only within `max_active` like a new one.
    pub async fn lookup(&self, id: &str, may: impl Fn(Keys) -> Access) -> Result<Lookup, EpisodeError> {
        loop {
            let active = self.read().get(id).cloned();
            if let Some(h) = active {
                may(Keys::of_meta(&h.meta)).check(id)?;
                h.touch();
                return Ok(Lookup::Active(h));
            }
            // Stopping here: once it has, it may be running again (another call revived it), or
            // it is revived below from what it stored.
            if !self.settled(id).await {
                break;
            }
        }
        let row = self.store.episode(id).await?.ok_or_else(|| EpisodeError::NotFound(id.to_string()))?;
        may(Keys::of_row(&row)).check(id)?;
        if row.status == EpisodeStatus::Ended {
            return Ok(Lookup::Ended(Box::new(row)));
        }
        if self.active_count() >= self.cfg.max_active {
            return Err(EpisodeError::Busy(format!(
                "{} episodes are active; episode `{id}` cannot be resumed until one ends",
                self.cfg.max_active
            )));
        }
        // Everything below is read once the lease is this replica's: the previous owner has
        // stopped (or died), so what it stored is all there is.
        match self.cfg.replica.take(&self.store, id).await {
            Ok(()) => {}
            // Ended while this replica waited for its lease.
            Err(EpisodeError::Ended(_)) => {
                let row =
                    self.store.episode(id).await?.ok_or_else(|| EpisodeError::NotFound(id.to_string()))?;
                return Ok(Lookup::Ended(Box::new(row)));
            }
            Err(e) => return Err(e),
        }
        let history: Vec<Guidance> =
            self.store.guidance_versions(id).await?.into_iter().map(|v| v.guidance).collect();
        if history.is_empty() {
            return Err(EpisodeError::Invalid(format!("episode `{id}` has no stored guidance")));
        }
        // Never a number a robot may already have seen: past the stored steps and past every number
        // reserved before a crash.
        let stored = self.store.last_seq(id).await?.map_or(0, |s| s + 1);
        let next_seq = stored.max(self.store.seq_reserved(id).await?);
        let protections = Guards::resume(
            self.cfg.feedback_rate,
            row.protections.as_deref(),
            self.store.last_step_t(id).await?,
        );
        let navigator =
            navigator::build(row.method, &self.navigator_config(row.mode, &row.llm, row.kinematics))
                .map_err(|e| EpisodeError::UnknownMethod(e.to_string()))?;
        let parser = self.parser(&row.llm)?;
        let meta = EpisodeMeta {
            id: Arc::from(row.id.as_str()),
            token_sha256: row.token_sha256,
            watch_token_sha256: row.watch_token_sha256,
            task: row.task,
            method: row.method,
            mode: row.mode,
            llm: row.llm,
            landmarks: Arc::new(row.landmarks),
            kinematics: row.kinematics,
            created_at_ms: row.created_at_ms,
            client: row.client_addr,
        };
        let init = self.actor_init(meta, history, navigator, parser, next_seq, protections);
        let handle = {
            let mut map = self.write();
            // Another request may have revived it while this one read the database.
            map.entry(id.to_string()).or_insert_with(|| spawn(init)).clone()
        };
        metrics::gauge!(metric_names::EPISODES_ACTIVE).set(self.active_count() as f64);
        tracing::info!(episode = %id, next_seq, "episode revived from memory");
        Ok(Lookup::Active(handle))
    }

    pub async fn view(&self, found: &Lookup) -> Result<EpisodeView, EpisodeError> {
        match found {
            Lookup::Active(h) => {
                let snap = h.snapshot().await?;
                let m = &h.meta;
                Ok(EpisodeView {
                    id: m.id.to_string(),
                    status: EpisodeStatus::Active,
                    task: m.task,
                    method: m.method,
                    mode: m.mode,
                    llm: m.llm.clone(),
                    landmarks: (*m.landmarks).clone(),
                    kinematics: m.kinematics,
                    created_at_ms: m.created_at_ms,
                    ended_at_ms: None,
                    guidance: snap.guidance,
                    counters: Some(h.counters.view()),
                    connected: snap.connected,
                    last_command: snap.last_command,
                    trace: snap.trace,
                })
            }
            Lookup::Ended(row) => {
                let versions = self.store.guidance_versions(&row.id).await?;
                let guidance = versions.into_iter().next_back().map(|v| v.guidance).ok_or_else(|| {
                    EpisodeError::Invalid(format!("episode `{}` has no stored guidance", row.id))
                })?;
                Ok(EpisodeView {
                    id: row.id.clone(),
                    status: EpisodeStatus::Ended,
                    task: row.task,
                    method: row.method,
                    mode: row.mode,
                    llm: row.llm.clone(),
                    landmarks: row.landmarks.clone(),
                    kinematics: row.kinematics,
                    created_at_ms: row.created_at_ms,
                    ended_at_ms: row.ended_at_ms,
                    guidance,
                    counters: None,
                    connected: false,
                    last_command: None,
                    trace: None,
                })
            }
        }
    }

    /// A new viewer of an active episode's events, and the episode as it stands once subscribed
    /// (so nothing after the view is missed). Refused as busy at `max_watchers`.
    pub async fn watch(&self, found: &Lookup) -> Result<(EpisodeView, Watcher), EpisodeError> {
        let handle = match found {
            Lookup::Ended(row) => return Err(EpisodeError::Ended(row.id.clone())),
            Lookup::Active(h) => h,
        };
        let (watcher, watching) =
            handle.subscribe().ok_or_else(|| EpisodeError::Ended(handle.meta.id.to_string()))?;
        if watching > self.cfg.max_watchers {
            return Err(EpisodeError::Busy(format!(
                "episode `{}` has {} viewers, the most it takes",
                handle.meta.id, self.cfg.max_watchers
            )));
        }
        Ok((self.view(found).await?, watcher))
    }

    /// Ends an episode: stored as ended before this returns; its actor finishes the feedback in
    /// flight and stops in the background (its WebSocket is closed).
    pub async fn end(&self, found: Lookup) -> Result<EpisodeView, EpisodeError> {
        let handle = match found {
            Lookup::Ended(row) => return Err(EpisodeError::Ended(row.id)),
            Lookup::Active(h) => h,
        };
        let id = handle.meta.id.to_string();
        if !self.store.end_episode(&id, now_ms()).await? {
            return Err(EpisodeError::Ended(id));
        }
        // Not running here any more (released or taken over meanwhile): the actor that runs it
        // elsewhere learns the end at its next lease check.
        if let Some(stopping) = self.begin_stop(&id, StopReason::Ended) {
            self.stopping.lock().unwrap_or_else(|e| e.into_inner()).push(stopping);
        }
        tracing::info!(episode = %id, "episode ended");
        let row = self.store.episode(&id).await?.ok_or_else(|| EpisodeError::NotFound(id.clone()))?;
        self.view(&Lookup::Ended(Box::new(row))).await
    }

    /// Ends every episode idle for `idle_after` (no socket open and no call); returns how many. The
    /// server runs this periodically (`spawn_idle_expiry`).
    pub async fn expire_idle(&self) -> usize {
        let Some(limit) = self.cfg.idle_after else { return 0 };
        let now = now_ms();
        let idle: Vec<Arc<EpisodeHandle>> = self
            .read()
            .values()
            .filter(|h| h.idle_ms(now).is_some_and(|ms| ms >= limit.as_millis() as i64))
            .cloned()
            .collect();
        let mut ended = 0;
        for h in idle {
            let id = h.meta.id.to_string();
            match self.end(Lookup::Active(h)).await {
                Ok(_) => {
                    ended += 1;
                    metrics::counter!(metric_names::EPISODES_EXPIRED).increment(1);
                    tracing::info!(episode = %id, "idle episode ended");
                }
                Err(e) => tracing::warn!(episode = %id, error = %e, "could not end an idle episode"),
            }
        }
        ended
    }

    /// Runs `expire_idle` every quarter of `idle_after` (at most every 30 s) until `stop` fires.
    pub fn spawn_idle_expiry(self: &Arc<Self>, mut stop: tokio::sync::watch::Receiver<bool>) {
        let Some(limit) = self.cfg.idle_after else { return };
        let period =
            (limit / 4).clamp(std::time::Duration::from_millis(50), std::time::Duration::from_secs(30));
        let registry = self.clone();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(period);
            loop {
                tokio::select! {
                    _ = tick.tick() => { registry.expire_idle().await; }
                    _ = async { drop(stop.wait_for(|s| *s).await) } => break,
                }
            }
        });
    }

    /// Stops episode `id` here and gives its lease up, for another replica that got a call for it
    /// (a robot connected here is told to reconnect); answered once the actor has stopped, stored
    /// its protections and freed the lease. Returns whether it was running here. The caller is a
    /// replica (or the admin), checked by the API.
    pub async fn release(&self, id: &str) -> Result<bool, EpisodeError> {
        match self.begin_stop(id, StopReason::Moved) {
            Some(stopping) => {
                let _ = stopping.await;
                tracing::info!(episode = %id, "episode handed over to another replica");
                Ok(true)
            }
            None => {
                // Stopping already (ended, or released by another call): answered once it has.
                self.settled(id).await;
                self.store.episode(id).await?.ok_or_else(|| EpisodeError::NotFound(id.to_string()))?;
                Ok(false)
            }
        }
    }

    /// Takes episode `id` out of the running ones and stops its actor (`why`) in a task, which it
    /// returns; until the actor has stopped, calls for the episode wait (`settled`). `None` when it
    /// is not running here.
    fn begin_stop(&self, id: &str, why: StopReason) -> Option<JoinHandle<()>> {
        let (done, settled) = tokio::sync::watch::channel(false);
        let handle = {
            let mut running = self.write();
            let handle = running.remove(id)?;
            // Before the running map is unlocked: a lookup that misses the episode there finds it
            // here.
            self.settling.lock().unwrap_or_else(|e| e.into_inner()).insert(id.to_string(), settled.clone());
            handle
        };
        metrics::gauge!(metric_names::EPISODES_ACTIVE).set(self.active_count() as f64);
        let settling = self.settling.clone();
        let id = id.to_string();
        Some(tokio::spawn(async move {
            handle.stop(why).await;
            let mut map = settling.lock().unwrap_or_else(|e| e.into_inner());
            if map.get(&id).is_some_and(|rx| rx.same_channel(&settled)) {
                map.remove(&id);
            }
            drop(map);
            let _ = done.send(true);
        }))
    }

    /// Waits while episode `id`'s actor here is stopping; returns whether it was.
    async fn settled(&self, id: &str) -> bool {
        let settling = self.settling.lock().unwrap_or_else(|e| e.into_inner()).get(id).cloned();
        match settling {
            Some(mut rx) => {
                // An error means the stopping task is gone (runtime shutdown): nothing to wait for.
                let _ = rx.wait_for(|done| *done).await;
                true
            }
            None => false,
        }
    }

    /// Renews this replica's lease every `Replica::renew_every` until aborted (the server aborts it
    /// after `shutdown`, so episodes stay this replica's until their actors have stopped), and
    /// after each renewal stops the episodes another replica took meanwhile.
    pub fn spawn_heartbeat(self: &Arc<Self>) -> JoinHandle<()> {
        let registry = self.clone();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(registry.cfg.replica.renew_every());
            tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            loop {
                tick.tick().await;
                match registry.cfg.replica.heartbeat(&registry.store).await {
                    Ok(()) => drop(registry.give_up_taken().await),
                    Err(e) => {
                        metrics::counter!(metric_names::LEASE_RENEWALS_FAILED).increment(1);
                        tracing::warn!(error = %e, "renewing this replica's lease failed; retrying");
                    }
                }
            }
        })
    }

    /// Stops the episodes running here whose lease another replica holds now (it found this
    /// replica's row expired: cut off, or a clock behind); their robots are told to reconnect.
    /// Returns how many. One read of the held list when nothing was taken.
    pub async fn give_up_taken(&self) -> usize {
        let held: std::collections::HashSet<String> = match self.store.leased_by(&self.cfg.replica.id).await {
            Ok(ids) => ids.into_iter().collect(),
            Err(e) => {
                tracing::warn!(error = %e, "could not read which episodes this replica holds");
                return 0;
            }
        };
        let candidates: Vec<String> = self.read().keys().filter(|id| !held.contains(*id)).cloned().collect();
        let mut taken = Vec::new();
        for id in candidates {
            // Created or revived here after the list was read: still this replica's.
            match self.store.lease_holder(&id).await {
                Ok(Some(h)) if h.replica == self.cfg.replica.id => continue,
                Ok(_) => {}
                Err(e) => {
                    tracing::warn!(episode = %id, error = %e, "could not read the episode's lease");
                    continue;
                }
            }
            if let Some(stopping) = self.begin_stop(&id, StopReason::Moved) {
                tracing::warn!(episode = %id, "another replica took the episode over; stopping it here");
                metrics::counter!(metric_names::EPISODES_MOVED).increment(1);
                taken.push(stopping);
            }
        }
        let n = taken.len();
        self.stopping.lock().unwrap_or_else(|e| e.into_inner()).extend(taken);
        n
    }

    /// Stops every actor (graceful shutdown). Episodes stay active in memory, so a restarted server
    /// revives them.
    pub async fn shutdown(&self) {
        let handles: Vec<_> = self.write().drain().map(|(_, h)| h).collect();
        for h in &handles {
            h.stop(StopReason::Shutdown).await;
        }
        let stopping: Vec<_> = self.stopping.lock().unwrap_or_else(|e| e.into_inner()).drain(..).collect();
        for task in stopping {
            let _ = task.await;
        }
        metrics::gauge!(metric_names::EPISODES_ACTIVE).set(0.0);
    }

    /// A client's active episodes and creation rate, against `ClientLimits`.
    fn admit_client(&self, ip: IpAddr) -> Result<(), EpisodeError> {
        let limits = self.cfg.client_limits;
        if limits.max_active > 0 {
            let held = self.read().values().filter(|h| h.meta.client == Some(ip)).count();
            if held >= limits.max_active {
                return Err(EpisodeError::ClientLimit(format!(
                    "{ip} holds {held} active episodes, the most one client may; end one first"
                )));
            }
        }
        if limits.per_minute > 0 {
            let mut buckets = self.creations.lock().unwrap_or_else(|e| e.into_inner());
            if buckets.len() > 10_000 {
                // Forget the quiet clients rather than grow without bound.
                buckets.retain(|_, b| !b.is_full());
            }
            let rate = super::Rate { per_minute: limits.per_minute, burst: limits.per_minute };
            buckets.entry(ip).or_insert_with(|| Bucket::new(rate)).take()?;
        }
        Ok(())
    }

    /// `check_sentence` under this server's `max_feedback_chars`; `field` names the text in errors.
    pub fn check_text(&self, field: &str, text: &str) -> Result<(), EpisodeError> {
        Ok(crate::guidance::check_sentence(field, text, self.cfg.max_text_chars)?)
    }

    /// The navigator settings for an episode in `mode` on language backend `llm`, for a robot of
    /// `kinematics`.
    fn navigator_config(
        &self,
        mode: Mode,
        llm: &str,
        kinematics: crowdsim::Kinematics,
    ) -> navigator::NavigatorConfig {
        let language = self.cfg.language.get(llm).cloned().or_else(|| self.cfg.navigator.language.clone());
        navigator::NavigatorConfig { mode, language, kinematics, ..self.cfg.navigator.clone() }
    }

    fn parser(&self, llm: &str) -> Result<Arc<dyn GuidanceParser>, EpisodeError> {
        self.parsers.get(llm).cloned().ok_or_else(|| EpisodeError::UnknownLlm {
            name: llm.to_string(),
            available: self.parsers.keys().cloned().collect::<Vec<_>>().join(", "),
        })
    }

    fn actor_init(
        &self,
        meta: EpisodeMeta,
        history: Vec<Guidance>,
        navigator: Box<dyn Navigator>,
        parser: Arc<dyn GuidanceParser>,
        next_seq: u64,
        (guards, counters): (Guards, super::Counters),
    ) -> ActorInit {
        ActorInit {
            meta,
            history,
            navigator,
            parser,
            store: self.store.clone(),
            writer: self.writer.clone(),
            replica: Arc::from(self.cfg.replica.id.as_str()),
            next_seq,
            outbox_capacity: self.cfg.outbox_capacity,
            feedback_queue: self.cfg.feedback_queue,
            guards,
            counters,
            command_valid_for_s: self.cfg.command_valid_for_s,
        }
    }

    fn read(&self) -> std::sync::RwLockReadGuard<'_, HashMap<String, Arc<EpisodeHandle>>> {
        self.episodes.read().unwrap_or_else(|e| e.into_inner())
    }

    fn write(&self) -> std::sync::RwLockWriteGuard<'_, HashMap<String, Arc<EpisodeHandle>>> {
        self.episodes.write().unwrap_or_else(|e| e.into_inner())
    }
}

/// A fresh bearer token: 32 random bytes as hex.
fn new_token() -> String {
    rand::random::<[u8; 32]>().iter().map(|b| format!("{b:02x}")).collect()
}

fn invalid_guidance(e: GuidanceError) -> EpisodeError {
    EpisodeError::Invalid(format!("guidance: {e}"))
}

fn check_landmarks(landmarks: &BTreeMap<String, Point>) -> Result<(), EpisodeError> {
    if landmarks.len() > MAX_LANDMARKS {
        return Err(EpisodeError::Invalid(format!("{} landmarks; at most {MAX_LANDMARKS}", landmarks.len())));
    }
    for (name, p) in landmarks {
        if name.trim().is_empty() || name.chars().count() > MAX_LANDMARK_NAME {
            return Err(EpisodeError::Invalid(format!(
                "landmark names must have 1 to {MAX_LANDMARK_NAME} characters"
            )));
        }
        // The sentences' character rule: a name is matched against what the user says and echoed
        // back in `understood`, so what it shows must be what it is.
        let field = format!("the landmark name \"{}\"", crate::guidance::escape_hidden(name));
        crate::guidance::hidden_character(&field, name).map_err(|e| EpisodeError::Sentence(e.into()))?;
        if !(GOAL_COORD_RANGE.contains(p.x) && GOAL_COORD_RANGE.contains(p.y)) {
            return Err(EpisodeError::Invalid(format!(
                "landmark `{name}` must have finite coordinates within ±{} m",
                GOAL_COORD_RANGE.max
            )));
        }
    }
    Ok(())
}
