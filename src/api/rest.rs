//! REST handlers under `/v1`, plus health, readiness and metrics. Each handler checks access, asks
//! the registry or the episode, and shapes the answer; state and ordering live in `episode/`.

use std::sync::atomic::Ordering;

use axum::extract::ws::WebSocketUpgrade;
use axum::extract::ws::rejection::WebSocketUpgradeRejection;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use crowdsim::Guidance;
use serde::{Deserialize, Serialize};

use super::AppState;
use super::auth::Caller;
use super::error::{ApiError, ErrorBody, Json, Query};
use crate::control::{Method, Mode};
use crate::episode::{
    Channel, CreateEpisode, EpisodeRow, EpisodeView, FeedbackReply, Lookup, MemoryCursor, MemoryPage,
};
use crate::metric_names;

/// Largest page of `GET /v1/episodes/{id}/memory`, and the default.
const MAX_PAGE: u32 = 1000;
const DEFAULT_PAGE: u32 = 100;

#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct CreatedEpisode {
    pub id: String,
    /// Bearer token for this episode: steers and reads it; shown once.
    pub token: String,
    /// Read-only bearer token, for links to watch it (the console): opens its state, memory and
    /// watch stream, never its feedback, end, release or robot socket; shown once.
    pub watch_token: String,
    pub guidance: Guidance,
    /// Where to open the WebSocket (send the token as `Authorization: Bearer` or `?token=`).
    pub ws_url: String,
    #[schema(value_type = String)]
    pub method: Method,
    pub mode: Mode,
    pub llm: String,
    /// The robot's kinematics and the limits its commands keep.
    pub kinematics: crowdsim::Kinematics,
    /// What the opening `request` was understood as.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub understood: Option<String>,
}

#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct FeedbackRequest {
    /// What the user said, at most 2,000 characters (configurable).
    pub text: String,
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct MemoryQuery {
    /// Return steps with `seq` greater than this; a value past every step (up to
    /// 18446744073709551615) returns none.
    pub after: Option<u64>,
    /// Return guidance versions after this version.
    pub versions_after: Option<u32>,
    /// Return feedback with `id` greater than this.
    pub feedback_after: Option<i64>,
    /// Page size of each list, 1 to 1000 (default 100).
    pub limit: Option<u32>,
}

#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct EpisodeList {
    pub episodes: Vec<EpisodeRow>,
}

#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct TokenQuery {
    /// The episode token, for WebSocket clients that cannot set headers.
    pub token: Option<String>,
}

/// What `POST /v1/episodes/{id}/release` did.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct ReleaseReply {
    /// Whether the episode was running on this replica and has stopped there.
    pub released: bool,
}

#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct Health {
    pub status: String,
}

/// Each WebSocket's read buffer, bytes: the protocol layer zero-fills its free part before every
/// read, and its default (128 KiB) made that a few percent of a busy server's time and 128 MiB for
/// 1,000 robots. An observation is a few KiB; a larger frame is read in several reads.
const WS_READ_BUFFER_BYTES: usize = 8 * 1024;

#[utoipa::path(post, path = "/v1/episodes", tag = "episodes", request_body = CreateEpisode,
    responses(
        (status = 201, description = "Episode created and stored", body = CreatedEpisode),
        (status = 400, description = "Malformed JSON", body = ErrorBody),
        (status = 401, description = "The server requires a creation token and none (or a malformed \
            `Authorization`) was sent", body = ErrorBody, headers(("WWW-Authenticate" = String))),
        (status = 403, description = "Not the creation token", body = ErrorBody),
        (status = 408, description = "The opening `request` took longer than the request timeout", body = ErrorBody),
        (status = 413, description = "Body over the limit", body = ErrorBody),
        (status = 415, description = "Body not sent as `Content-Type: application/json`", body = ErrorBody),
        (status = 422, description = "Wrong types, out-of-range or unknown values (method, llm, kinematics), \
            a method that cannot drive the robot's kinematics, or an opening `request` that is too long, \
            empty or holds a hidden character", body = ErrorBody),
        (status = 429, description = "This client holds or creates too many episodes", body = ErrorBody,
            headers(("Retry-After" = u64, description = "Seconds to wait before creating again"))),
        (status = 500, description = "Storage failed", body = ErrorBody),
        (status = 503, description = "Too many active episodes", body = ErrorBody)))]
pub async fn create_episode(
    State(state): State<AppState>,
    extensions: axum::http::Extensions,
    headers: HeaderMap,
    Json(req): Json<CreateEpisode>,
) -> Result<(StatusCode, axum::Json<CreatedEpisode>), ApiError> {
    if state.create_token_sha256.is_some()
        && !Caller::from_request(&state, &headers, None)?.may_create(&state)
    {
        return Err(ApiError::Forbidden);
    }
    // The peer's address, as the listener saw it (absent when the router runs without a listener).
    let client = extensions.get::<axum::extract::ConnectInfo<std::net::SocketAddr>>().map(|c| c.0.ip());
    let created = state.registry.create(req, client).await?;
    let ws_url = ws_url(&state, &headers, &created.id);
    Ok((
        StatusCode::CREATED,
        axum::Json(CreatedEpisode {
            id: created.id,
            token: created.token,
            watch_token: created.watch_token,
            guidance: created.guidance,
            ws_url,
            method: created.method,
            mode: created.mode,
            llm: created.llm,
            kinematics: created.kinematics,
            understood: created.understood,
        }),
    ))
}

#[utoipa::path(get, path = "/v1/episodes", tag = "episodes",
    security(("bearer" = [])),
    responses(
        (status = 200, description = "The latest 1000 episodes, newest first (admin token)", body = EpisodeList),
        (status = 401, description = "No token, or a malformed `Authorization`", body = ErrorBody,
            headers(("WWW-Authenticate" = String))),
        (status = 403, description = "Not the admin token", body = ErrorBody),
        (status = 408, description = "Storage answered later than the request timeout", body = ErrorBody),
        (status = 500, description = "Storage failed", body = ErrorBody)))]
pub async fn list_episodes(
    State(state): State<AppState>,
    headers: HeaderMap,
) -> Result<axum::Json<EpisodeList>, ApiError> {
    Caller::from_request(&state, &headers, None)?.require_admin()?;
    let episodes = state.registry.episodes(MAX_PAGE).await?;
    Ok(axum::Json(EpisodeList { episodes }))
}

#[utoipa::path(get, path = "/v1/episodes/{id}", tag = "episodes",
    security(("bearer" = [])),
    params(("id" = String, Path, description = "Episode id")),
    responses(
        (status = 200, description = "The episode, active or ended", body = EpisodeView),
        (status = 307, description = "Another live replica runs the episode: the same request there \
            (`Location`; code `elsewhere`)", body = ErrorBody, headers(("Location" = String))),
        (status = 401, description = "No token, or a malformed `Authorization`", body = ErrorBody,
            headers(("WWW-Authenticate" = String))),
        (status = 404, description = "No such episode, or a token that opens none (the same answer, so a guessed \
            id learns nothing)", body = ErrorBody),
        (status = 408, description = "The episode answered later than the request timeout", body = ErrorBody),
        (status = 409, description = "The episode ended while it was being read", body = ErrorBody),
        (status = 422, description = "A stored episode this server cannot resume (its method or language \
            backend is not configured here)", body = ErrorBody),
        (status = 500, description = "Storage failed", body = ErrorBody),
        (status = 503, description = "The episode is busy, or too many are active to resume it; \
            or another live replica runs it and gave no address (`elsewhere`)", body = ErrorBody)))]
pub async fn get_episode(
    State(state): State<AppState>,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<axum::Json<EpisodeView>, ApiError> {
    let caller = Caller::from_request(&state, &headers, None)?;
    let found = state.registry.lookup(&id, |keys| caller.may_watch(keys)).await?;
    Ok(axum::Json(state.registry.view(&found).await?))
}

#[utoipa::path(delete, path = "/v1/episodes/{id}", tag = "episodes",
    security(("bearer" = [])),
    params(("id" = String, Path, description = "Episode id")),
    responses(
        (status = 202, description = "Stored as ended; the actor stops in the background", body = EpisodeView),
        (status = 307, description = "Another live replica runs the episode: the same request there \
            (`Location`; code `elsewhere`)", body = ErrorBody, headers(("Location" = String))),
        (status = 401, description = "No token, or a malformed `Authorization`", body = ErrorBody,
            headers(("WWW-Authenticate" = String))),
        (status = 403, description = "The episode's watch token, which only reads it", body = ErrorBody),
        (status = 404, description = "No such episode, or a token that opens none (the same answer, so a guessed \
            id learns nothing)", body = ErrorBody),
        (status = 408, description = "Storage answered later than the request timeout", body = ErrorBody),
        (status = 409, description = "Already ended", body = ErrorBody),
        (status = 422, description = "A stored episode this server cannot resume (its method or language \
            backend is not configured here)", body = ErrorBody),
        (status = 500, description = "Storage failed", body = ErrorBody),
        (status = 503, description = "Too many episodes are active to resume this one; \
            or another live replica runs it and gave no address (`elsewhere`)", body = ErrorBody)))]
pub async fn delete_episode(
    State(state): State<AppState>,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<(StatusCode, axum::Json<EpisodeView>), ApiError> {
    let caller = Caller::from_request(&state, &headers, None)?;
    let found = state.registry.lookup(&id, |keys| caller.may(keys)).await?;
    Ok((StatusCode::ACCEPTED, axum::Json(state.registry.end(found).await?)))
}

#[utoipa::path(post, path = "/v1/episodes/{id}/feedback", tag = "episodes",
    security(("bearer" = [])),
    params(("id" = String, Path, description = "Episode id")),
    request_body = FeedbackRequest,
    responses(
        (status = 200, description = "Stored and in force", body = FeedbackReply),
        (status = 400, description = "Malformed JSON", body = ErrorBody),
        (status = 307, description = "Another live replica runs the episode: the same request there \
            (`Location`; code `elsewhere`)", body = ErrorBody, headers(("Location" = String))),
        (status = 401, description = "No token, or a malformed `Authorization`", body = ErrorBody,
            headers(("WWW-Authenticate" = String))),
        (status = 403, description = "The episode's watch token, which only reads it", body = ErrorBody),
        (status = 404, description = "No such episode, or a token that opens none (the same answer, so a guessed \
            id learns nothing)", body = ErrorBody),
        (status = 408, description = "The sentence took longer than the request timeout to interpret", body = ErrorBody),
        (status = 409, description = "Episode ended", body = ErrorBody),
        (status = 413, description = "Body over the limit", body = ErrorBody),
        (status = 415, description = "Body not sent as `Content-Type: application/json`", body = ErrorBody),
        (status = 422, description = "Wrong or unknown fields, or text that is too long, empty or holds a hidden \
            character; or a stored episode this server cannot resume", body = ErrorBody),
        (status = 429, description = "More feedback than the episode's rate allows", body = ErrorBody,
            headers(("Retry-After" = u64, description = "Seconds until the next sentence is accepted"))),
        (status = 500, description = "Storage failed", body = ErrorBody),
        (status = 503, description = "Too much feedback waiting, or too many episodes active to resume this one; \
            or another live replica runs it and gave no address (`elsewhere`)",
            body = ErrorBody)))]
pub async fn post_feedback(
    State(state): State<AppState>,
    Path(id): Path<String>,
    headers: HeaderMap,
    Json(req): Json<FeedbackRequest>,
) -> Result<axum::Json<FeedbackReply>, ApiError> {
    let caller = Caller::from_request(&state, &headers, None)?;
    let found = state.registry.lookup(&id, |keys| caller.may(keys)).await?;
    let Lookup::Active(episode) = found else {
        return Err(ApiError::Conflict(format!("episode `{id}` has ended")));
    };
    state.registry.check_text("`text`", &req.text)?;
    Ok(axum::Json(episode.feedback(req.text, Channel::Rest).await?))
}

#[utoipa::path(post, path = "/v1/episodes/{id}/release", tag = "episodes",
    security(("bearer" = [])),
    params(("id" = String, Path, description = "Episode id")),
    responses(
        (status = 200, description = "The episode is not running on this replica any more: it was stopped \
            here, with everything it acknowledged stored and its lease given up (a robot connected here \
            gets an `error` frame `moved` and close code 1012, and reconnects), or it was not running here. \
            Replicas sharing a database ask this of each other when a call for an episode reaches one that \
            does not run it; the episode stays active.", body = ReleaseReply),
        (status = 401, description = "No token, or a malformed `Authorization`", body = ErrorBody,
            headers(("WWW-Authenticate" = String))),
        (status = 403, description = "Not a replica of this database (named in `Salm-Replica`, with its \
            secret as the bearer token) nor the admin: an episode's own token does not release it", body = ErrorBody),
        (status = 404, description = "No such episode", body = ErrorBody),
        (status = 408, description = "The episode took longer than the request timeout to stop", body = ErrorBody),
        (status = 500, description = "Storage failed", body = ErrorBody)))]
pub async fn release_episode(
    State(state): State<AppState>,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<axum::Json<ReleaseReply>, ApiError> {
    let caller = Caller::from_request(&state, &headers, None)?;
    caller.require_replica(&state, &headers).await?;
    let released = state.registry.release(&id).await?;
    Ok(axum::Json(ReleaseReply { released }))
}

#[utoipa::path(get, path = "/v1/episodes/{id}/memory", tag = "episodes",
    security(("bearer" = [])),
    params(("id" = String, Path, description = "Episode id"), MemoryQuery),
    responses(
        (status = 200, description = "Guidance versions, feedback, and one page of steps", body = MemoryPage),
        (status = 400, description = "A query string that does not parse (`after` or `limit` not a number)",
            body = ErrorBody),
        (status = 401, description = "No token, or a malformed `Authorization`", body = ErrorBody,
            headers(("WWW-Authenticate" = String))),
        (status = 404, description = "No such episode, or a token that opens none (the same answer, so a guessed \
            id learns nothing)", body = ErrorBody),
        (status = 408, description = "Storage answered later than the request timeout", body = ErrorBody),
        (status = 422, description = "`limit` outside 1 to 1000", body = ErrorBody),
        (status = 500, description = "Storage failed", body = ErrorBody)))]
pub async fn get_memory(
    State(state): State<AppState>,
    Path(id): Path<String>,
    Query(q): Query<MemoryQuery>,
    headers: HeaderMap,
) -> Result<axum::Json<MemoryPage>, ApiError> {
    let limit = q.limit.unwrap_or(DEFAULT_PAGE);
    if !(1..=MAX_PAGE).contains(&limit) {
        return Err(ApiError::Invalid(format!("limit must be 1 to {MAX_PAGE}")));
    }
    let caller = Caller::from_request(&state, &headers, None)?;
    state.registry.check_access(&id, |keys| caller.may_watch(keys)).await?;
    let at = MemoryCursor {
        steps_after: q.after,
        versions_after: q.versions_after,
        feedback_after: q.feedback_after,
    };
    Ok(axum::Json(state.registry.memory_page(&id, at, limit).await?))
}

/// An MCAP file (https://mcap.dev), uncompressed and indexed: Foxglove opens it as it is.
#[derive(utoipa::ToSchema)]
#[schema(value_type = String, format = Binary)]
pub struct McapFile(pub Vec<u8>);

#[utoipa::path(get, path = "/v1/episodes/{id}/recording.mcap", tag = "episodes",
    security(("bearer" = [])),
    params(("id" = String, Path, description = "Episode id")),
    responses(
        (status = 200, description = "Everything the episode's memory holds, as an MCAP file (uncompressed, \
            indexed), active or ended: `/scene` (`foxglove.SceneUpdate`: robot, pedestrians, user, goal, landmarks, \
            social-distance ring) and `/robot/pose` (`foxglove.PoseInFrame`) per step, and the JSON channels \
            `/observations`, `/commands` (each stored step, less its observation), `/guidance` and `/feedback`, \
            every message stamped with the episode clock (the observations' `t`)",
            content_type = "application/octet-stream", body = McapFile,
            headers(("Content-Disposition" = String, description = "`attachment; filename=\"{id}.mcap\"`"))),
        (status = 401, description = "No token, or a malformed `Authorization`", body = ErrorBody,
            headers(("WWW-Authenticate" = String))),
        (status = 404, description = "No such episode, or a token that opens none (the same answer, so a guessed \
            id learns nothing)", body = ErrorBody),
        (status = 408, description = "Storage answered later than the request timeout", body = ErrorBody),
        (status = 500, description = "Storage failed", body = ErrorBody)))]
pub async fn get_recording(
    State(state): State<AppState>,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let caller = Caller::from_request(&state, &headers, None)?;
    state.registry.check_access(&id, |keys| caller.may_watch(keys)).await?;
    let file = state.registry.recording(&id).await?;
    let disposition = HeaderValue::from_str(&format!("attachment; filename=\"{id}.mcap\""))
        .unwrap_or(HeaderValue::from_static("attachment"));
    Ok((
        [
            (header::CONTENT_TYPE, HeaderValue::from_static("application/octet-stream")),
            (header::CONTENT_DISPOSITION, disposition),
        ],
        file,
    )
        .into_response())
}

#[utoipa::path(get, path = "/v1/episodes/{id}/ws", tag = "stream",
    security(("bearer" = [])),
    params(("id" = String, Path, description = "Episode id"), TokenQuery),
    responses(
        (status = 101, description = "WebSocket. Client sends `ClientFrame`s (observation, feedback); the server \
            sends `ServerFrame`s (command, guidance, error). Both are JSON text tagged by `type`; schemas in \
            components."),
        (status = 400, description = "Not a WebSocket request, or a query string that does not parse", body = ErrorBody),
        (status = 307, description = "Another live replica runs the episode: the same request there \
            (`Location`; code `elsewhere`)", body = ErrorBody, headers(("Location" = String))),
        (status = 401, description = "No token (header or `?token=`), or a malformed `Authorization`",
            body = ErrorBody, headers(("WWW-Authenticate" = String))),
        (status = 403, description = "The episode's watch token, which only reads it", body = ErrorBody),
        (status = 404, description = "No such episode, or a token that opens none (the same answer, so a guessed \
            id learns nothing)", body = ErrorBody),
        (status = 408, description = "Storage answered later than the request timeout", body = ErrorBody),
        (status = 409, description = "Episode ended", body = ErrorBody),
        (status = 422, description = "A stored episode this server cannot resume (its method or language \
            backend is not configured here)", body = ErrorBody),
        (status = 500, description = "Storage failed", body = ErrorBody),
        (status = 503, description = "Too many episodes are active to resume this one; \
            or another live replica runs it and gave no address (`elsewhere`)", body = ErrorBody)))]
pub async fn open_stream(
    State(state): State<AppState>,
    Path(id): Path<String>,
    Query(q): Query<TokenQuery>,
    headers: HeaderMap,
    upgrade: Result<WebSocketUpgrade, WebSocketUpgradeRejection>,
) -> Result<Response, ApiError> {
    let caller = Caller::from_request(&state, &headers, q.token.as_deref())?;
    let found = state.registry.lookup(&id, |keys| caller.may(keys)).await?;
    let Lookup::Active(episode) = found else {
        return Err(ApiError::Conflict(format!("episode `{id}` has ended")));
    };
    let upgrade = upgrade.map_err(|e| ApiError::BadRequest(e.body_text()))?;
    let limits = state.frame_limits;
    let shutdown = state.shutdown.clone();
    // No frame or message over the limit is buffered: the protocol layer stops reading it, and
    // the connection is closed with 1009 (`socket::serve`).
    Ok(upgrade
        .max_message_size(limits.max_bytes)
        .max_frame_size(limits.max_bytes)
        .read_buffer_size(WS_READ_BUFFER_BYTES)
        .on_upgrade(move |socket| super::socket::serve(socket, episode, limits, shutdown)))
}

#[utoipa::path(get, path = "/v1/episodes/{id}/watch", tag = "stream",
    security(("bearer" = [])),
    params(("id" = String, Path, description = "Episode id"), TokenQuery),
    responses(
        (status = 101, description = "WebSocket, read-only, for any number of viewers. The server sends \
            `WatchFrame`s: `hello` (the episode as it stands) first, then a `step` for every command (the \
            observation and the command with its `sources` and `safety`), a `guidance` for every new version, \
            a `feedback` for every sentence answered, and `skipped` when the viewer fell behind and missed \
            events; a frame the viewer sends is answered by an `error` (`read_only`). JSON text tagged by \
            `type`; schemas in components."),
        (status = 400, description = "Not a WebSocket request, or a query string that does not parse", body = ErrorBody),
        (status = 307, description = "Another live replica runs the episode: the same request there \
            (`Location`; code `elsewhere`)", body = ErrorBody, headers(("Location" = String))),
        (status = 401, description = "No token (header or `?token=`), or a malformed `Authorization`",
            body = ErrorBody, headers(("WWW-Authenticate" = String))),
        (status = 404, description = "No such episode, or a token that opens none (the same answer, so a guessed \
            id learns nothing)", body = ErrorBody),
        (status = 408, description = "The episode answered later than the request timeout", body = ErrorBody),
        (status = 409, description = "Episode ended", body = ErrorBody),
        (status = 422, description = "A stored episode this server cannot resume (its method or language \
            backend is not configured here)", body = ErrorBody),
        (status = 500, description = "Storage failed", body = ErrorBody),
        (status = 503, description = "The episode has `max_watchers_per_episode` viewers already, or too many \
            episodes are active to resume this one; \
            or another live replica runs it and gave no address (`elsewhere`)", body = ErrorBody)))]
pub async fn watch_episode(
    State(state): State<AppState>,
    Path(id): Path<String>,
    Query(q): Query<TokenQuery>,
    headers: HeaderMap,
    upgrade: Result<WebSocketUpgrade, WebSocketUpgradeRejection>,
) -> Result<Response, ApiError> {
    let caller = Caller::from_request(&state, &headers, q.token.as_deref())?;
    let found = state.registry.lookup(&id, |keys| caller.may_watch(keys)).await?;
    if let Lookup::Ended(_) = found {
        return Err(ApiError::Conflict(format!("episode `{id}` has ended")));
    }
    let upgrade = upgrade.map_err(|e| ApiError::BadRequest(e.body_text()))?;
    let (episode, watcher) = state.registry.watch(&found).await?;
    let limits = state.frame_limits;
    let shutdown = state.shutdown.clone();
    Ok(upgrade
        .max_message_size(limits.max_bytes)
        .max_frame_size(limits.max_bytes)
        .read_buffer_size(WS_READ_BUFFER_BYTES)
        .on_upgrade(move |socket| super::viewer::serve(socket, episode, watcher, limits, shutdown)))
}

#[utoipa::path(get, path = "/healthz", tag = "ops", responses((status = 200, description = "The process answers", body = Health)))]
pub async fn healthz() -> axum::Json<Health> {
    axum::Json(Health { status: "ok".into() })
}

#[utoipa::path(get, path = "/readyz", tag = "ops",
    responses((status = 200, description = "Storage answers and the server is not shutting down", body = Health),
              (status = 408, description = "Storage answered later than the request timeout", body = ErrorBody),
              (status = 503, description = "Shutting down, or storage does not answer", body = ErrorBody)))]
pub async fn readyz(State(state): State<AppState>) -> Result<axum::Json<Health>, ApiError> {
    if !state.ready.load(Ordering::Relaxed) {
        return Err(ApiError::Unavailable("shutting down".into()));
    }
    state.registry.storage_ready().await.map_err(|e| {
        tracing::error!(error = %e, "readiness: storage does not answer");
        ApiError::Unavailable("storage does not answer".into())
    })?;
    Ok(axum::Json(Health { status: "ready".into() }))
}

#[utoipa::path(get, path = "/metrics", tag = "ops",
    responses((status = 200, description = "Prometheus text exposition", content_type = "text/plain", body = String)))]
pub async fn metrics(State(state): State<AppState>) -> impl IntoResponse {
    metrics::gauge!(metric_names::EPISODES_ACTIVE).set(state.registry.active_count() as f64);
    ([(header::CONTENT_TYPE, "text/plain; version=0.0.4")], state.metrics.render())
}

fn ws_url(state: &AppState, headers: &HeaderMap, id: &str) -> String {
    let base = match &state.public_url {
        Some(url) => url.trim_end_matches('/').replacen("http", "ws", 1),
        None => {
            let host = headers.get(header::HOST).and_then(|h| h.to_str().ok()).unwrap_or("127.0.0.1");
            format!("ws://{host}")
        }
    };
    format!("{base}/v1/episodes/{id}/ws")
}
