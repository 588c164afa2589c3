//! A client of the SALM service, as a robot would use it: REST to create, steer and end an episode,
//! the episode WebSocket to stream observations and read commands. `episode` drives one simulated
//! robot through a whole crowdsim episode with it (`salm robot`, the integration tests); `load`
//! runs many at once against a clock (`salm loadtest`); `demo` drives one episode for ever, scene
//! after scene in real time, for a person to watch (`salm demo`).
//!
//! This module decodes what the server sends into its own client-side types and refuses anything
//! that does not fit, naming what was wrong; it never trusts a velocity it has not checked. It
//! knows the server only through HTTP and JSON, never through the server's own types.

pub mod demo;
pub mod episode;
pub mod flood;
pub mod load;
pub mod watch;

use std::collections::BTreeMap;
use std::time::Duration;

use crowdsim::env::Env;
use crowdsim::language::UtteranceKind;
use crowdsim::{Guidance, Observation, Point, Task};
use futures_util::{SinkExt, StreamExt};
use reqwest::{Method, StatusCode};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use tokio_tungstenite::tungstenite::{self, Message, client::IntoClientRequest};

type WsStream = tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// Each WebSocket's read buffer, bytes. The protocol layer zero-fills the buffer's free part before
/// every read: at its default (128 KiB) that was a quarter of `salm loadtest`'s CPU with 1,000
/// robots. A command is a few hundred bytes; a larger frame is read in several reads.
const WS_READ_BUFFER_BYTES: usize = 8 * 1024;

/// Error messages a report (the robots', the flooders', the viewers') keeps; the rest are only
/// counted.
const ERROR_SAMPLES: usize = 10;

#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    #[error("server URL `{url}`: {reason}")]
    Url { url: String, reason: String },
    #[error("{what}: request failed: {source}")]
    Http { what: String, source: reqwest::Error },
    #[error("{what}: server answered {status} `{code}`: {message}")]
    Status { what: String, status: u16, code: String, message: String },
    #[error("{what}: unexpected answer from the server: {reason}")]
    BadAnswer { what: String, reason: String },
    #[error("{what}: WebSocket failed: {source}")]
    WebSocket { what: String, source: Box<tungstenite::Error> },
    #[error("{what}: the server closed the WebSocket{reason}")]
    Closed { what: String, code: Option<u16>, reason: String },
    #[error("{what}: no answer within {after:?}")]
    Timeout { what: String, after: Duration },
    #[error("the WebSocket was lost ({cause}); {attempts} attempts to reconnect over {after:?} failed")]
    Lost { after: Duration, attempts: u32, cause: Box<ClientError> },
    #[error("{what}: the server refused a frame: `{code}`: {message}")]
    Refused { what: String, code: String, message: String },
    #[error("simulator: {0}")]
    Env(#[from] crowdsim::env::EnvError),
}

/// Close codes after which a new connection would not help: the frame was too big (1009), or a
/// newer connection took the episode over or the episode ended (4000).
const FINAL_CLOSE_CODES: [u16; 2] = [1009, 4000];

impl ClientError {
    /// Whether this is the connection failing rather than the server refusing: the socket dropped
    /// or timed out, the server went away (1001, a restart), or an upgrade met a gateway with no
    /// server behind it (5xx). A robot reconnects after these and only these.
    pub fn is_connection_lost(&self) -> bool {
        match self {
            ClientError::Timeout { .. } => true,
            ClientError::Closed { code, .. } => !code.is_some_and(|c| FINAL_CLOSE_CODES.contains(&c)),
            ClientError::WebSocket { source, .. } => match source.as_ref() {
                tungstenite::Error::Http(resp) => resp.status().is_server_error(),
                tungstenite::Error::Url(_) | tungstenite::Error::Capacity(_) => false,
                _ => true,
            },
            _ => false,
        }
    }
}

/// How a client waits between attempts to reconnect: `first`, doubling up to `max`, each wait
/// drawn from its upper half (so that a fleet dropped at once does not come back at once), until
/// `give_up_after` has passed since the connection was lost.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Backoff {
    pub first: Duration,
    pub max: Duration,
    pub give_up_after: Duration,
}

impl Default for Backoff {
    /// Long enough to ride out a replica's restart or a load balancer's failover.
    fn default() -> Self {
        Backoff {
            first: Duration::from_millis(100),
            max: Duration::from_secs(2),
            give_up_after: Duration::from_secs(30),
        }
    }
}

impl Backoff {
    /// The wait before attempt `attempt` (0-based).
    pub fn delay(&self, attempt: u32) -> Duration {
        let full = self.first.saturating_mul(1u32 << attempt.min(16)).min(self.max);
        full.mul_f64(rand::random_range(0.5..=1.0))
    }
}

/// What the robot asks for when it creates an episode (the `POST /v1/episodes` body).
#[derive(Debug, Clone, Serialize)]
pub struct NewEpisode {
    pub task: Task,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub request: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub user_id: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub landmarks: Option<BTreeMap<String, Point>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub method: Option<String>,
    /// The robot's kinematics, when it is not a holonomic one with the default limits.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub kinematics: Option<crowdsim::Kinematics>,
}

impl NewEpisode {
    /// The episode a fresh `env` asks for: its opening request, landmarks and user. Returns the
    /// other sentences the env has said so far, still to be said.
    pub fn for_env(env: &mut Env, method: Option<String>) -> (NewEpisode, Vec<String>) {
        let mut request = None;
        let mut rest = Vec::new();
        for u in env.take_utterances() {
            match u.kind {
                UtteranceKind::Request if request.is_none() => request = Some(u.text),
                _ => rest.push(u.text),
            }
        }
        let landmarks = env.landmarks().clone();
        let body = NewEpisode {
            task: env.task(),
            request,
            user_id: env.user_id(),
            landmarks: (!landmarks.is_empty()).then_some(landmarks),
            method,
            kinematics: (*env.kinematics() != crowdsim::Kinematics::default()).then_some(*env.kinematics()),
        };
        (body, rest)
    }
}

/// The `201` answer to a create.
#[derive(Debug, Clone, Deserialize)]
pub struct Created {
    pub id: String,
    pub token: String,
    /// The read-only token, for links that watch (absent from servers before it existed).
    #[serde(default)]
    pub watch_token: Option<String>,
    pub guidance: Guidance,
    pub ws_url: String,
    pub method: String,
    #[serde(default)]
    pub understood: Option<String>,
}

/// The answer to `POST /v1/episodes/{id}/feedback`.
#[derive(Debug, Clone, Deserialize)]
pub struct FeedbackAnswer {
    pub guidance: Guidance,
    pub understood: String,
    pub changed: Vec<String>,
}

/// The episode's counters, from `GET /v1/episodes/{id}`.
#[derive(Debug, Clone, Default, Deserialize)]
pub struct ServerCounters {
    pub observations: u64,
    pub commands: u64,
    pub dropped_observations: u64,
    pub dropped_commands: u64,
    pub rejected_frames: u64,
}

#[derive(Debug, Clone, Deserialize)]
struct EpisodeView {
    #[serde(default)]
    counters: Option<ServerCounters>,
}

#[derive(Debug, Deserialize)]
struct ErrorBody {
    error: ErrorDetail,
}

#[derive(Debug, Deserialize)]
struct ErrorDetail {
    code: String,
    message: String,
}

/// A `command` frame: the velocity for one observation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CommandFrame {
    pub seq: u64,
    pub t: f64,
    pub vx: f64,
    pub vy: f64,
    /// The body-frame twist (REP-103): what a base executes.
    pub linear_x: f64,
    pub linear_y: f64,
    pub angular_z: f64,
    /// Seconds from its arrival after which a base without a newer command stops.
    pub valid_for_s: f64,
    pub method: String,
    pub guidance_version: u32,
    pub safety: String,
    pub latency_us: u64,
}

/// A `guidance` frame: the guidance in force, and what feedback was understood as.
#[derive(Debug, Clone, Deserialize)]
pub struct GuidanceFrame {
    pub guidance: Guidance,
    #[serde(default)]
    pub understood: Option<String>,
    pub changed: Vec<String>,
}

#[derive(Debug, Clone, Deserialize)]
pub struct ErrorFrame {
    pub code: String,
    pub message: String,
}

/// A frame from the server, by its `type`.
#[derive(Debug, Clone, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ServerFrame {
    Command(CommandFrame),
    Guidance(GuidanceFrame),
    Error(ErrorFrame),
}

/// REST access to one server.
#[derive(Debug, Clone)]
pub struct Api {
    http: reqwest::Client,
    base: String,
}

impl Api {
    /// `base` is the server's root URL, e.g. `http://127.0.0.1:8080`.
    pub fn new(base: &str) -> Result<Api, ClientError> {
        let url = reqwest::Url::parse(base)
            .map_err(|e| ClientError::Url { url: base.to_string(), reason: e.to_string() })?;
        if !matches!(url.scheme(), "http" | "https") {
            return Err(ClientError::Url {
                url: base.to_string(),
                reason: "must be http:// or https://".into(),
            });
        }
        let http = reqwest::Client::builder()
            .timeout(Duration::from_secs(30))
            .build()
            .map_err(|source| ClientError::Http { what: "building the HTTP client".into(), source })?;
        Ok(Api { http, base: base.trim_end_matches('/').to_string() })
    }

    /// The server's host, as parsed (for the load tool's loopback check).
    pub fn host(&self) -> Option<String> {
        reqwest::Url::parse(&self.base).ok().and_then(|u| u.host_str().map(str::to_string))
    }

    fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    pub async fn healthz(&self) -> Result<(), ClientError> {
        self.call::<serde_json::Value>(Method::GET, "/healthz", None, None, StatusCode::OK).await.map(|_| ())
    }

    /// Creates an episode; sends `SALM_CREATE_TOKEN` as the bearer token when it is set (a server
    /// with `create_token` requires it).
    pub async fn create(&self, body: &NewEpisode) -> Result<Created, ClientError> {
        let body = serde_json::to_value(body).expect("a create request is plain data");
        let token = std::env::var("SALM_CREATE_TOKEN").ok().filter(|t| !t.is_empty());
        self.call(Method::POST, "/v1/episodes", token.as_deref(), Some(&body), StatusCode::CREATED).await
    }

    pub async fn feedback(&self, id: &str, token: &str, text: &str) -> Result<FeedbackAnswer, ClientError> {
        let body = serde_json::json!({ "text": text });
        let path = format!("/v1/episodes/{id}/feedback");
        self.call(Method::POST, &path, Some(token), Some(&body), StatusCode::OK).await
    }

    pub async fn counters(&self, id: &str, token: &str) -> Result<ServerCounters, ClientError> {
        let path = format!("/v1/episodes/{id}");
        let view: EpisodeView = self.call(Method::GET, &path, Some(token), None, StatusCode::OK).await?;
        view.counters.ok_or(ClientError::BadAnswer {
            what: format!("GET {path}"),
            reason: "an active episode without counters".into(),
        })
    }

    pub async fn delete(&self, id: &str, token: &str) -> Result<(), ClientError> {
        let path = format!("/v1/episodes/{id}");
        self.call::<serde_json::Value>(Method::DELETE, &path, Some(token), None, StatusCode::ACCEPTED)
            .await
            .map(|_| ())
    }

    /// One request; the answer as `T` when its status is `want`, else an error naming the call.
    async fn call<T: DeserializeOwned>(
        &self,
        method: Method,
        path: &str,
        token: Option<&str>,
        body: Option<&serde_json::Value>,
        want: StatusCode,
    ) -> Result<T, ClientError> {
        let what = format!("{method} {path}");
        let mut req = self.http.request(method, self.url(path));
        if let Some(token) = token {
            req = req.bearer_auth(token);
        }
        if let Some(body) = body {
            req = req.json(body);
        }
        let resp = req.send().await.map_err(http(&what))?;
        expect(resp, want, &what).await
    }
}

fn http(what: &str) -> impl FnOnce(reqwest::Error) -> ClientError + '_ {
    move |source| ClientError::Http { what: what.to_string(), source }
}

/// The body of `resp` as `T` when the status is `want`; otherwise the server's JSON error, or a
/// description of what came back instead.
async fn expect<T: DeserializeOwned>(
    resp: reqwest::Response,
    want: StatusCode,
    what: &str,
) -> Result<T, ClientError> {
    let status = resp.status();
    let text = resp.text().await.map_err(http(what))?;
    if status != want {
        return Err(match serde_json::from_str::<ErrorBody>(&text) {
            Ok(body) => ClientError::Status {
                what: what.to_string(),
                status: status.as_u16(),
                code: body.error.code,
                message: body.error.message,
            },
            Err(_) => ClientError::BadAnswer {
                what: what.to_string(),
                reason: format!("status {status} (expected {want}) with body {}", excerpt(&text)),
            },
        });
    }
    serde_json::from_str(&text).map_err(|e| ClientError::BadAnswer {
        what: what.to_string(),
        reason: format!("{e} in {}", excerpt(&text)),
    })
}

fn excerpt(text: &str) -> String {
    const MAX: usize = 200;
    match text.char_indices().nth(MAX) {
        Some((i, _)) => format!("`{}...`", &text[..i]),
        None => format!("`{text}`"),
    }
}

/// One episode's WebSocket.
pub struct Stream {
    ws: WsStream,
    /// How long to wait for any one frame before calling the server unresponsive.
    pub frame_timeout: Duration,
}

impl Stream {
    /// Connects to `ws_url` with the episode token; returns the stream and the guidance the server
    /// states first.
    pub async fn connect(
        ws_url: &str,
        token: &str,
        frame_timeout: Duration,
    ) -> Result<(Stream, GuidanceFrame), ClientError> {
        let what = "opening the episode WebSocket";
        let ws = open_ws(ws_url, token, frame_timeout, what).await?;
        let mut stream = Stream { ws, frame_timeout };
        match stream.next("the first frame after connecting").await? {
            ServerFrame::Guidance(g) => Ok((stream, g)),
            other => Err(ClientError::BadAnswer {
                what: what.into(),
                reason: format!("the first frame should state the guidance, got {other:?}"),
            }),
        }
    }

    pub async fn send_observation(&mut self, obs: &Observation) -> Result<(), ClientError> {
        self.send_text(observation_frame(obs), "sending an observation").await
    }

    pub async fn send_feedback(&mut self, text: &str) -> Result<(), ClientError> {
        let frame = serde_json::json!({ "type": "feedback", "text": text }).to_string();
        self.send_text(frame, "sending feedback").await
    }

    async fn send_text(&mut self, text: String, what: &str) -> Result<(), ClientError> {
        send_text(&mut self.ws, text, what).await
    }

    /// The next frame from the server, within `frame_timeout`.
    pub async fn next(&mut self, what: &str) -> Result<ServerFrame, ClientError> {
        let timeout = self.frame_timeout;
        tokio::time::timeout(timeout, self.next_untimed(what))
            .await
            .map_err(|_| ClientError::Timeout { what: what.into(), after: timeout })?
    }

    /// The next frame, however long it takes (for callers that race it against their own clock).
    pub async fn next_untimed(&mut self, what: &str) -> Result<ServerFrame, ClientError> {
        read_frame(&mut self.ws, what).await
    }

    /// The stream in two halves, so that one task sends while another reads: a client that sends
    /// without waiting for answers.
    pub fn split(self) -> (StreamSender, StreamReader) {
        let (sink, source) = self.ws.split();
        (StreamSender { sink }, StreamReader { source })
    }

    /// Closes the connection politely; errors are ignored (the episode may already be gone).
    pub async fn close(mut self) {
        let _ = self.ws.close(None).await;
    }
}

/// Opens the WebSocket at `url` with the bearer `token`, within `timeout`. A redirect (another
/// replica runs the episode: 307 with its address) is followed once; the next connection starts
/// from `url` again, so a robot behind a load balancer stays behind it.
pub(super) async fn open_ws(
    url: &str,
    token: &str,
    timeout: Duration,
    what: &str,
) -> Result<WsStream, ClientError> {
    match open_ws_once(url, token, timeout, what).await {
        Err(ClientError::WebSocket { source, .. })
            if let tungstenite::Error::Http(resp) = source.as_ref()
                && resp.status().is_redirection()
                && let Some(target) =
                    resp.headers().get("location").and_then(|v| v.to_str().ok()).and_then(ws_location) =>
        {
            open_ws_once(&target, token, timeout, what).await
        }
        other => other,
    }
}

/// A redirect's `Location` (`http(s)://…`) as the WebSocket URL to open (`ws(s)://…`).
fn ws_location(location: &str) -> Option<String> {
    if let Some(rest) = location.strip_prefix("http://") {
        Some(format!("ws://{rest}"))
    } else if let Some(rest) = location.strip_prefix("https://") {
        Some(format!("wss://{rest}"))
    } else if location.starts_with("ws://") || location.starts_with("wss://") {
        Some(location.to_string())
    } else {
        None
    }
}

async fn open_ws_once(
    url: &str,
    token: &str,
    timeout: Duration,
    what: &str,
) -> Result<WsStream, ClientError> {
    let mut req = url.into_client_request().map_err(|e| ClientError::BadAnswer {
        what: what.into(),
        reason: format!("WebSocket URL `{url}`: {e}"),
    })?;
    let auth = format!("Bearer {token}").parse().map_err(|_| ClientError::BadAnswer {
        what: what.into(),
        reason: "token is not a header value".into(),
    })?;
    req.headers_mut().insert("authorization", auth);
    let config = tungstenite::protocol::WebSocketConfig::default().read_buffer_size(WS_READ_BUFFER_BYTES);
    // A robot's loop sends an observation and waits for its command: no write may wait for
    // Nagle's algorithm to gather more.
    let connect = tokio_tungstenite::connect_async_with_config(req, Some(config), true);
    let (ws, _) = tokio::time::timeout(timeout, connect)
        .await
        .map_err(|_| ClientError::Timeout { what: what.into(), after: timeout })?
        .map_err(|e| ClientError::WebSocket { what: what.into(), source: Box::new(e) })?;
    Ok(ws)
}

/// The sending half of a split `Stream`.
pub struct StreamSender {
    sink: futures_util::stream::SplitSink<WsStream, Message>,
}

impl StreamSender {
    pub async fn send_observation(&mut self, obs: &Observation) -> Result<(), ClientError> {
        send_text(&mut self.sink, observation_frame(obs), "sending an observation").await
    }

    /// Closes the connection politely; errors are ignored (the episode may already be gone).
    pub async fn close(mut self) {
        let _ = self.sink.close().await;
    }
}

/// The reading half of a split `Stream`.
pub struct StreamReader {
    source: futures_util::stream::SplitStream<WsStream>,
}

impl StreamReader {
    /// The next frame, however long it takes.
    pub async fn next_untimed(&mut self, what: &str) -> Result<ServerFrame, ClientError> {
        read_frame(&mut self.source, what).await
    }
}

async fn send_text<S>(sink: &mut S, text: String, what: &str) -> Result<(), ClientError>
where
    S: futures_util::Sink<Message, Error = tungstenite::Error> + Unpin,
{
    sink.send(Message::Text(text.into()))
        .await
        .map_err(|e| ClientError::WebSocket { what: what.into(), source: Box::new(e) })
}

/// The next server frame from `source`; pings and pongs are skipped, anything else that is not a
/// JSON text frame is an error.
async fn read_frame<S>(source: &mut S, what: &str) -> Result<ServerFrame, ClientError>
where
    S: futures_util::Stream<Item = Result<Message, tungstenite::Error>> + Unpin,
{
    loop {
        let msg = match source.next().await {
            None => return Err(ClientError::Closed { what: what.into(), code: None, reason: String::new() }),
            Some(Err(e)) => {
                return Err(ClientError::WebSocket { what: what.into(), source: Box::new(e) });
            }
            Some(Ok(msg)) => msg,
        };
        match msg {
            Message::Text(text) => return decode_frame(text.as_str(), what),
            Message::Close(frame) => {
                let code = frame.as_ref().map(|f| u16::from(f.code));
                let reason =
                    frame.map(|f| format!(" ({} {})", u16::from(f.code), f.reason)).unwrap_or_default();
                return Err(ClientError::Closed { what: what.into(), code, reason });
            }
            Message::Binary(_) => {
                return Err(ClientError::BadAnswer {
                    what: what.into(),
                    reason: "a binary frame (the protocol is JSON text)".into(),
                });
            }
            Message::Ping(_) | Message::Pong(_) | Message::Frame(_) => continue,
        }
    }
}

/// The JSON text of an `observation` frame.
pub fn observation_frame(obs: &Observation) -> String {
    // Written straight to text with the tag spliced in front: no intermediate JSON tree, which for
    // a 256-human flood frame costs the client as much as the server's decoding.
    let json = serde_json::to_string(obs).expect("an observation is plain data");
    format!("{{\"type\":\"observation\",{}", &json[1..])
}

fn decode_frame(text: &str, what: &str) -> Result<ServerFrame, ClientError> {
    serde_json::from_str(text).map_err(|e| ClientError::BadAnswer {
        what: what.into(),
        reason: format!("not a server frame ({e}): {}", excerpt(text)),
    })
}

/// Refuses a command a robot must not execute: non-finite, faster than the guidance allows (the
/// world-frame velocity or the twist), or without a lifetime.
pub fn check_command(cmd: &CommandFrame, guidance: &Guidance) -> Result<(), ClientError> {
    let bad = |reason: String| Err(ClientError::BadAnswer { what: format!("command {}", cmd.seq), reason });
    if !(cmd.vx.is_finite() && cmd.vy.is_finite()) {
        return bad(format!("non-finite velocity ({}, {})", cmd.vx, cmd.vy));
    }
    if !(cmd.linear_x.is_finite() && cmd.linear_y.is_finite() && cmd.angular_z.is_finite()) {
        return bad(format!("non-finite twist ({}, {}, {})", cmd.linear_x, cmd.linear_y, cmd.angular_z));
    }
    if !(cmd.valid_for_s.is_finite() && cmd.valid_for_s > 0.0) {
        return bad(format!("lifetime {} s is not a positive number of seconds", cmd.valid_for_s));
    }
    let linear = cmd.linear_x.hypot(cmd.linear_y);
    if linear > guidance.max_speed + 1e-9 {
        return bad(format!("twist speed {linear:.4} m/s exceeds the limit {} m/s", guidance.max_speed));
    }
    if cmd.guidance_version != guidance.version {
        return bad(format!(
            "made under guidance version {}, but version {} is in force",
            cmd.guidance_version, guidance.version
        ));
    }
    let speed = cmd.vx.hypot(cmd.vy);
    // A hair of slack for the rounding of the JSON round trip.
    if speed > guidance.max_speed + 1e-9 {
        return bad(format!("speed {speed:.4} m/s exceeds the limit {} m/s", guidance.max_speed));
    }
    Ok(())
}

/// Refuses a command a robot of `kinematics` cannot drive: a unicycle's twist sideways, or turning
/// faster than its limit.
pub fn check_drivable(cmd: &CommandFrame, kinematics: &crowdsim::Kinematics) -> Result<(), ClientError> {
    let bad = |reason: String| Err(ClientError::BadAnswer { what: format!("command {}", cmd.seq), reason });
    if kinematics.is_unicycle() {
        if cmd.linear_y != 0.0 {
            return bad(format!("a unicycle cannot move sideways (linear_y {})", cmd.linear_y));
        }
        if cmd.angular_z.abs() > kinematics.max_angular_speed + 1e-9 {
            return bad(format!(
                "turn rate {:.4} rad/s exceeds the limit {} rad/s",
                cmd.angular_z, kinematics.max_angular_speed
            ));
        }
    }
    Ok(())
}
