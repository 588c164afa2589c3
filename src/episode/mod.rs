//! Episodes: one actor task per episode owns its state (guidance and its versions, the navigator,
//! the latest observation and command, counters) and the order things happen in. Handlers and
//! WebSocket connections talk to it by message through an `EpisodeHandle`; nothing on the control
//! path (observation -> command) takes a lock shared between episodes.
//!
//! What the API acknowledges is committed first: an episode and its first guidance before
//! `create` returns, every feedback sentence and the guidance version it produced before the
//! reply. Steps go to the batching writer. This module knows nothing of HTTP or JSON frames; its
//! error codes (`ErrorCode`) carry the HTTP status each maps to, for the API to read.

mod actor;
mod error_code;
mod feedback;
mod lease;
mod protections;
mod registry;
mod slot;
mod watch;

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};

use crowdsim::{Field, Guidance, Norm, Point, Task};
use serde::{Deserialize, Serialize};

use crate::control::{Method, Mode, Sources};
use crate::fusion::safety::SafetyRule;
use crate::guidance::Clamp;
/// The stored records an episode's memory shows; the API serves them as they are.
pub use crate::memory::{Channel, EpisodeRow, FeedbackRow, GuidanceVersionRow, StepRow};
use crate::memory::{EpisodeStatus, MemoryError};

pub use crate::guidance::{SentenceError, check_sentence};

/// A rate limit: `burst` at once, then `per_minute` on average (a token bucket). Feedback uses one
/// per episode, shared by REST and WebSocket; creations one per client address.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rate {
    pub per_minute: u32,
    pub burst: u32,
}
pub use actor::{Attachment, Bucket, EpisodeHandle};
pub use error_code::{ErrorCode, INTERNAL_MESSAGE};
pub use lease::{Credentials, Handover, Replica};
pub use registry::{Access, ClientLimits, Created, Keys, Lookup, Registry, RegistryConfig, token_digest};
pub use watch::{Next, WATCH_BUFFER, Watched, WatchedFeedback, WatchedStep, Watcher};

/// Landmarks as a JSON object whose names are each given once: a name given twice is refused
/// (`invalid`) rather than one of its places silently kept.
fn unique_landmarks<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> Result<Option<BTreeMap<String, Point>>, D::Error> {
    struct Unique;
    impl<'de> serde::de::Visitor<'de> for Unique {
        type Value = Option<BTreeMap<String, Point>>;
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("an object of landmark names and points")
        }
        fn visit_none<E>(self) -> Result<Self::Value, E> {
            Ok(None)
        }
        fn visit_unit<E>(self) -> Result<Self::Value, E> {
            Ok(None)
        }
        fn visit_some<D: serde::Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
            d.deserialize_map(self)
        }
        fn visit_map<A: serde::de::MapAccess<'de>>(self, mut map: A) -> Result<Self::Value, A::Error> {
            let mut out = BTreeMap::new();
            while let Some((name, point)) = map.next_entry::<String, Point>()? {
                if out.contains_key(&name) {
                    let shown = crate::guidance::escape_hidden(&name);
                    return Err(serde::de::Error::custom(format!("landmark \"{shown}\" is given twice")));
                }
                out.insert(name, point);
            }
            Ok(Some(out))
        }
    }
    d.deserialize_option(Unique)
}

/// What `POST /v1/episodes` asks for.
#[derive(Debug, Clone, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CreateEpisode {
    pub task: Task,
    /// P2P destination, world frame, metres.
    #[serde(default)]
    pub goal: Option<Point>,
    /// Tracking id of the user among the observed humans.
    #[serde(default)]
    #[schema(value_type = Option<u64>, maximum = 4294967295_u64)]
    pub user_id: Option<u32>,
    /// The user's opening sentence, parsed like feedback ("follow me, and keep 1 m from people").
    #[serde(default)]
    pub request: Option<String>,
    #[serde(default)]
    pub preferences: Option<Preferences>,
    /// Named places the user may refer to ("the door"), world frame, metres; each name once.
    #[serde(default, deserialize_with = "unique_landmarks")]
    pub landmarks: Option<BTreeMap<String, Point>>,
    /// Navigation method: one of `Method::NAMES`; unset, the server's `default_method` (`salm` when
    /// its model loaded, else `orca-social`).
    #[serde(default)]
    pub method: Option<String>,
    /// Unset, the server's `default_mode`.
    #[serde(default)]
    pub mode: Option<Mode>,
    /// Language backend for this episode's blocks: `offline`, or the backend the server was started
    /// with (`--llm`); unset, the server's.
    #[serde(default)]
    pub llm: Option<String>,
    /// The robot's kinematics: `holonomic` (unset) or `unicycle` (a differential drive: every
    /// observation must carry `robot.theta`, and commands are twists it can drive), with the turn
    /// rate and acceleration limits its commands keep.
    #[serde(default)]
    pub kinematics: Option<crowdsim::Kinematics>,
}

/// Starting preferences; unset fields take the task's defaults.
#[derive(Debug, Clone, Default, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Preferences {
    pub social_distance_m: Option<f64>,
    pub max_speed: Option<f64>,
    pub norm: Option<Norm>,
    pub follow_distance_m: Option<f64>,
}

/// The velocity sent back for one observation.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Command {
    /// Per-episode command number, from 0, continuing across a server restart.
    pub seq: u64,
    /// The `t` of the observation this answers.
    pub t: f64,
    /// m/s, world frame; finite and within the active `max_speed`: the velocity the robot moves at
    /// (a unicycle's: `linear_x` along the heading it turns to within the tick, `theta +
    /// angular_z * time_step`).
    pub vx: f64,
    pub vy: f64,
    /// The body-frame twist a base executes (REP-103, as on `cmd_vel`): forward, m/s; within the
    /// active `max_speed` (with `linear_y`).
    pub linear_x: f64,
    /// To the left, m/s; 0 for a unicycle.
    pub linear_y: f64,
    /// Counter-clockwise turn rate, rad/s; 0 for a holonomic robot, within the episode's
    /// `max_angular_speed` for a unicycle. A holonomic robot that sends no heading gets its
    /// twist along the world axes.
    pub angular_z: f64,
    /// How long this command stays valid, seconds from its arrival: a base that has no newer
    /// command by then stops (the server's `command_valid_for_s`).
    pub valid_for_s: f64,
    #[schema(value_type = String)]
    pub method: Method,
    pub guidance_version: u32,
    pub sources: Sources,
    pub safety: SafetyRule,
    /// Server time from receiving the observation to this command, microseconds.
    pub latency_us: u64,
}

/// A guidance as pushed to the robot: after every change, in answer to WebSocket feedback, and
/// once when a connection attaches.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct GuidanceUpdate {
    pub guidance: Guidance,
    /// What the parser understood, when this answers feedback.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub understood: Option<String>,
    /// Fields whose value changed (empty when nothing did).
    pub changed: Vec<Field>,
}

/// An asynchronous failure reported to the connection (e.g. a feedback queue that was full).
#[derive(Debug, Clone, PartialEq)]
pub struct Notice {
    pub code: ErrorCode,
    pub message: String,
}

/// What an episode sends to its WebSocket.
#[derive(Debug, Clone, PartialEq)]
pub enum Outbound {
    Command(Command),
    Guidance(GuidanceUpdate),
    Error(Notice),
    /// The episode now runs on another replica: the connection closes, and the robot reconnects.
    Moved,
}

/// Where a memory page starts: after these, in each of the three lists (`None`: from the start).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MemoryCursor {
    pub steps_after: Option<u64>,
    pub versions_after: Option<u32>,
    pub feedback_after: Option<i64>,
}

/// One page of an episode's memory (`Registry::memory_page`): up to `limit` of each list. Each
/// `next_*` is `null` once its list held fewer than `limit` (a list that is exactly full still
/// carries it, so its last page may be empty).
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct MemoryPage {
    pub episode_id: String,
    pub guidance_versions: Vec<GuidanceVersionRow>,
    pub feedback: Vec<FeedbackRow>,
    pub steps: Vec<StepRow>,
    /// Pass as `after` for the next page of steps.
    pub next_after: Option<u64>,
    /// Pass as `versions_after` for the next page of guidance versions.
    pub next_versions_after: Option<u32>,
    /// Pass as `feedback_after` for the next page of feedback.
    pub next_feedback_after: Option<i64>,
}

/// The answer to a feedback sentence, after it and its guidance version are stored.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
#[schema(as = FeedbackResponse)]
pub struct FeedbackReply {
    pub guidance: Guidance,
    pub understood: String,
    pub changed: Vec<Field>,
    /// Values brought into range rather than applied as asked.
    pub clamped: Vec<Clamp>,
}

/// Counters since the episode was created (carried from one actor to the next, except after a
/// crash; `protections`).
#[derive(Debug, Default)]
pub struct Counters {
    pub observations: AtomicU64,
    pub commands: AtomicU64,
    pub dropped_observations: AtomicU64,
    pub dropped_commands: AtomicU64,
    pub rejected_frames: AtomicU64,
    pub feedback: AtomicU64,
    pub watch_skipped: AtomicU64,
    /// Set when the actor stopped because the episode goes on on another replica (its viewers are
    /// told so rather than that it ended).
    pub moved: std::sync::atomic::AtomicBool,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct CountersView {
    pub observations: u64,
    pub commands: u64,
    /// Observations replaced by a newer one before the episode got to them.
    pub dropped_observations: u64,
    /// Commands not sent because the client was not reading.
    pub dropped_commands: u64,
    pub rejected_frames: u64,
    pub feedback: u64,
    /// Events skipped by viewers of the watch stream that fell behind, all viewers together.
    pub watch_skipped: u64,
}

impl Counters {
    pub fn view(&self) -> CountersView {
        let get = |c: &AtomicU64| c.load(Ordering::Relaxed);
        CountersView {
            observations: get(&self.observations),
            commands: get(&self.commands),
            dropped_observations: get(&self.dropped_observations),
            dropped_commands: get(&self.dropped_commands),
            rejected_frames: get(&self.rejected_frames),
            feedback: get(&self.feedback),
            watch_skipped: get(&self.watch_skipped),
        }
    }

    /// Counters going on from `view` (a revived episode's).
    pub fn from_view(view: &CountersView) -> Counters {
        let c = Counters::default();
        for (counter, n) in [
            (&c.observations, view.observations),
            (&c.commands, view.commands),
            (&c.dropped_observations, view.dropped_observations),
            (&c.dropped_commands, view.dropped_commands),
            (&c.rejected_frames, view.rejected_frames),
            (&c.feedback, view.feedback),
            (&c.watch_skipped, view.watch_skipped),
        ] {
            counter.store(n, Ordering::Relaxed);
        }
        c
    }

    pub fn bump(c: &AtomicU64) {
        c.fetch_add(1, Ordering::Relaxed);
    }
}

/// An episode as `GET /v1/episodes/{id}` shows it.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct EpisodeView {
    pub id: String,
    pub status: EpisodeStatus,
    pub task: Task,
    #[schema(value_type = String)]
    pub method: Method,
    pub mode: Mode,
    pub llm: String,
    pub landmarks: BTreeMap<String, Point>,
    pub kinematics: crowdsim::Kinematics,
    pub created_at_ms: i64,
    pub ended_at_ms: Option<i64>,
    pub guidance: Guidance,
    /// Absent for an ended episode.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub counters: Option<CountersView>,
    /// Whether a WebSocket is attached now.
    pub connected: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub last_command: Option<Command>,
    /// The latest language cycle's traces (LNM prompt and answer, the LFM's graph of thoughts), for
    /// methods with language blocks.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub trace: Option<crate::control::NavigatorTrace>,
}

#[derive(Debug, thiserror::Error)]
pub enum EpisodeError {
    #[error("no episode `{0}`")]
    NotFound(String),
    #[error("episode `{0}` has ended")]
    Ended(String),
    #[error("{0}")]
    Invalid(String),
    #[error("{0}")]
    UnknownMethod(String),
    #[error("unknown language backend `{name}` (available: {available})")]
    UnknownLlm { name: String, available: String },
    #[error(transparent)]
    Sentence(#[from] SentenceError),
    #[error("{0}")]
    Busy(String),
    /// The actor running the episode is stopping (it moves to another replica, or the server
    /// restarts): the same call sent again reaches the episode's next actor.
    #[error("episode `{0}` is moving to another replica or restarting; send the call again")]
    Moving(String),
    #[error("too many requests: try again in {retry_after_s:.1} s")]
    RateLimited { retry_after_s: f64 },
    #[error("{0}")]
    ClientLimit(String),
    /// The episode's watch token on a call that steers it.
    #[error(
        "this is the episode's watch token: it reads the episode (its state, memory and watch stream) but does not steer it"
    )]
    Forbidden,
    #[error(
        "this episode's robot is a unicycle: every observation must carry its heading, `robot.theta` (radians, REP-103)"
    )]
    HeadingRequired,
    #[error(
        "observation time t = {t} s is before the last one accepted ({last} s): a robot's clock only goes forward; start a new episode for a new clock"
    )]
    TimeWentBack { t: f64, last: f64 },
    /// Another replica runs the episode (it holds the lease and is alive); `url` is where it can
    /// be reached directly, when it said.
    #[error("episode `{id}` runs on another replica{}", url.as_ref().map(|u| format!(" ({u})")).unwrap_or_default())]
    Elsewhere { id: String, url: Option<String> },
    #[error("storage failed: {0}")]
    Store(#[from] MemoryError),
    /// Writing an episode's recording failed (the memory read fine).
    #[error("recording: {0}")]
    Recording(String),
}

impl EpisodeError {
    /// The stable code clients see for this error, over REST (`error.code`) and WebSocket (an
    /// `error` frame's `code`) alike.
    pub fn code(&self) -> ErrorCode {
        match self {
            EpisodeError::NotFound(_) => ErrorCode::NotFound,
            EpisodeError::Ended(_) => ErrorCode::EpisodeEnded,
            EpisodeError::Invalid(_) => ErrorCode::Invalid,
            EpisodeError::UnknownMethod(_) => ErrorCode::UnknownMethod,
            EpisodeError::UnknownLlm { .. } => ErrorCode::UnknownLlm,
            EpisodeError::Sentence(e) => e.into(),
            EpisodeError::Busy(_) | EpisodeError::Moving(_) => ErrorCode::Busy,
            EpisodeError::RateLimited { .. } | EpisodeError::ClientLimit(_) => ErrorCode::RateLimited,
            EpisodeError::Forbidden => ErrorCode::Forbidden,
            EpisodeError::TimeWentBack { .. } => ErrorCode::TimeWentBack,
            EpisodeError::HeadingRequired => ErrorCode::HeadingRequired,
            EpisodeError::Elsewhere { .. } => ErrorCode::Elsewhere,
            EpisodeError::Store(_) | EpisodeError::Recording(_) => ErrorCode::Internal,
        }
    }
}
