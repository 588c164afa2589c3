//! One viewer of the watch stream: sends the `hello` frame, then every event the episode
//! broadcasts, as it comes. Read-only: whatever the viewer sends is answered by an `error` frame
//! (`read_only`) and the connection carries on. A viewer that reads slower than the episode runs
//! is told how many events it skipped (`skipped`); it never holds up the robot, whose socket and
//! actor never wait on a viewer. It ends when the viewer closes, when the episode ends (4000), when
//! it moves to another replica (1012: open it again), at server shutdown (1001; also while a send
//! waits on a viewer that stopped reading, so such a viewer cannot hold up the shutdown), when a
//! frame has waited `watch_send_timeout` to be taken (1008: a viewer that stopped reading gives its
//! place up), or on a frame over the size limit (1009).

use axum::extract::ws::{Message, WebSocket};
use futures_util::{SinkExt, StreamExt};
use tokio::sync::watch;

use super::frames::{ErrorFrame, SkippedFrame, WatchFrame, WatchHello};
use super::socket::{
    GOING_AWAY, MESSAGE_TOO_BIG, SERVICE_RESTART, TAKEN_OVER, close, next_pause, send, sleep_until, too_big,
};

/// Close code 1008 (policy violation): the viewer stopped taking frames.
const STALLED: u16 = 1008;
/// How long the closing frame to a stalled viewer may wait before the connection is dropped.
const CLOSE_WAIT: std::time::Duration = std::time::Duration::from_millis(200);
use super::ws::FrameLimits;
use crate::episode::{Bucket, EpisodeView, ErrorCode, Next, Rate, WATCH_BUFFER, Watcher};
use crate::metric_names;

pub async fn serve(
    socket: WebSocket,
    episode: EpisodeView,
    mut watcher: Watcher,
    limits: FrameLimits,
    mut shutdown: watch::Receiver<bool>,
) {
    let (mut tx, mut rx) = socket.split();
    metrics::gauge!(metric_names::WATCH_CONNECTIONS).increment(1.0);
    let hello = WatchFrame::Hello(Box::new(WatchHello {
        episode,
        follow_band_half_width_m: crowdsim::task::FOLLOW_BAND_HALF_WIDTH,
        buffer: WATCH_BUFFER,
    }));
    let per_s = limits.frames_per_s.max(1);
    let mut allowance = Bucket::new(Rate { per_minute: per_s.saturating_mul(60), burst: per_s });
    let mut paused: Option<tokio::time::Instant> = None;
    let limit = limits.watch_send_timeout;
    if sent(send(&mut tx, &hello), &mut shutdown, limit).await == Sent::Yes {
        loop {
            tokio::select! {
                event = watcher.next() => {
                    let frame = match event {
                        Some(Next::Event(e)) => WatchFrame::from(e.as_ref()),
                        Some(Next::Skipped(skipped)) => WatchFrame::Skipped(SkippedFrame { skipped }),
                        None if watcher.moved() => {
                            let _ = tx.send(close(SERVICE_RESTART, "the episode moved to another replica")).await;
                            break;
                        }
                        None => {
                            let _ = tx.send(close(TAKEN_OVER, "the episode ended")).await;
                            break;
                        }
                    };
                    match sent(send(&mut tx, &frame), &mut shutdown, limit).await {
                        Sent::Yes => {}
                        Sent::Stalled => {
                            metrics::counter!(metric_names::WATCH_STALLED).increment(1);
                            let closing = tx.send(close(STALLED, "the viewer stopped reading"));
                            let _ = tokio::time::timeout(CLOSE_WAIT, closing).await;
                            break;
                        }
                        Sent::No => break,
                    }
                }
                _ = sleep_until(paused), if paused.is_some() => paused = next_pause(&mut allowance),
                incoming = rx.next(), if paused.is_none() => {
                    paused = next_pause(&mut allowance);
                    match incoming {
                        Some(Ok(Message::Text(_) | Message::Binary(_))) => {
                            let refused = WatchFrame::Error(ErrorFrame {
                                code: ErrorCode::ReadOnly,
                                message: "the watch stream is read-only: steer the episode with \
                                    POST /v1/episodes/{id}/feedback or its own WebSocket"
                                    .into(),
                            });
                            if sent(send(&mut tx, &refused), &mut shutdown, limit).await != Sent::Yes {
                                break;
                            }
                        }
                        // Pings are answered by the protocol layer.
                        Some(Ok(Message::Ping(_) | Message::Pong(_))) => {}
                        Some(Err(e)) => {
                            if too_big(e) {
                                let reason = format!("a frame over {} bytes", limits.max_bytes);
                                let _ = tx.send(close(MESSAGE_TOO_BIG, &reason)).await;
                            }
                            break;
                        }
                        Some(Ok(Message::Close(_))) | None => break,
                    }
                }
                _ = shutdown.changed() => {
                    let _ = tx.send(close(GOING_AWAY, "server shutting down")).await;
                    break;
                }
            }
        }
    }
    metrics::gauge!(metric_names::WATCH_CONNECTIONS).decrement(1.0);
}

#[derive(Debug, PartialEq, Eq)]
enum Sent {
    Yes,
    /// Failed (the viewer went away), or the server began shutting down.
    No,
    /// Not taken within the limit.
    Stalled,
}

/// Whether `sending` went through within `limit` and before the server began shutting down.
async fn sent(
    sending: impl std::future::Future<Output = Result<(), axum::Error>>,
    shutdown: &mut watch::Receiver<bool>,
    limit: std::time::Duration,
) -> Sent {
    tokio::select! {
        done = sending => if done.is_ok() { Sent::Yes } else { Sent::No },
        _ = shutdown.wait_for(|stopping| *stopping) => Sent::No,
        _ = tokio::time::sleep(limit) => Sent::Stalled,
    }
}
