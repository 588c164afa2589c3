//! Viewers of an episode's watch stream (`GET /v1/episodes/{id}/watch`), for the load tool's
//! `--watchers`: each reads every frame the server sends until the deadline and counts the steps it
//! saw and the events it was told it skipped. They only read; what they cost the robots is what
//! `salm loadtest` measures with and without them.

use std::time::Duration;

use futures_util::StreamExt;
use serde::{Deserialize, Serialize};
use tokio_tungstenite::tungstenite::Message;

use super::{ClientError, CommandFrame, ERROR_SAMPLES, ErrorFrame, WsStream, open_ws};

/// Most viewers per episode the load tool opens.
pub const MAX_WATCHERS: usize = 32;

/// A watch-stream frame, by its `type`; only what the load tool counts is read.
#[derive(Debug, Clone, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
enum WatchFrame {
    Hello {},
    Step { command: CommandFrame },
    Guidance {},
    Feedback {},
    Skipped { skipped: u64 },
    Error(ErrorFrame),
}

/// The viewers' numbers, all together.
#[derive(Debug, Clone, Default, Serialize)]
pub struct WatchReport {
    /// Viewers asked for, per episode.
    pub per_episode: usize,
    pub connected: usize,
    /// `step` frames read, all viewers together.
    pub steps: u64,
    /// Events the server said a viewer skipped because it fell behind.
    pub skipped: u64,
    pub errors: u64,
    pub error_samples: Vec<String>,
}

impl WatchReport {
    pub(super) fn error(&mut self, e: impl std::fmt::Display) {
        self.errors += 1;
        if self.error_samples.len() < ERROR_SAMPLES {
            self.error_samples.push(e.to_string());
        }
    }

    pub(super) fn merge(&mut self, s: ViewerStats) {
        self.steps += s.steps;
        self.skipped += s.skipped;
        for e in s.errors {
            self.error(e);
        }
    }
}

#[derive(Debug, Default)]
pub(super) struct ViewerStats {
    steps: u64,
    skipped: u64,
    errors: Vec<String>,
}

/// The watch stream's address for an episode whose robot socket is at `ws_url`.
pub fn watch_url(ws_url: &str) -> String {
    match ws_url.strip_suffix("/ws") {
        Some(base) => format!("{base}/watch"),
        None => ws_url.to_string(),
    }
}

/// Opens one viewer of the episode whose robot socket is at `ws_url`; its first frame is `hello`.
pub(super) async fn connect(ws_url: &str, token: &str, timeout: Duration) -> Result<WsStream, ClientError> {
    let what = "opening the watch stream";
    let mut ws = open_ws(&watch_url(ws_url), token, timeout, what).await?;
    match tokio::time::timeout(timeout, next(&mut ws)).await {
        Ok(Some(Ok(WatchFrame::Hello {}))) => Ok(ws),
        Ok(Some(Ok(other))) => Err(ClientError::BadAnswer {
            what: what.into(),
            reason: format!("the first frame should be `hello`, got {other:?}"),
        }),
        Ok(Some(Err(e))) => Err(e),
        Ok(None) => Err(ClientError::Closed { what: what.into(), code: None, reason: String::new() }),
        Err(_) => Err(ClientError::Timeout { what: what.into(), after: timeout }),
    }
}

/// Reads frames until `deadline` (or until the server closes the stream).
pub(super) async fn read_until(mut ws: WsStream, deadline: tokio::time::Instant) -> ViewerStats {
    let mut stats = ViewerStats::default();
    loop {
        let frame = tokio::select! {
            _ = tokio::time::sleep_until(deadline) => break,
            f = next(&mut ws) => f,
        };
        match frame {
            Some(Ok(WatchFrame::Step { command })) => {
                stats.steps += 1;
                if !(command.vx.is_finite() && command.vy.is_finite()) {
                    stats.errors.push(format!("watched command {} has a non-finite velocity", command.seq));
                }
            }
            Some(Ok(WatchFrame::Skipped { skipped })) => stats.skipped += skipped,
            Some(Ok(WatchFrame::Error(e))) => {
                stats.errors.push(format!("watch error frame `{}`: {}", e.code, e.message))
            }
            Some(Ok(_)) => {}
            Some(Err(e)) => {
                stats.errors.push(e.to_string());
                break;
            }
            None => break,
        }
    }
    let _ = ws.close(None).await;
    stats
}

/// The next frame, `None` once the stream is closed.
async fn next(ws: &mut WsStream) -> Option<Result<WatchFrame, ClientError>> {
    let what = "reading the watch stream";
    loop {
        match ws.next().await? {
            Ok(Message::Text(text)) => {
                return Some(serde_json::from_str(text.as_str()).map_err(|e| ClientError::BadAnswer {
                    what: what.into(),
                    reason: format!("not a watch frame: {e}"),
                }));
            }
            Ok(Message::Close(_)) => return None,
            Ok(_) => continue,
            Err(e) => return Some(Err(ClientError::WebSocket { what: what.into(), source: Box::new(e) })),
        }
    }
}
