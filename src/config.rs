//! Server settings, documented in one place: the `settings!` table below. Each setting has a
//! default (committed here), a key in the TOML file (`salm serve --config salm.toml`), an environment
//! variable `SALM_<NAME>` and a flag `--<name>`; later sources win: default < file < environment <
//! flag. Secrets have no flag (a command line is visible to every user of the machine in `ps`):
//! they come from the file, the environment, or a `<name>_file` setting naming a file that holds
//! them. The model settings are also the flags of the commands that run models without a server
//! (`ModelArgs`, for `salm eval`, `table`, `sim`, `demos`). The language backend's own settings
//! (`--llm`, `SALM_LLM_*`) live with it in `llm::config`.
//!
//! This module only reads and checks settings; it opens no sockets and no files besides the TOML.

use std::fmt;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use serde::Deserialize;

use crate::control::{Method, Mode};
use crate::guidance::MAX_SENTENCE_CHARS;
use crate::memory::DbLocation;

/// The committed models, relative to the repository root (see models/README.md).
pub const DEFAULT_RLNM_MODEL: &str = "models/rlnm.onnx";
pub const DEFAULT_NAVISTAR_MODEL: &str = "models/navistar.onnx";
pub const DEFAULT_CADRL_MODEL: &str = "models/cadrl.onnx";
pub const DEFAULT_SRNN_MODEL: &str = "models/srnn.onnx";

/// A string that must never reach a log line (tokens). `Debug` prints `<redacted>`.
#[derive(Clone, PartialEq, Eq, Deserialize)]
#[serde(transparent)]
pub struct Secret(pub String);

impl fmt::Debug for Secret {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("<redacted>")
    }
}

impl FromStr for Secret {
    type Err = std::convert::Infallible;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Ok(Secret(s.to_string()))
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config file {path}: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("config file {path}: {source}")]
    Parse { path: PathBuf, source: Box<toml::de::Error> },
    #[error("setting `{name}`: {reason}")]
    Invalid { name: &'static str, reason: String },
}

/// Declares `Settings` (resolved values), `SettingsLayer` (one source: file, or env + flags) and
/// `ModelArgs` (the model settings as the commands without a server take them) from a single list,
/// so a setting's doc, default, env var and flag cannot drift apart. `required` settings always have
/// a value; `optional` ones default to unset; `models` are the model paths (required) and `library`
/// the ONNX Runtime library (optional).
macro_rules! settings {
    (
        required { $( $(#[doc = $doc:literal])* $name:ident : $ty:ty = $default:expr, $env:literal; )* }
        models { $( $(#[doc = $mdoc:literal])* $mname:ident = $mdefault:expr, $menv:literal; )* }
        library { $(#[doc = $ldoc:literal])* $lname:ident, $lenv:literal; }
        optional { $( $(#[doc = $odoc:literal])* $oname:ident : $oty:ty, $oenv:literal; )* }
        secret { $( $(#[doc = $sdoc:literal])* $sname:ident : $sty:ty, $senv:literal; )* }
    ) => {
        /// Every server setting, resolved. `Settings::default()` is the embedded configuration
        /// `salm serve` runs on without a file.
        #[derive(Debug, Clone)]
        pub struct Settings {
            $( $(#[doc = $doc])* pub $name: $ty, )*
            $( $(#[doc = $mdoc])* pub $mname: PathBuf, )*
            $( $(#[doc = $odoc])* pub $oname: Option<$oty>, )*
            $(#[doc = $ldoc])* pub $lname: Option<PathBuf>,
            $( $(#[doc = $sdoc])* pub $sname: Option<$sty>, )*
        }

        impl Default for Settings {
            fn default() -> Self {
                Self {
                    $( $name: $default, )*
                    $( $mname: PathBuf::from($mdefault), )*
                    $( $oname: None, )*
                    $lname: None,
                    $( $sname: None, )*
                }
            }
        }

        /// One source of settings; unset fields leave the value below them in place.
        #[derive(Debug, Clone, Default, Deserialize, clap::Args)]
        #[serde(deny_unknown_fields)]
        pub struct SettingsLayer {
            $( $(#[doc = $doc])* #[arg(long, env = $env)] pub $name: Option<$ty>, )*
            $( $(#[doc = $mdoc])* #[arg(long, env = $menv)] pub $mname: Option<PathBuf>, )*
            $( $(#[doc = $odoc])* #[arg(long, env = $oenv)] pub $oname: Option<$oty>, )*
            $(#[doc = $ldoc])* #[arg(long, env = $lenv)] pub $lname: Option<PathBuf>,
            $( $(#[doc = $sdoc])* #[arg(skip)] pub $sname: Option<$sty>, )*
        }

        /// Where the models and the ONNX Runtime library are, for the commands that run models
        /// without a server (`salm eval`, `table`, `sim`, `demos`): the server's model settings,
        /// with the same flags, environment variables and defaults, and no file.
        #[derive(Debug, Clone, clap::Args)]
        pub struct ModelArgs {
            $( $(#[doc = $mdoc])* #[arg(long, env = $menv, default_value = $mdefault)] pub $mname: PathBuf, )*
            $(#[doc = $ldoc])* #[arg(long, env = $lenv)] pub $lname: Option<PathBuf>,
        }

        impl SettingsLayer {
            /// `self` with every field that `over` sets replaced.
            pub fn overlay(self, over: SettingsLayer) -> SettingsLayer {
                SettingsLayer {
                    $( $name: over.$name.or(self.$name), )*
                    $( $mname: over.$mname.or(self.$mname), )*
                    $( $oname: over.$oname.or(self.$oname), )*
                    $lname: over.$lname.or(self.$lname),
                    $( $sname: over.$sname.or(self.$sname), )*
                }
            }

            /// The secrets set in the environment (they have no flags).
            fn secrets_from_env() -> SettingsLayer {
                SettingsLayer {
                    $( $sname: std::env::var($senv).ok().map(|v| Secret(v)), )*
                    ..SettingsLayer::default()
                }
            }

            fn apply(self, base: Settings) -> Settings {
                Settings {
                    $( $name: self.$name.unwrap_or(base.$name), )*
                    $( $mname: self.$mname.unwrap_or(base.$mname), )*
                    $( $oname: self.$oname.or(base.$oname), )*
                    $lname: self.$lname.or(base.$lname),
                    $( $sname: self.$sname.or(base.$sname), )*
                }
            }
        }
    };
}

/// A command's lifetime by default: two control ticks, so one late or lost command is ridden out
/// and a second stops the base (Nav2's velocity smoother and twist_mux time their inputs out the
/// same way).
pub const DEFAULT_COMMAND_VALID_FOR_S: f64 = 2.0 * crowdsim::CONTROL_TICK_S;
/// The longest `rlnm_batch_wait_us`: a command's wait for a batch stays well inside a control tick.
pub const MAX_BATCH_WAIT_US: u64 = 20_000;

/// The longest lifetime a command may be given: a robot driving blind for longer is not stopped by
/// it in any useful sense.
pub const MAX_COMMAND_VALID_FOR_S: f64 = 10.0;

settings! {
    required {
        /// Address to listen on. Loopback by default: exposing a robot's controls is a decision.
        bind: SocketAddr = SocketAddr::from(([127, 0, 0, 1], 8080)), "SALM_BIND";
        /// Where memory lives: an SQLite file (created with its migrations if missing; WAL mode),
        /// also written `sqlite://PATH`, or a PostgreSQL database, `postgres://user@host/database`
        /// (migrated at start; the password is better left to `PGPASSWORD` or `~/.pgpass` than put
        /// on a command line).
        db: DbLocation = DbLocation::Sqlite(PathBuf::from("salm.db")), "SALM_DB";
        /// A connection must send a request's headers within this many milliseconds of opening (or of
        /// its previous response), or it is closed.
        header_timeout_ms: u64 = 10_000, "SALM_HEADER_TIMEOUT_MS";
        /// Most TCP connections open at once (a robot's WebSocket is one); a connection beyond it is
        /// closed at once and counted (`salm_connections_refused_total`).
        max_connections: usize = 8192, "SALM_MAX_CONNECTIONS";
        /// Deadline for one REST request, milliseconds (feedback may wait for an LLM parser).
        request_timeout_ms: u64 = 15_000, "SALM_REQUEST_TIMEOUT_MS";
        /// Largest REST request body, bytes (413 above it).
        body_limit_bytes: usize = 64 * 1024, "SALM_BODY_LIMIT_BYTES";
        /// Largest WebSocket frame or message, bytes: a larger one is not read, and the connection is
        /// closed with 1009 (message too big).
        ws_max_frame_bytes: usize = 1024 * 1024, "SALM_WS_MAX_FRAME_BYTES";
        /// Most humans one observation may carry.
        max_humans: usize = 256, "SALM_MAX_HUMANS";
        /// Longest feedback or opening request, in characters; at most
        /// `guidance::MAX_SENTENCE_CHARS`, the longest sentence the readers read whole.
        max_feedback_chars: usize = MAX_SENTENCE_CHARS, "SALM_MAX_FEEDBACK_CHARS";
        /// Most episodes active at once (503 above it).
        max_active_episodes: usize = 10_000, "SALM_MAX_ACTIVE_EPISODES";
        /// Mode of an episode that does not name one.
        default_mode: Mode = Mode::Realtime, "SALM_DEFAULT_MODE";
        /// Control period the navigators plan with, seconds.
        time_step_s: f64 = crowdsim::CONTROL_TICK_S, "SALM_TIME_STEP_S";
        /// How long a command stays valid, seconds (every command's `valid_for_s`): a base that has
        /// no newer command this long after one arrived stops. Two control ticks by default.
        command_valid_for_s: f64 = DEFAULT_COMMAND_VALID_FOR_S, "SALM_COMMAND_VALID_FOR_S";
        /// Capacity of the step writer's queue; steps beyond it are dropped and counted.
        step_queue: usize = 16_384, "SALM_STEP_QUEUE";
        /// Most steps written in one database transaction.
        step_batch: usize = 512, "SALM_STEP_BATCH";
        /// Least time between the starts of two step transactions, milliseconds: the steps of every
        /// episode that arrive meanwhile share one commit. 0: the next transaction starts as soon as
        /// the last ends. Below `step_flush_ms` (when that is set), or commands would wait for it.
        step_commit_ms: u64 = 20, "SALM_STEP_COMMIT_MS";
        /// Microseconds the RLNM's (and NaviSTAR's) inference thread may wait for more episodes'
        /// calls to join a batch, while they arrive faster than one per this: under load a batch of
        /// several costs far less per decision than each alone; a robot alone never waits. 0: take
        /// what has arrived.
        rlnm_batch_wait_us: u64 = 0, "SALM_RLNM_BATCH_WAIT_US";
        /// The loss window, milliseconds: no command leaves while one of its episode's steps
        /// submitted longer ago than this is not yet committed, so a crash loses at most the steps
        /// of the last this-many milliseconds of commands. When the database falls that far behind,
        /// commands wait for it (counted). 0: commands never wait, and a crash loses whatever the
        /// writer had not committed.
        step_flush_ms: u64 = 250, "SALM_STEP_FLUSH_MS";
        /// Capacity of one WebSocket's outbound queue (commands, guidance); a client that reads
        /// slower than that loses commands, counted.
        ws_outbox: usize = 64, "SALM_WS_OUTBOX";
        /// Feedback sentences one episode may have waiting for its parser (503 above it).
        feedback_queue: usize = 8, "SALM_FEEDBACK_QUEUE";
        /// Viewers one episode's watch stream (`/v1/episodes/{id}/watch`) takes at once (503 above it).
        max_watchers_per_episode: usize = 32, "SALM_MAX_WATCHERS_PER_EPISODE";
        /// A viewer of the watch stream that has not taken a frame for this long, milliseconds
        /// (it stopped reading, and its connection's buffers are full), is closed with 1008, so
        /// stalled viewers never hold the places of the ones who read.
        watch_send_timeout_ms: u64 = 5000, "SALM_WATCH_SEND_TIMEOUT_MS";
        /// How long, milliseconds, an episode stays this replica's after its last lease renewal
        /// (renewed every quarter of it). Replicas sharing one database take over the episodes of
        /// one that died after this long; a call for an episode another live replica runs waits
        /// at most this long before it is redirected there.
        lease_ms: u64 = 2000, "SALM_LEASE_MS";
        /// On SIGINT or SIGTERM, `/readyz` answers 503 for this long while everything else is still
        /// served, so that a load balancer stops sending robots here before the listener closes.
        shutdown_drain_ms: u64 = 2000, "SALM_SHUTDOWN_DRAIN_MS";
        /// Feedback sentences one episode accepts per minute, on average (REST and WebSocket
        /// together; 429 / `rate_limited` above it).
        feedback_per_minute: u32 = 60, "SALM_FEEDBACK_PER_MINUTE";
        /// Sentences one episode may send in a burst before the per-minute rate applies.
        feedback_burst: u32 = 10, "SALM_FEEDBACK_BURST";
        /// Frames one WebSocket connection is read a second, on average, and at once after a quiet
        /// second: beyond it the server stops reading that socket until the allowance refills, so a
        /// client flooding frames slows only itself. Well above any robot's control rate.
        ws_frames_per_s: u32 = 100, "SALM_WS_FRAMES_PER_S";
        /// An active episode with no WebSocket and no call for this long, seconds, is ended (its
        /// memory is kept); 0 keeps episodes until they are ended.
        episode_idle_s: u64 = 3600, "SALM_EPISODE_IDLE_S";
        /// Ended episodes older than this many days are deleted with their steps, feedback and
        /// guidance versions (checked hourly); `0` keeps everything.
        retention_days: u32 = 0, "SALM_RETENTION_DAYS";
        /// Active episodes one client address may hold (429 above it; `0` no limit).
        max_episodes_per_client: usize = 1000, "SALM_MAX_EPISODES_PER_CLIENT";
        /// Episodes one client address may create per minute, on average, in bursts of up to a
        /// minute's worth (429 with `Retry-After` above it; `0` no limit).
        creations_per_minute_per_client: u32 = 600, "SALM_CREATIONS_PER_MINUTE_PER_CLIENT";
    }
    models {
        /// The guidance-conditioned RLNM (methods `sa-rlnm`, `sa-lfm`, `salm`); relative paths are
        /// relative to the working directory. A missing file makes those methods unavailable.
        rlnm_model = DEFAULT_RLNM_MODEL, "SALM_RLNM_MODEL";
        /// The NaviSTAR model (method `navistar`).
        navistar_model = DEFAULT_NAVISTAR_MODEL, "SALM_NAVISTAR_MODEL";
        /// The CADRL value network (method `cadrl`).
        cadrl_model = DEFAULT_CADRL_MODEL, "SALM_CADRL_MODEL";
        /// The SRNN policy (method `srnn`).
        srnn_model = DEFAULT_SRNN_MODEL, "SALM_SRNN_MODEL";
    }
    library {
        /// The ONNX Runtime shared library (`libonnxruntime.so.*` from the `onnxruntime` wheel).
        /// Unset: `ORT_DYLIB_PATH`.
        ort_library, "SALM_ORT_LIBRARY";
    }
    optional {
        /// Method of an episode that does not name one. Unset: `salm`, or `orca-social` when the RLNM model
        /// could not be loaded (the log says why).
        default_method: Method, "SALM_DEFAULT_METHOD";
        /// Base URL clients reach this server at (for `ws_url`), e.g. `http://robot-gw:8080`.
        /// Unset: taken from the request's `Host` header.
        public_url: String, "SALM_PUBLIC_URL";
        /// Base URL this replica can be reached at directly, e.g. `http://10.0.0.5:8080`, given
        /// in redirects to the episodes it runs when several replicas share one database. Unset:
        /// `http://` and the bound address, unless that is a wildcard (`0.0.0.0`), when
        /// redirects to this replica name no address (503 `elsewhere`).
        replica_url: String, "SALM_REPLICA_URL";
        /// A file holding the admin token (its first line), for deployments that keep secrets in
        /// files; used when `admin_token` is not set.
        admin_token_file: PathBuf, "SALM_ADMIN_TOKEN_FILE";
        /// Origin allowed by CORS (`*` for any). Unset: CORS off.
        cors_allow_origin: String, "SALM_CORS_ALLOW_ORIGIN";
    }
    secret {
        /// Token for `GET /v1/episodes` (listing) and reading or ending any episode; from the file
        /// or `SALM_ADMIN_TOKEN`, never a flag. Unset: no listing.
        admin_token: Secret, "SALM_ADMIN_TOKEN";
        /// When set, creating an episode needs this token (or the admin token) as
        /// `Authorization: Bearer`, for deployments that do not let anyone start robots; from the
        /// file or `SALM_CREATE_TOKEN`, never a flag. Unset: anyone who reaches the server may.
        create_token: Secret, "SALM_CREATE_TOKEN";
    }
}

impl Settings {
    /// The step writer's loss window (`step_flush_ms`); `None` when it is 0 (commands never wait).
    pub fn step_flush(&self) -> Option<std::time::Duration> {
        (self.step_flush_ms > 0).then(|| std::time::Duration::from_millis(self.step_flush_ms))
    }

    /// Defaults, then the TOML file (if any), then `cli` (environment and flags, as clap read them).
    pub fn load(file: Option<&Path>, cli: SettingsLayer) -> Result<Settings, ConfigError> {
        let from_file = match file {
            Some(path) => Self::read_file(path)?,
            None => SettingsLayer::default(),
        };
        let mut settings =
            from_file.overlay(SettingsLayer::secrets_from_env()).overlay(cli).apply(Settings::default());
        if settings.admin_token.is_none()
            && let Some(path) = &settings.admin_token_file
        {
            let text = std::fs::read_to_string(path)
                .map_err(|source| ConfigError::Read { path: path.clone(), source })?;
            let token = text.lines().next().unwrap_or_default().trim().to_string();
            if token.is_empty() {
                return Err(ConfigError::Invalid {
                    name: "admin_token_file",
                    reason: format!("{} holds no token on its first line", path.display()),
                });
            }
            settings.admin_token = Some(Secret(token));
        }
        settings.check()?;
        Ok(settings)
    }

    fn read_file(path: &Path) -> Result<SettingsLayer, ConfigError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| ConfigError::Read { path: path.to_path_buf(), source })?;
        toml::from_str(&text)
            .map_err(|source| ConfigError::Parse { path: path.to_path_buf(), source: Box::new(source) })
    }

    /// Ranges that would make the server unusable rather than merely strict.
    pub fn check(&self) -> Result<(), ConfigError> {
        let invalid =
            |name: &'static str, reason: &str| Err(ConfigError::Invalid { name, reason: reason.to_string() });
        if self.request_timeout_ms == 0 {
            return invalid("request_timeout_ms", "must be positive");
        }
        if self.header_timeout_ms == 0 {
            return invalid("header_timeout_ms", "must be positive");
        }
        if self.body_limit_bytes < 1024 {
            return invalid("body_limit_bytes", "must be at least 1024");
        }
        if self.ws_max_frame_bytes < 1024 {
            return invalid("ws_max_frame_bytes", "must be at least 1024");
        }
        if !(self.time_step_s.is_finite() && self.time_step_s > 0.0) {
            return invalid("time_step_s", "must be a positive number of seconds");
        }
        if !(self.command_valid_for_s.is_finite()
            && self.command_valid_for_s > 0.0
            && self.command_valid_for_s <= MAX_COMMAND_VALID_FOR_S)
        {
            return invalid("command_valid_for_s", "must be in (0, 10] seconds");
        }
        if self.rlnm_batch_wait_us > MAX_BATCH_WAIT_US {
            return invalid("rlnm_batch_wait_us", "must be at most 20000 (20 ms)");
        }
        for (name, v) in [
            ("step_queue", self.step_queue),
            ("step_batch", self.step_batch),
            ("ws_outbox", self.ws_outbox),
            ("feedback_queue", self.feedback_queue),
            ("max_watchers_per_episode", self.max_watchers_per_episode),
            ("feedback_per_minute", self.feedback_per_minute as usize),
            ("feedback_burst", self.feedback_burst as usize),
            ("ws_frames_per_s", self.ws_frames_per_s as usize),
            ("max_active_episodes", self.max_active_episodes),
            ("max_connections", self.max_connections),
        ] {
            if v == 0 {
                return invalid(name, "must be at least 1");
            }
        }
        for (name, url) in [("public_url", &self.public_url), ("replica_url", &self.replica_url)] {
            if let Some(url) = url
                && !(url.starts_with("http://") || url.starts_with("https://"))
            {
                return invalid(name, "must start with http:// or https://");
            }
        }
        if self.watch_send_timeout_ms == 0 {
            return invalid("watch_send_timeout_ms", "must be positive");
        }
        if let Some(origin) = &self.cors_allow_origin
            && let Err(reason) = check_origin(origin)
        {
            return invalid("cors_allow_origin", &reason);
        }
        if self.step_flush_ms > 0 && self.step_commit_ms >= self.step_flush_ms {
            return invalid("step_commit_ms", "must be below step_flush_ms (or step_flush_ms 0)");
        }
        if self.lease_ms < 100 {
            return invalid("lease_ms", "must be at least 100");
        }
        // An empty token would open everything to a caller who sends an empty one.
        for (name, secret) in [("admin_token", &self.admin_token), ("create_token", &self.create_token)] {
            if secret.as_ref().is_some_and(|s| s.0.trim().is_empty()) {
                return invalid(name, "is empty: set a token, or leave the setting out");
            }
        }
        if self.max_feedback_chars > MAX_SENTENCE_CHARS {
            return invalid("max_feedback_chars", &format!("must be at most {MAX_SENTENCE_CHARS}"));
        }
        Ok(())
    }
}

/// A CORS origin as browsers send it: `*`, or `scheme://host[:port]` with nothing after.
fn check_origin(origin: &str) -> Result<(), String> {
    if origin == "*" {
        return Ok(());
    }
    let shown = origin.escape_debug();
    let Some((scheme, rest)) = origin.split_once("://") else {
        return Err(format!(
            "\"{shown}\" is not an origin: expected `*` or `scheme://host[:port]`, e.g. `https://console.example.org`"
        ));
    };
    let (host, port) = match rest.rsplit_once(':') {
        Some((host, port)) if !host.ends_with(']') || rest.starts_with('[') => (host, Some(port)),
        _ => (rest, None),
    };
    let scheme_ok =
        !scheme.is_empty() && scheme.chars().all(|c| c.is_ascii_alphanumeric() || "+-.".contains(c));
    let host_ok = !host.is_empty() && host.chars().all(|c| c.is_ascii_alphanumeric() || "-.[]:".contains(c));
    let port_ok = port.is_none_or(|p| p.parse::<u16>().is_ok());
    if scheme_ok && host_ok && port_ok {
        Ok(())
    } else {
        Err(format!(
            "\"{shown}\" is not an origin: expected `*` or `scheme://host[:port]` with no path, e.g. `https://console.example.org`"
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_malformed_cors_origin_is_refused_naming_the_setting() {
        for good in ["*", "https://console.example.org", "http://127.0.0.1:8080", "http://[::1]:3000"] {
            assert_eq!(check_origin(good), Ok(()), "{good}");
        }
        for bad in [
            "console.example.org",
            "https://x.org/path",
            "https://",
            "http://a b",
            "https://x.org:99999",
            "ht tp://x",
        ] {
            let s = Settings { cors_allow_origin: Some(bad.to_string()), ..Default::default() };
            let e = s.check().unwrap_err().to_string();
            assert!(e.starts_with("setting `cors_allow_origin`: "), "{bad}: {e}");
        }
    }

    #[test]
    fn the_embedded_defaults_bind_to_loopback_and_pass_their_own_checks() {
        let s = Settings::default();
        assert!(s.bind.ip().is_loopback());
        s.check().unwrap();
    }

    #[test]
    fn a_feedback_limit_above_the_longest_sentence_the_readers_read_is_refused() {
        let mut s = Settings::default();
        assert_eq!(s.max_feedback_chars, MAX_SENTENCE_CHARS);
        s.max_feedback_chars = MAX_SENTENCE_CHARS + 1;
        let e = s.check().unwrap_err().to_string();
        assert_eq!(e, format!("setting `max_feedback_chars`: must be at most {MAX_SENTENCE_CHARS}"));
        s.max_feedback_chars = 500;
        s.check().unwrap();
    }

    #[test]
    fn a_batch_wait_beyond_twenty_milliseconds_is_refused() {
        let mut s = Settings { rlnm_batch_wait_us: MAX_BATCH_WAIT_US + 1, ..Settings::default() };
        let e = s.check().unwrap_err().to_string();
        assert_eq!(e, "setting `rlnm_batch_wait_us`: must be at most 20000 (20 ms)");
        s.rlnm_batch_wait_us = MAX_BATCH_WAIT_US;
        s.check().unwrap();
    }

    #[test]
    fn a_commit_interval_as_long_as_the_loss_window_is_refused() {
        let mut s = Settings::default();
        s.step_commit_ms = s.step_flush_ms;
        let e = s.check().unwrap_err().to_string();
        assert_eq!(e, "setting `step_commit_ms`: must be below step_flush_ms (or step_flush_ms 0)");
        s.step_flush_ms = 0;
        s.check().unwrap();
    }

    #[test]
    fn flags_win_over_the_file_and_the_file_over_defaults() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("salm.toml");
        std::fs::write(&path, "db = \"from-file.db\"\nmax_humans = 10\n").unwrap();
        let cli = SettingsLayer { max_humans: Some(20), ..Default::default() };
        let s = Settings::load(Some(&path), cli).unwrap();
        assert_eq!(s.db, DbLocation::Sqlite(PathBuf::from("from-file.db")));
        assert_eq!(s.max_humans, 20);
        assert_eq!(s.ws_max_frame_bytes, 1024 * 1024);
    }

    #[test]
    fn an_unknown_key_in_the_file_is_an_error_not_a_silent_default() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("salm.toml");
        std::fs::write(&path, "bnd = \"0.0.0.0:1\"\n").unwrap();
        assert!(matches!(
            Settings::load(Some(&path), SettingsLayer::default()),
            Err(ConfigError::Parse { .. })
        ));
    }

    #[test]
    fn the_admin_token_has_no_flag_and_can_come_from_a_file() {
        use clap::Parser;
        #[derive(clap::Parser)]
        struct Cli {
            #[command(flatten)]
            settings: SettingsLayer,
        }
        assert!(Cli::try_parse_from(["salm", "--admin-token", "hunter2"]).is_err(), "no flag to show in ps");
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("admin-token");
        std::fs::write(&path, "s3cret\n").unwrap();
        let cli = Cli::try_parse_from(["salm", "--admin-token-file", path.to_str().unwrap()]).unwrap();
        let s = Settings::load(None, cli.settings).unwrap();
        assert_eq!(s.admin_token, Some(Secret("s3cret".into())));
        std::fs::write(&path, "\n").unwrap();
        let cli = Cli::try_parse_from(["salm", "--admin-token-file", path.to_str().unwrap()]).unwrap();
        let err = Settings::load(None, cli.settings).unwrap_err().to_string();
        assert!(err.contains("admin_token_file"), "{err}");
    }

    #[test]
    fn an_empty_admin_or_create_token_is_refused_from_the_file_and_the_environment() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("salm.toml");
        for (text, name) in [
            ("admin_token = \"\"\n", "admin_token"),
            ("admin_token = \"  \"\n", "admin_token"),
            ("create_token = \"\"\n", "create_token"),
        ] {
            std::fs::write(&path, text).unwrap();
            let err = Settings::load(Some(&path), SettingsLayer::default()).unwrap_err().to_string();
            assert!(err.contains(&format!("`{name}`")) && err.contains("empty"), "{text}: {err}");
        }
        // The environment's value is the same `Secret` the file gives; `check` sees it alike.
        let s = Settings { admin_token: Some(Secret("\t".into())), ..Default::default() };
        assert!(s.check().unwrap_err().to_string().contains("`admin_token`"));
    }

    #[test]
    fn the_commands_without_a_server_take_the_servers_model_flags_and_defaults() {
        use clap::Parser;
        #[derive(clap::Parser)]
        struct Harness {
            #[command(flatten)]
            models: ModelArgs,
        }
        #[derive(clap::Parser)]
        struct Serve {
            #[command(flatten)]
            settings: SettingsLayer,
        }
        let set = [
            "--rlnm-model=a.onnx",
            "--navistar-model=b.onnx",
            "--cadrl-model=c.onnx",
            "--srnn-model=d.onnx",
            "--ort-library=libonnxruntime.so",
        ];
        for args in [&[][..], &set[..]] {
            let argv = || std::iter::once("salm").chain(args.iter().copied());
            let m = Harness::try_parse_from(argv()).unwrap().models;
            let s = Settings::load(None, Serve::try_parse_from(argv()).unwrap().settings).unwrap();
            assert_eq!(
                (m.rlnm_model, m.navistar_model, m.cadrl_model, m.srnn_model, m.ort_library),
                (s.rlnm_model, s.navistar_model, s.cadrl_model, s.srnn_model, s.ort_library),
                "{args:?}"
            );
        }
    }

    #[test]
    fn the_admin_token_never_shows_in_debug_output() {
        let s = Settings { admin_token: Some(Secret("hunter2".into())), ..Default::default() };
        assert!(!format!("{s:?}").contains("hunter2"));
    }
}
