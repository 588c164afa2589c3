//! The episode actor: a tokio task that owns one episode and serialises everything that changes it.
//! Observations arrive through the latest-value slot and are answered one command each; feedback
//! arrives as messages and is interpreted in a side task (one at a time, so each sentence sees the
//! guidance the previous one left) while commands keep flowing; the new guidance is swapped in only
//! once stored. Frames of one WebSocket keep their order: while a sentence that came over the socket
//! is waiting or being interpreted, the next observation waits for it (newer ones replace it in the
//! slot meanwhile), so a feedback sent before an observation is in force for that observation's
//! command. With a language-model parser that wait is bounded by the parser's deadline. REST
//! feedback has no order relative to the socket and never holds observations back. Every queue here
//! is bounded.

use std::collections::{BTreeMap, VecDeque};
use std::sync::Arc;
use std::time::Instant;

use crowdsim::{Guidance, Observation, Point, Task};
use tokio::sync::{mpsc, oneshot};
use tokio::task::JoinHandle;

use super::feedback::{Interpreted, Sentence, interpret};
use super::protections::Guards;
use super::slot::ObservationSlot;
use super::watch::{Broadcaster, Watched, WatchedFeedback, WatchedStep, Watcher};
use super::{Command, Counters, EpisodeError, ErrorCode, FeedbackReply, GuidanceUpdate, Notice, Outbound};
use crate::control::{Method, Mode};
use crate::control::{Navigator, NavigatorTrace};
use crate::guidance::GuidanceParser;
use crate::memory::{Channel, StepRecord, StepTrail, StepWriter, Store, now_ms};
use crate::metric_names;

type FeedbackResult = Result<FeedbackReply, EpisodeError>;

/// Step numbers reserved at a time: one database write per this many commands (about 4 minutes
/// of a robot at 4 Hz).
const SEQ_BLOCK: u64 = 1024;

/// Most people in an observation whose decision runs on the actor's own task. Up to here a decision
/// is a fraction of a millisecond of CPU (the default SALM pipeline's on 11 people: about 0.1 ms
/// beside its model's run, which has a thread of its own), less than the two thread hops of the
/// blocking pool cost under load; a larger crowd's decision goes to the blocking pool
/// (`decide_apart`), so that it cannot hold up the sockets and episodes sharing a runtime worker.
const INLINE_DECISION_PEOPLE: usize = 32;

pub(super) enum Control {
    Feedback { text: String, channel: Channel, reply: Option<oneshot::Sender<FeedbackResult>> },
    Attach { reply: oneshot::Sender<Attachment> },
    Detach { conn: u64 },
    Snapshot { reply: oneshot::Sender<Snapshot> },
    Stop { reply: oneshot::Sender<()>, why: StopReason },
}

/// Why an actor stops: the episode ended, or it goes on elsewhere (`Moved`: on another replica,
/// whose robot is told to reconnect; `Shutdown`: after this server's restart). Calls that reach a
/// stopping actor are answered `episode_ended` only when the episode ended; otherwise they are told
/// to send again (`EpisodeError::Moving`), which reaches the next actor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum StopReason {
    Ended,
    Moved,
    Shutdown,
}

/// A WebSocket's end of the episode: its outbound queue. A newer attachment replaces it, which
/// closes this queue (a robot that reconnects takes over from its stale connection).
pub struct Attachment {
    pub conn: u64,
    pub outbox: mpsc::Receiver<Outbound>,
}

pub(super) struct Snapshot {
    pub guidance: Guidance,
    pub connected: bool,
    pub last_command: Option<Command>,
    pub trace: Option<NavigatorTrace>,
}

/// Fixed facts about an episode, readable without asking the actor.
#[derive(Debug, Clone)]
pub struct EpisodeMeta {
    pub id: Arc<str>,
    pub token_sha256: String,
    /// The read-only watch token's digest (none for an episode stored before there were any).
    pub watch_token_sha256: Option<String>,
    pub task: Task,
    pub method: Method,
    pub mode: Mode,
    pub llm: String,
    pub landmarks: Arc<BTreeMap<String, Point>>,
    /// The robot's kinematics (a unicycle's observations must carry the heading).
    pub kinematics: crowdsim::Kinematics,
    pub created_at_ms: i64,
    /// The address that created it (stored with the episode, so a revived one keeps it; unknown
    /// for episodes stored before the address was).
    pub client: Option<std::net::IpAddr>,
}

/// How callers reach a running episode. Cheap to share; holds no lock across episodes.
pub struct EpisodeHandle {
    pub meta: EpisodeMeta,
    pub counters: Arc<Counters>,
    ctrl: mpsc::Sender<Control>,
    slot: Arc<ObservationSlot>,
    task: std::sync::Mutex<Option<JoinHandle<()>>>,
    /// The latest observation time accepted (time never goes back, so a stale frame can never pass
    /// for a fresh one, nor reset the age of a language result) and the feedback allowance; the
    /// actor stores them when it stops (`protections`).
    guards: Arc<Guards>,
    /// Why the actor was asked to stop (`StopReason as u8 + 1`; 0 while it runs).
    stopping: std::sync::atomic::AtomicU8,
    /// When a robot or a caller last used the episode (ms since the epoch), and its open sockets:
    /// what idle expiry looks at.
    last_used_ms: std::sync::atomic::AtomicI64,
    sockets: std::sync::atomic::AtomicUsize,
    /// Where viewers subscribe; the actor holds the only strong sender.
    viewers: tokio::sync::broadcast::WeakSender<Arc<Watched>>,
}

impl EpisodeHandle {
    /// Hands an observation to the episode; the newest one wins. Refused when its time is before
    /// the last accepted one's, or when a unicycle's observation has no heading.
    pub fn observe(&self, obs: Observation, received: Instant) -> Result<(), EpisodeError> {
        if self.meta.kinematics.is_unicycle() && obs.robot.theta.is_none() {
            return Err(EpisodeError::HeadingRequired);
        }
        {
            let mut last = self.guards.last_t.lock().unwrap_or_else(|e| e.into_inner());
            if obs.t < *last {
                return Err(EpisodeError::TimeWentBack { t: obs.t, last: *last });
            }
            *last = obs.t;
        }
        Counters::bump(&self.counters.observations);
        metrics::counter!(metric_names::OBSERVATIONS).increment(1);
        if self.slot.put(obs, received) {
            Counters::bump(&self.counters.dropped_observations);
            metrics::counter!(metric_names::OBSERVATIONS_DROPPED).increment(1);
        }
        Ok(())
    }

    /// Interprets a sentence and waits until it is stored and in force.
    pub async fn feedback(&self, text: String, channel: Channel) -> FeedbackResult {
        self.guards.feedback.lock().unwrap_or_else(|e| e.into_inner()).take()?;
        let (reply, wait) = oneshot::channel();
        self.send(Control::Feedback { text, channel, reply: Some(reply) })?;
        wait.await.map_err(|_| self.ended())?
    }

    /// Queues a sentence whose answer goes to the attached WebSocket as a `guidance` frame.
    pub fn feedback_nowait(&self, text: String) -> Result<(), EpisodeError> {
        self.guards.feedback.lock().unwrap_or_else(|e| e.into_inner()).take()?;
        self.send(Control::Feedback { text, channel: Channel::Ws, reply: None })
    }

    pub async fn attach(&self) -> Result<Attachment, EpisodeError> {
        let (reply, wait) = oneshot::channel();
        self.send(Control::Attach { reply })?;
        let attachment = wait.await.map_err(|_| self.ended())?;
        self.sockets.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        self.touch();
        Ok(attachment)
    }

    /// A socket that attached has closed.
    pub fn detach(&self, conn: u64) {
        let _ = self.ctrl.try_send(Control::Detach { conn });
        self.sockets.fetch_sub(1, std::sync::atomic::Ordering::Relaxed);
        self.touch();
    }

    /// A new viewer of the episode's events, and how many watch it now (itself included); `None`
    /// once the actor has ended.
    pub(super) fn subscribe(&self) -> Option<(Watcher, usize)> {
        let tx = self.viewers.upgrade()?;
        let rx = tx.subscribe();
        Some((Watcher::new(rx, self.counters.clone()), tx.receiver_count()))
    }

    /// Marks the episode as used now.
    pub fn touch(&self) {
        self.last_used_ms.store(now_ms(), std::sync::atomic::Ordering::Relaxed);
    }

    /// Milliseconds since the episode was last used, or `None` while a socket is open.
    pub fn idle_ms(&self, now_ms: i64) -> Option<i64> {
        use std::sync::atomic::Ordering::Relaxed;
        (self.sockets.load(Relaxed) == 0).then(|| now_ms - self.last_used_ms.load(Relaxed))
    }

    pub(super) async fn snapshot(&self) -> Result<Snapshot, EpisodeError> {
        let (reply, wait) = oneshot::channel();
        self.send(Control::Snapshot { reply })?;
        wait.await.map_err(|_| self.ended())
    }

    /// Stops the actor after the feedback in flight, stores its protections and gives its lease
    /// up, and waits for it to end.
    pub(super) async fn stop(&self, why: StopReason) {
        self.stopping.store(why as u8 + 1, std::sync::atomic::Ordering::Relaxed);
        let (reply, wait) = oneshot::channel();
        if self.ctrl.send(Control::Stop { reply, why }).await.is_ok() {
            let _ = wait.await;
        }
        let task = self.task.lock().unwrap_or_else(|e| e.into_inner()).take();
        if let Some(task) = task {
            let _ = task.await;
        }
    }

    fn send(&self, msg: Control) -> Result<(), EpisodeError> {
        self.ctrl.try_send(msg).map_err(|e| match e {
            mpsc::error::TrySendError::Full(_) => {
                EpisodeError::Busy(format!("episode `{}` is busy; try again", self.meta.id))
            }
            mpsc::error::TrySendError::Closed(_) => self.ended(),
        })
    }

    /// What a call that found the actor gone is told.
    fn ended(&self) -> EpisodeError {
        let id = self.meta.id.to_string();
        match self.stopping.load(std::sync::atomic::Ordering::Relaxed) {
            n if n == StopReason::Moved as u8 + 1 || n == StopReason::Shutdown as u8 + 1 => {
                EpisodeError::Moving(id)
            }
            _ => EpisodeError::Ended(id),
        }
    }
}

/// Everything an actor starts from.
pub(super) struct ActorInit {
    pub meta: EpisodeMeta,
    /// Every guidance version so far, oldest first; never empty.
    pub history: Vec<Guidance>,
    pub navigator: Box<dyn Navigator>,
    pub parser: Arc<dyn GuidanceParser>,
    pub store: Store,
    pub writer: StepWriter,
    /// The replica running the actor (its lease owner id).
    pub replica: Arc<str>,
    pub next_seq: u64,
    pub outbox_capacity: usize,
    pub feedback_queue: usize,
    /// Where the previous actor left the episode's guards and counters (fresh for a new episode).
    pub guards: Guards,
    pub counters: super::Counters,
    /// Every command's `valid_for_s`.
    pub command_valid_for_s: f64,
}

/// The token bucket behind `Rate` (the feedback rate, the registry's per-client creation rate, a
/// WebSocket's frame allowance).
pub struct Bucket {
    rate: super::Rate,
    tokens: f64,
    at: Instant,
}

impl Bucket {
    pub fn new(rate: super::Rate) -> Self {
        Self { rate, tokens: f64::from(rate.burst.max(1)), at: Instant::now() }
    }

    /// Whether the bucket has refilled completely (its client has been quiet).
    pub(super) fn is_full(&self) -> bool {
        let per_s = f64::from(self.rate.per_minute) / 60.0;
        self.tokens + self.at.elapsed().as_secs_f64() * per_s >= f64::from(self.rate.burst.max(1))
    }

    /// Tokens held now.
    pub(super) fn level(&self) -> f64 {
        let per_s = f64::from(self.rate.per_minute) / 60.0;
        (self.tokens + self.at.elapsed().as_secs_f64() * per_s).min(f64::from(self.rate.burst.max(1)))
    }

    /// A bucket that held `tokens` `elapsed_s` ago, refilled since.
    pub(super) fn resume(rate: super::Rate, tokens: f64, elapsed_s: f64) -> Self {
        let per_s = f64::from(rate.per_minute) / 60.0;
        let full = f64::from(rate.burst.max(1));
        let tokens = if tokens.is_finite() { tokens.max(0.0) } else { full };
        Self { rate, tokens: (tokens + elapsed_s * per_s).min(full), at: Instant::now() }
    }

    /// Takes one token, or says how long until one is there.
    pub fn take(&mut self) -> Result<(), EpisodeError> {
        let per_s = f64::from(self.rate.per_minute) / 60.0;
        let now = Instant::now();
        let refill = now.duration_since(self.at).as_secs_f64() * per_s;
        self.tokens = (self.tokens + refill).min(f64::from(self.rate.burst.max(1)));
        self.at = now;
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            return Ok(());
        }
        let retry_after_s = if per_s > 0.0 { (1.0 - self.tokens) / per_s } else { f64::INFINITY };
        Err(EpisodeError::RateLimited { retry_after_s })
    }
}

pub(super) fn spawn(init: ActorInit) -> Arc<EpisodeHandle> {
    // Control messages are few (feedback, attach, snapshots); 32 absorbs bursts without letting a
    // misbehaving client queue unbounded work.
    let (ctrl_tx, ctrl_rx) = mpsc::channel(32);
    let slot = Arc::new(ObservationSlot::default());
    let counters = Arc::new(init.counters);
    let guards = Arc::new(init.guards);
    let (viewers, subscribe) = Broadcaster::new();
    let handle = Arc::new(EpisodeHandle {
        meta: init.meta.clone(),
        counters: counters.clone(),
        ctrl: ctrl_tx,
        slot: slot.clone(),
        task: std::sync::Mutex::new(None),
        guards: guards.clone(),
        stopping: std::sync::atomic::AtomicU8::new(0),
        last_used_ms: std::sync::atomic::AtomicI64::new(now_ms()),
        sockets: std::sync::atomic::AtomicUsize::new(0),
        viewers: subscribe,
    });
    let actor = Actor {
        history: init.history,
        navigator: Some(init.navigator),
        parser: init.parser,
        store: init.store,
        steps: init.writer.trail(),
        replica: init.replica,
        next_seq: init.next_seq,
        seq_reserved: init.next_seq,
        outbox_capacity: init.outbox_capacity,
        feedback_limit: init.feedback_queue,
        command_valid_for_s: init.command_valid_for_s,
        meta: init.meta,
        counters,
        guards,
        slot,
        outbox: None,
        next_conn: 0,
        last_obs: None,
        last_command: None,
        waiting: VecDeque::new(),
        socket_sentences: 0,
        in_flight_channel: None,
        viewers,
    };
    let task = tokio::spawn(actor.run(ctrl_rx));
    *handle.task.lock().unwrap_or_else(|e| e.into_inner()) = Some(task);
    handle
}

struct Waiting {
    text: String,
    channel: Channel,
    reply: Option<oneshot::Sender<FeedbackResult>>,
}

type InFlight = JoinHandle<(Waiting, Result<Interpreted, EpisodeError>)>;

struct Actor {
    meta: EpisodeMeta,
    history: Vec<Guidance>,
    /// Away (`None`) only while a decision runs on the blocking pool (`decide_apart`).
    navigator: Option<Box<dyn Navigator>>,
    parser: Arc<dyn GuidanceParser>,
    store: Store,
    /// This episode's steps on their way to the database.
    steps: StepTrail,
    replica: Arc<str>,
    counters: Arc<Counters>,
    guards: Arc<Guards>,
    slot: Arc<ObservationSlot>,
    next_seq: u64,
    /// Step numbers below this are reserved in the database (`Store::reserve_seqs`).
    seq_reserved: u64,
    outbox_capacity: usize,
    feedback_limit: usize,
    command_valid_for_s: f64,
    outbox: Option<(u64, mpsc::Sender<Outbound>)>,
    next_conn: u64,
    last_obs: Option<Observation>,
    last_command: Option<Command>,
    waiting: VecDeque<Waiting>,
    /// WebSocket sentences waiting or being interpreted: observations wait while this is not 0.
    socket_sentences: usize,
    /// The channel of the sentence being interpreted (its `Waiting` is inside the task).
    in_flight_channel: Option<Channel>,
    viewers: Broadcaster,
}

impl Actor {
    async fn run(mut self, mut ctrl: mpsc::Receiver<Control>) {
        let mut in_flight: Option<InFlight> = None;
        let slot = self.slot.clone();
        let stop_reply = loop {
            tokio::select! {
                // Control first: a stop or a feedback must not wait behind a stream of observations.
                biased;
                msg = ctrl.recv() => match msg {
                    None => break None,
                    Some(Control::Stop { reply, why }) => break Some((reply, why)),
                    Some(msg) => self.handle(msg),
                },
                done = async { in_flight.as_mut().expect("guarded").await }, if in_flight.is_some() => {
                    in_flight = None;
                    self.finish(done);
                },
                (obs, received) = slot.take(), if self.socket_sentences == 0 => self.step(obs, received).await,
            }
            if in_flight.is_none() {
                in_flight = self.start_next();
            }
        };
        // The sentence being interpreted may already be committing; let it finish so what is
        // stored and what was answered agree.
        if let Some(task) = in_flight {
            self.finish(task.await);
        }
        // Sentences not yet started: sent again, they reach the next actor (or learn the end).
        let why = stop_reply.as_ref().map_or(StopReason::Ended, |(_, why)| *why);
        for w in self.waiting.drain(..) {
            if let Some(reply) = w.reply {
                let id = self.meta.id.to_string();
                let _ = reply.send(Err(match why {
                    StopReason::Ended => EpisodeError::Ended(id),
                    StopReason::Moved | StopReason::Shutdown => EpisodeError::Moving(id),
                }));
            }
        }
        // Everything issued is in the writer's hands now; the next numbers start right after, and
        // the next actor from these protections, on whichever replica takes the episode next (a
        // no-op if one already has).
        let protections = serde_json::to_string(&self.guards.save(&self.counters)).ok();
        match self
            .store
            .release_seqs(&self.meta.id, self.next_seq, &self.replica, protections.as_deref())
            .await
        {
            Ok(true) => {}
            Ok(false) => tracing::info!(episode = %self.meta.id, "another replica holds the episode now"),
            Err(e) => {
                tracing::warn!(episode = %self.meta.id, error = %e, "could not record the last step number")
            }
        }
        if why == StopReason::Moved {
            // Read by the viewers once the broadcast closes, when this actor is gone.
            self.counters.moved.store(true, std::sync::atomic::Ordering::Relaxed);
            if let Some((_, tx)) = self.outbox.take() {
                // Told once the lease is free, so the robot's reconnect finds it free. A full
                // outbox means a robot that stopped reading; it sees the close alone.
                let _ = tx.try_send(Outbound::Moved);
            }
        }
        if let Some((reply, _)) = stop_reply {
            let _ = reply.send(());
        }
    }

    fn guidance(&self) -> &Guidance {
        self.history.last().expect("an episode always has a guidance version")
    }

    fn handle(&mut self, msg: Control) {
        match msg {
            Control::Feedback { text, channel, reply } => {
                if self.waiting.len() >= self.feedback_limit {
                    let err = format!("{} feedback sentences are already waiting", self.waiting.len());
                    match reply {
                        Some(reply) => {
                            let _ = reply.send(Err(EpisodeError::Busy(err)));
                        }
                        None => {
                            // A WebSocket frame refused after it was read: counted like any other.
                            Counters::bump(&self.counters.rejected_frames);
                            metrics::counter!(metric_names::FRAMES_REJECTED, "code" => ErrorCode::Busy.as_str()).increment(1);
                            self.push(Outbound::Error(Notice { code: ErrorCode::Busy, message: err }));
                        }
                    }
                } else {
                    if channel == Channel::Ws {
                        self.socket_sentences += 1;
                    }
                    self.waiting.push_back(Waiting { text, channel, reply });
                }
            }
            Control::Attach { reply } => {
                let (tx, rx) = mpsc::channel(self.outbox_capacity);
                let conn = self.next_conn;
                self.next_conn += 1;
                // Tell the new connection where things stand before any command.
                let _ = tx.try_send(Outbound::Guidance(GuidanceUpdate {
                    guidance: self.guidance().clone(),
                    understood: None,
                    changed: vec![],
                }));
                self.outbox = Some((conn, tx));
                let _ = reply.send(Attachment { conn, outbox: rx });
            }
            Control::Detach { conn } => {
                if self.outbox.as_ref().is_some_and(|(c, _)| *c == conn) {
                    self.outbox = None;
                }
            }
            Control::Snapshot { reply } => {
                let _ = reply.send(Snapshot {
                    guidance: self.guidance().clone(),
                    connected: self.outbox.as_ref().is_some_and(|(_, tx)| !tx.is_closed()),
                    last_command: self.last_command.clone(),
                    trace: self.navigator.as_ref().and_then(|n| n.trace()),
                });
            }
            Control::Stop { .. } => unreachable!("handled in run"),
        }
    }

    /// Reserves the next block of step numbers when the current one is used up, so a crash never
    /// leads to a number being issued twice. Returns whether `next_seq` is reserved: when the
    /// reservation fails, no number past the reserved ones may be issued (a replica that revives
    /// the episode starts from what is reserved and stored, and could issue it again).
    async fn reserve_seq(&mut self) -> bool {
        if self.next_seq < self.seq_reserved {
            return true;
        }
        let below = self.next_seq + SEQ_BLOCK;
        match self.store.reserve_seqs(&self.meta.id, below).await {
            Ok(()) => {
                self.seq_reserved = below;
                true
            }
            Err(e) => {
                tracing::error!(episode = %self.meta.id, error = %e, "reserving step numbers failed");
                false
            }
        }
    }

    /// Decides one observation. Without a reserved step number (storage failed) the observation
    /// gets no command: the robot is told (`internal`), and the next observation tries again.
    async fn step(&mut self, mut obs: Observation, received: Instant) {
        if !self.reserve_seq().await {
            self.push(Outbound::Error(Notice {
                code: ErrorCode::Internal,
                message: format!(
                    "{} (no command for the observation at t = {} s)",
                    super::INTERNAL_MESSAGE,
                    obs.t
                ),
            }));
            return;
        }
        let decision = if obs.humans.len() <= INLINE_DECISION_PEOPLE {
            let guidance = self.history.last().expect("an episode always has a guidance version");
            let navigator = self.navigator.as_mut().expect("the navigator is back after every decision");
            navigator.decide(&obs, guidance).await
        } else {
            let navigator = self.navigator.take().expect("the navigator is back after every decision");
            let (navigator, obs_back, decision) = decide_apart(navigator, obs, self.guidance().clone()).await;
            self.navigator = Some(navigator);
            obs = obs_back;
            decision
        };
        let latency = received.elapsed();
        let guidance_version = self.guidance().version;
        let twist = decision.twist(obs.robot.theta);
        let command = Command {
            seq: self.next_seq,
            t: obs.t,
            vx: decision.velocity.x,
            vy: decision.velocity.y,
            linear_x: twist.linear_x,
            linear_y: twist.linear_y,
            angular_z: twist.angular_z,
            valid_for_s: self.command_valid_for_s,
            method: self.meta.method,
            guidance_version,
            sources: decision.sources,
            safety: decision.safety,
            latency_us: latency.as_micros() as u64,
        };
        self.next_seq += 1;
        Counters::bump(&self.counters.commands);
        metrics::histogram!(metric_names::COMMAND_LATENCY).record(latency.as_secs_f64());
        self.steps.submit(StepRecord {
            episode_id: self.meta.id.clone(),
            seq: command.seq,
            t: obs.t,
            observation_json: serde_json::to_string(&obs).unwrap_or_default(),
            guidance_version,
            sources: command.sources.clone(),
            vx: command.vx,
            vy: command.vy,
            twist,
            safety: command.safety,
            latency_us: command.latency_us,
            created_at_ms: now_ms(),
        });
        self.last_obs = Some(obs);
        self.last_command = Some(command.clone());
        // The loss window: the robot hears no more while older steps are not on disk.
        self.steps.hold_to_bound().await;
        self.push(Outbound::Command(command));
        // After the robot's command: viewers never come first.
        self.viewers.send_with(|| {
            let observation = self.last_obs.clone().expect("just set");
            Watched::Step(WatchedStep { observation, command: self.last_command.clone().expect("just set") })
        });
    }

    /// Sends to the attached connection without waiting; a full queue means the client is not
    /// reading, and the frame is dropped and counted rather than stall the episode.
    fn push(&mut self, out: Outbound) {
        let Some((_, tx)) = &self.outbox else { return };
        match tx.try_send(out) {
            Ok(()) => {}
            Err(mpsc::error::TrySendError::Full(_)) => {
                Counters::bump(&self.counters.dropped_commands);
                metrics::counter!(metric_names::COMMANDS_DROPPED).increment(1);
            }
            Err(mpsc::error::TrySendError::Closed(_)) => self.outbox = None,
        }
    }

    fn start_next(&mut self) -> Option<InFlight> {
        let w = self.waiting.pop_front()?;
        self.in_flight_channel = Some(w.channel);
        let parser = self.parser.clone();
        let store = self.store.clone();
        let history = self.history.clone();
        let landmarks = self.meta.landmarks.clone();
        let observation = self.last_obs.clone();
        let episode_id = self.meta.id.clone();
        Some(tokio::spawn(async move {
            let sentence = Sentence {
                episode_id: &episode_id,
                text: &w.text,
                channel: w.channel,
                history: &history,
                landmarks: &landmarks,
                observation: observation.as_ref(),
            };
            let result = interpret(parser.as_ref(), &store, sentence).await;
            (w, result)
        }))
    }

    fn finish(&mut self, done: Result<(Waiting, Result<Interpreted, EpisodeError>), tokio::task::JoinError>) {
        if self.in_flight_channel.take() == Some(Channel::Ws) {
            self.socket_sentences -= 1;
        }
        let (w, result) = match done {
            Ok(pair) => pair,
            Err(e) => {
                // A panicking parser loses its sentence (and its reply), never the episode.
                tracing::error!(episode = %self.meta.id, error = %e, "feedback task failed");
                return;
            }
        };
        Counters::bump(&self.counters.feedback);
        match result {
            Ok(done) => {
                if !done.changed.is_empty() {
                    self.history.push(done.guidance.clone());
                }
                self.viewers.send_with(|| {
                    Watched::Feedback(WatchedFeedback {
                        text: w.text.clone(),
                        channel: done.channel,
                        understood: done.understood.clone(),
                        changed: done.changed.clone(),
                        clamped: done.clamped.clone(),
                        guidance_version: done.guidance.version,
                    })
                });
                if !done.changed.is_empty() {
                    self.viewers.send_with(|| {
                        Watched::Guidance(GuidanceUpdate {
                            guidance: done.guidance.clone(),
                            understood: Some(done.understood.clone()),
                            changed: done.changed.clone(),
                        })
                    });
                }
                if !done.changed.is_empty() || done.channel == Channel::Ws {
                    self.push(Outbound::Guidance(GuidanceUpdate {
                        guidance: done.guidance.clone(),
                        understood: Some(done.understood.clone()),
                        changed: done.changed.clone(),
                    }));
                }
                if let Some(reply) = w.reply {
                    let _ = reply.send(Ok(FeedbackReply {
                        guidance: done.guidance,
                        understood: done.understood,
                        changed: done.changed,
                        clamped: done.clamped,
                    }));
                }
            }
            Err(e) => match w.reply {
                Some(reply) => {
                    let _ = reply.send(Err(e));
                }
                // Told as the REST path tells it: the detail to the log, the generic message to
                // the client.
                None => {
                    tracing::error!(episode = %self.meta.id, error = %e, "a WebSocket feedback failed");
                    let message = match &e {
                        EpisodeError::Store(_) => super::INTERNAL_MESSAGE.to_string(),
                        other => other.to_string(),
                    };
                    self.push(Outbound::Error(Notice { code: e.code(), message }))
                }
            },
        }
    }
}

/// Runs one decision on the blocking pool and hands the navigator back: the decisions of crowds
/// larger than `INLINE_DECISION_PEOPLE`, which can be CPU-heavy (hundreds of humans through a
/// planner or a model's features); on a runtime worker it would hold
/// up every socket and episode queued on that worker until it ended, while on a thread of its own
/// the OS shares the cores among all of them. The decision may still await (a model's inference
/// thread, a lockstep language cycle): it is driven by the runtime's handle from that thread.
async fn decide_apart(
    mut navigator: Box<dyn Navigator>,
    obs: Observation,
    guidance: Guidance,
) -> (Box<dyn Navigator>, Observation, crate::control::Decision) {
    let runtime = tokio::runtime::Handle::current();
    let decided = tokio::task::spawn_blocking(move || {
        let decision = runtime.block_on(navigator.decide(&obs, &guidance));
        (navigator, obs, decision)
    });
    match decided.await {
        Ok(done) => done,
        // A panicking navigator ends its episode, as it would have on the actor's own task.
        Err(e) if e.is_panic() => std::panic::resume_unwind(e.into_panic()),
        // Cancelled: only at runtime shutdown, which drops this task next.
        Err(_) => std::future::pending().await,
    }
}
