//! One WebSocket connection: reads text frames, has `ws::decode` check them, hands observations and
//! feedback to the episode, and writes what the episode sends back. A refused frame is answered by
//! an `error` frame and the connection carries on. It ends when the client closes, when a newer
//! connection to the same episode takes over, when the episode ends, when it moves to another
//! replica (an `error` frame `moved`, then close code 1012), at server shutdown, or when a frame is
//! over the size limit (close code 1009: the protocol layer stops reading it, so nothing
//! over the limit is ever buffered).
//!
//! One connection cannot hold up the others: it is read at most `frames_per_s` frames a second
//! (beyond that the socket is not read until its allowance refills, so the client's sends wait and
//! nothing is dropped or reordered), and it handles one frame per scheduling turn.

use std::sync::Arc;
use std::time::Instant;

use axum::extract::ws::{CloseFrame, Message, WebSocket};
use futures_util::{SinkExt, StreamExt};
use tokio::sync::watch;

use super::error::INTERNAL_MESSAGE;
use super::frames::{ClientFrame, ErrorFrame, ServerFrame};
use super::ws::{FrameError, FrameLimits, decode};
use crate::episode::{Bucket, Counters, EpisodeError, EpisodeHandle, ErrorCode, Outbound, Rate};
use crate::metric_names;

/// Close codes: 1001 going away (shutdown), 1009 message too big, 1012 the episode moved to another
/// replica (reconnect), 4000 replaced by a newer connection or episode ended.
pub(super) const GOING_AWAY: u16 = 1001;
pub(super) const MESSAGE_TOO_BIG: u16 = 1009;
pub(super) const SERVICE_RESTART: u16 = 1012;
pub(super) const TAKEN_OVER: u16 = 4000;

pub async fn serve(
    socket: WebSocket,
    episode: Arc<EpisodeHandle>,
    limits: FrameLimits,
    mut shutdown: watch::Receiver<bool>,
) {
    let (mut tx, mut rx) = socket.split();
    let Ok(attachment) = episode.attach().await else {
        let _ = tx.send(close(TAKEN_OVER, "episode has ended")).await;
        return;
    };
    let conn = attachment.conn;
    let mut outbox = attachment.outbox;
    let per_s = limits.frames_per_s.max(1);
    let mut allowance = Bucket::new(Rate { per_minute: per_s.saturating_mul(60), burst: per_s });
    // While set, the allowance is spent: nothing is read until then (commands still go out).
    let mut paused: Option<tokio::time::Instant> = None;
    metrics::gauge!(metric_names::WS_CONNECTIONS).increment(1.0);
    loop {
        tokio::select! {
            // Writing before reading: every command waiting goes out before the next frame is
            // read, so the outbox only fills when the client stops reading (what a dropped command
            // means), never because a burst of observations kept this task reading.
            biased;
            _ = shutdown.changed() => {
                let _ = tx.send(close(GOING_AWAY, "server shutting down")).await;
                break;
            }
            out = outbox.recv() => match out {
                Some(Outbound::Moved) => {
                    let _ = send(&mut tx, &ServerFrame::from(Outbound::Moved)).await;
                    let _ = tx.send(close(SERVICE_RESTART, "episode moved to another replica")).await;
                    break;
                }
                Some(out) => {
                    if send(&mut tx, &ServerFrame::from(out)).await.is_err() {
                        break;
                    }
                }
                // The actor had no room to say it moved (a robot that stopped reading): the close
                // still says so once the queue is read out.
                None if episode.counters.moved.load(std::sync::atomic::Ordering::Relaxed) => {
                    let _ = send(&mut tx, &ServerFrame::from(Outbound::Moved)).await;
                    let _ = tx.send(close(SERVICE_RESTART, "episode moved to another replica")).await;
                    break;
                }
                None => {
                    let _ = tx.send(close(TAKEN_OVER, "replaced by a newer connection, or the episode ended")).await;
                    break;
                }
            },
            _ = sleep_until(paused), if paused.is_some() => paused = next_pause(&mut allowance),
            incoming = rx.next(), if paused.is_none() => {
                paused = next_pause(&mut allowance);
                let msg = match incoming {
                    Some(Ok(msg)) => msg,
                    Some(Err(e)) => {
                        if too_big(e) {
                            Counters::bump(&episode.counters.rejected_frames);
                            metrics::counter!(metric_names::FRAMES_REJECTED, "code" => ErrorCode::FrameTooLarge.as_str()).increment(1);
                            let reason = format!("a frame over {} bytes", limits.max_bytes);
                            let _ = tx.send(close(MESSAGE_TOO_BIG, &reason)).await;
                        }
                        // Otherwise a broken or closed socket: nothing left to answer.
                        break;
                    }
                    None => break,
                };
                let reply = match msg {
                    Message::Text(text) => on_text(&episode, text.as_str(), &limits),
                    Message::Binary(_) => Err(FrameError::Binary.to_frame()),
                    Message::Close(_) => break,
                    // Pings are answered by the protocol layer.
                    Message::Ping(_) | Message::Pong(_) => Ok(()),
                };
                if let Err(frame) = reply {
                    Counters::bump(&episode.counters.rejected_frames);
                    metrics::counter!(metric_names::FRAMES_REJECTED, "code" => frame.code.as_str()).increment(1);
                    if send(&mut tx, &ServerFrame::Error(frame)).await.is_err() {
                        break;
                    }
                }
            }
        }
        // One frame per scheduling turn: a client that keeps the socket full of heavy frames would
        // otherwise decode frame after frame from the read buffer without giving up its worker,
        // and every other connection on that worker would wait behind it.
        tokio::task::yield_now().await;
    }
    episode.detach(conn);
    metrics::gauge!(metric_names::WS_CONNECTIONS).decrement(1.0);
}

/// Takes the allowance for the next frame: `None` when it may be read now, else when to try again.
pub(super) fn next_pause(allowance: &mut Bucket) -> Option<tokio::time::Instant> {
    match allowance.take() {
        Ok(()) => None,
        Err(EpisodeError::RateLimited { retry_after_s }) => {
            metrics::counter!(metric_names::WS_READS_PAUSED).increment(1);
            let wait = std::time::Duration::from_secs_f64(retry_after_s.clamp(0.0, 1.0));
            Some(tokio::time::Instant::now() + wait)
        }
        Err(_) => None,
    }
}

pub(super) async fn sleep_until(at: Option<tokio::time::Instant>) {
    if let Some(at) = at {
        tokio::time::sleep_until(at).await;
    }
}

fn on_text(episode: &EpisodeHandle, text: &str, limits: &FrameLimits) -> Result<(), ErrorFrame> {
    let received = Instant::now();
    match decode(text, limits).map_err(|e| e.to_frame())? {
        ClientFrame::Observation(obs) => episode.observe(obs, received).map_err(error_frame),
        ClientFrame::Feedback(f) => episode.feedback_nowait(f.text).map_err(error_frame),
    }
}

/// An episode's refusal as an `error` frame, named as REST names it; storage failures are logged
/// and reported without their detail.
fn error_frame(e: EpisodeError) -> ErrorFrame {
    if let EpisodeError::Store(inner) = &e {
        tracing::error!(error = %inner, "storage failed under a WebSocket frame");
        return ErrorFrame { code: e.code(), message: INTERNAL_MESSAGE.to_string() };
    }
    ErrorFrame { code: e.code(), message: e.to_string() }
}

pub(super) async fn send<S>(tx: &mut S, frame: &impl serde::Serialize) -> Result<(), axum::Error>
where
    S: futures_util::Sink<Message, Error = axum::Error> + Unpin,
{
    let text = serde_json::to_string(frame).unwrap_or_default();
    tx.send(Message::Text(text.into())).await
}

/// Whether a read failed because a message or frame was over the size limit.
pub(super) fn too_big(e: axum::Error) -> bool {
    use tokio_tungstenite::tungstenite::{Error, error::CapacityError};
    matches!(
        e.into_inner().downcast_ref::<Error>(),
        Some(Error::Capacity(CapacityError::MessageTooLong { .. }))
    )
}

pub(super) fn close(code: u16, reason: &str) -> Message {
    Message::Close(Some(CloseFrame { code, reason: reason.into() }))
}
