//! The watch stream's source: every step an episode decides (the observation and its command),
//! every guidance change and every feedback answer, fanned out to any number of read-only viewers
//! through one bounded broadcast (`tokio::sync::broadcast`). The actor owns the only sender; it
//! never waits on a viewer: with nobody watching nothing is even built, and a viewer that falls
//! behind loses the oldest events (it is told how many, and they are counted) instead of queueing
//! them. When the actor ends, the sender goes with it and every viewer sees the stream close.
//!
//! This file holds no socket and no JSON: the API turns these events into frames.

use std::sync::Arc;

use crowdsim::{Field, Observation};
use serde::Serialize;
use tokio::sync::broadcast;

use super::{Command, Counters, GuidanceUpdate};
use crate::guidance::Clamp;
use crate::memory::Channel;
use crate::metric_names;

/// Events one viewer may be behind before it skips the oldest: 16 s of a robot at 4 Hz, so only a
/// viewer that stopped reading (or a very slow link) ever skips.
pub const WATCH_BUFFER: usize = 64;

/// One thing that happened in an episode, as a viewer sees it.
#[derive(Debug, Clone, PartialEq)]
pub enum Watched {
    Step(WatchedStep),
    /// A new guidance version (with what was understood when feedback produced it).
    Guidance(GuidanceUpdate),
    Feedback(WatchedFeedback),
}

/// One control step: what the robot saw and the command it got for it.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct WatchedStep {
    pub observation: Observation,
    pub command: Command,
}

/// A sentence the user said and what it was understood as, once it is stored and in force.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct WatchedFeedback {
    pub text: String,
    pub channel: Channel,
    pub understood: String,
    /// Fields whose value changed (empty when nothing did).
    pub changed: Vec<Field>,
    /// Values brought into range rather than applied as asked.
    pub clamped: Vec<Clamp>,
    /// The guidance version in force afterwards.
    pub guidance_version: u32,
}

/// The actor's end: sends only when someone listens, never waits.
pub(super) struct Broadcaster {
    tx: broadcast::Sender<Arc<Watched>>,
}

impl Broadcaster {
    /// The broadcaster and the weak end the episode's handle subscribes through.
    pub(super) fn new() -> (Broadcaster, broadcast::WeakSender<Arc<Watched>>) {
        let (tx, _) = broadcast::channel(WATCH_BUFFER);
        let weak = tx.downgrade();
        (Broadcaster { tx }, weak)
    }

    /// Sends what `event` builds, when at least one viewer is subscribed.
    pub(super) fn send_with(&self, event: impl FnOnce() -> Watched) {
        if self.tx.receiver_count() > 0 {
            // Err only when the last viewer left in between: nothing to do.
            let _ = self.tx.send(Arc::new(event()));
        }
    }
}

/// What a viewer gets next.
#[derive(Debug, Clone)]
pub enum Next {
    Event(Arc<Watched>),
    /// The viewer fell behind and this many events were skipped (and counted).
    Skipped(u64),
}

/// One viewer's subscription to an episode's events.
pub struct Watcher {
    rx: broadcast::Receiver<Arc<Watched>>,
    counters: Arc<Counters>,
}

impl Watcher {
    pub(super) fn new(rx: broadcast::Receiver<Arc<Watched>>, counters: Arc<Counters>) -> Watcher {
        Watcher { rx, counters }
    }

    /// The next event, or `None` once the episode's actor has ended.
    /// After `next` returned `None`: whether the episode moved to another replica rather than
    /// ended.
    pub fn moved(&self) -> bool {
        self.counters.moved.load(std::sync::atomic::Ordering::Relaxed)
    }

    pub async fn next(&mut self) -> Option<Next> {
        match self.rx.recv().await {
            Ok(event) => Some(Next::Event(event)),
            Err(broadcast::error::RecvError::Lagged(n)) => {
                self.counters.watch_skipped.fetch_add(n, std::sync::atomic::Ordering::Relaxed);
                metrics::counter!(metric_names::WATCH_SKIPPED).increment(n);
                Some(Next::Skipped(n))
            }
            Err(broadcast::error::RecvError::Closed) => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::Sources;
    use crate::fusion::safety::SafetyRule;

    fn feedback(version: u32) -> Watched {
        Watched::Feedback(WatchedFeedback {
            text: "slow down".into(),
            channel: Channel::Rest,
            understood: "Understood.".into(),
            changed: vec![],
            clamped: vec![],
            guidance_version: version,
        })
    }

    fn step(seq: u64) -> Watched {
        let robot = crowdsim::RobotState { px: 0.0, py: 0.0, vx: 0.0, vy: 0.0, radius: 0.3, theta: None };
        Watched::Step(WatchedStep {
            observation: Observation { t: seq as f64, robot, humans: vec![], user_id: None },
            command: Command {
                seq,
                t: seq as f64,
                vx: 0.0,
                vy: 0.0,
                linear_x: 0.0,
                linear_y: 0.0,
                angular_z: 0.0,
                valid_for_s: 0.5,
                method: crate::control::Method::Orca,
                guidance_version: 1,
                sources: Sources::default(),
                safety: SafetyRule::None,
                latency_us: 1,
            },
        })
    }

    #[tokio::test]
    async fn with_nobody_watching_no_event_is_built() {
        let (b, _weak) = Broadcaster::new();
        b.send_with(|| unreachable!("built without a viewer"));
    }

    #[tokio::test]
    async fn a_viewer_that_falls_behind_skips_the_oldest_events_and_they_are_counted() {
        let (b, weak) = Broadcaster::new();
        let counters = Arc::new(Counters::default());
        let mut w = Watcher::new(weak.upgrade().unwrap().subscribe(), counters.clone());
        let extra = 10;
        for seq in 0..(WATCH_BUFFER as u64 + extra) {
            b.send_with(|| step(seq));
        }
        assert!(matches!(w.next().await, Some(Next::Skipped(n)) if n == extra));
        match w.next().await {
            Some(Next::Event(e)) => assert_eq!(*e, step(extra), "the oldest kept event comes next"),
            other => panic!("{other:?}"),
        }
        assert_eq!(counters.view().watch_skipped, extra);
    }

    #[tokio::test]
    async fn every_viewer_gets_every_event_and_the_stream_ends_with_the_actor() {
        let (b, weak) = Broadcaster::new();
        let counters = Arc::new(Counters::default());
        let mut viewers: Vec<Watcher> =
            (0..5).map(|_| Watcher::new(weak.upgrade().unwrap().subscribe(), counters.clone())).collect();
        b.send_with(|| feedback(2));
        drop(b);
        for w in &mut viewers {
            assert!(matches!(w.next().await, Some(Next::Event(e)) if *e == feedback(2)));
            assert!(w.next().await.is_none(), "closed once the broadcaster is gone");
        }
        assert!(weak.upgrade().is_none(), "the handle cannot subscribe to an ended episode");
    }
}
