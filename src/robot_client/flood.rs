//! The flooders behind `salm loadtest --flood N`: clients that each open their own episode and send
//! observation frames with `FLOOD_HUMANS` humans (the server's default `max_humans`) one after
//! another, as fast as the server takes them off the socket, never waiting for a command. They stand
//! for a misbehaving or overloaded robot; what they cost the well-behaved robots is what `load`
//! measures, and their own numbers are reported apart (`FloodReport`).
//!
//! Each flooder reads what the server sends on a task of its own, so the server's writes never
//! back up into its reads. Loopback only and bounded, like the rest of the load tool.

use std::sync::Arc;

use crowdsim::env::Env;
use crowdsim::scenario::Scenario;
use crowdsim::{HumanState, Observation};
use serde::Serialize;

use super::{Api, ClientError, Created, NewEpisode, ServerCounters, ServerFrame, Stream};

/// Humans in every flood frame: the server's default `max_humans`.
pub const FLOOD_HUMANS: usize = 256;
/// At most this many flooders (each one keeps a core of the client busy).
pub const MAX_FLOOD: usize = 16;
/// Humans stand on rings around the robot from this distance (m) outward, this far apart, so that
/// every planner has them all in view.
const FIRST_RING_M: f64 = 1.5;
const RING_SPACING_M: f64 = 0.6;

/// What the flooders did, and what the server counted for their episodes.
#[derive(Debug, Clone, Default, Serialize)]
pub struct FloodReport {
    pub clients: usize,
    pub connected: usize,
    pub humans_per_frame: usize,
    pub frames_sent: u64,
    pub frames_per_s: f64,
    /// Commands they were sent (they never wait for one).
    pub commands: u64,
    /// `error` frames they were sent.
    pub error_frames: u64,
    /// Observations the server took in for their episodes (its counters).
    pub server_observations: u64,
    /// Of those, replaced by a newer one before the episode decided.
    pub server_dropped_observations: u64,
    pub server_dropped_commands: u64,
    pub server_rejected_frames: u64,
    pub errors: u64,
    pub error_samples: Vec<String>,
}

/// One flooder, connected and ready.
pub struct Flooder {
    created: Created,
    stream: Stream,
    base: Observation,
}

#[derive(Default)]
pub struct FlooderStats {
    sent: u64,
    commands: u64,
    error_frames: u64,
    errors: Vec<String>,
}

/// Creates the flooder's episode (a scene from `seed`, so its robot and goal are real) and connects.
pub async fn setup(
    api: &Api,
    scenario: &Scenario,
    task: crowdsim::Task,
    method: Option<String>,
    seed: u64,
) -> Result<Flooder, ClientError> {
    let mut env = Env::new(scenario, task, seed)?;
    let (body, _) = NewEpisode::for_env(&mut env, method);
    let created = api.create(&body).await?;
    let (stream, _) =
        Stream::connect(&created.ws_url, &created.token, std::time::Duration::from_secs(30)).await?;
    Ok(Flooder { created, stream, base: env.observation() })
}

/// The flood frame at step `k`: the robot where its scene put it, and `FLOOD_HUMANS` humans on rings
/// around it, each ring turning so that consecutive frames differ.
pub fn frame(base: &Observation, k: u64, time_step: f64) -> Observation {
    let t = base.t + k as f64 * time_step;
    let (cx, cy) = (base.robot.px, base.robot.py);
    let per_ring = 16;
    let humans = (0..FLOOD_HUMANS)
        .map(|i| {
            let ring = (i / per_ring) as f64;
            let r = FIRST_RING_M + ring * RING_SPACING_M;
            // Outer rings walk slower in angle so every human moves at about 1 m/s.
            let omega = 1.0 / r;
            let a = (i % per_ring) as f64 / per_ring as f64 * std::f64::consts::TAU + ring * 0.3 + omega * t;
            HumanState {
                id: i as u32,
                px: cx + r * a.cos(),
                py: cy + r * a.sin(),
                vx: -a.sin(),
                vy: a.cos(),
                radius: 0.3,
            }
        })
        .collect();
    Observation { t, robot: base.robot, humans, user_id: None }
}

/// Sends flood frames until `deadline`, each as soon as the last one is taken; reads and counts what
/// comes back meanwhile.
pub async fn run(f: Flooder, time_step: f64, deadline: tokio::time::Instant) -> (Created, FlooderStats) {
    let Flooder { created, stream, base } = f;
    let (mut tx, mut rx) = stream.split();
    let stats = Arc::new(std::sync::Mutex::new(FlooderStats::default()));
    let reader_stats = stats.clone();
    let reader = tokio::spawn(async move {
        loop {
            let frame = rx.next_untimed("reading frames").await;
            let mut s = reader_stats.lock().unwrap_or_else(|e| e.into_inner());
            match frame {
                Ok(ServerFrame::Command(_)) => s.commands += 1,
                Ok(ServerFrame::Error(_)) => s.error_frames += 1,
                Ok(ServerFrame::Guidance(_)) => {}
                // The connection ended (by the sender's close, or the server's).
                Err(_) => break,
            }
        }
    });
    let mut sent = 0;
    let mut error = None;
    let flood = async {
        loop {
            if let Err(e) = tx.send_observation(&frame(&base, sent, time_step)).await {
                error = Some(e.to_string());
                break;
            }
            sent += 1;
            // While the server keeps taking frames the send never waits; yield so that the robots
            // sharing this client's runtime are not measured behind the flood.
            tokio::task::yield_now().await;
        }
    };
    let _ = tokio::time::timeout_at(deadline, flood).await;
    tx.close().await;
    let _ = tokio::time::timeout(std::time::Duration::from_secs(2), reader).await;
    let mut stats = std::mem::take(&mut *stats.lock().unwrap_or_else(|e| e.into_inner()));
    stats.sent = sent;
    stats.errors.extend(error);
    (created, stats)
}

impl FloodReport {
    pub fn new(clients: usize) -> Self {
        Self { clients, humans_per_frame: FLOOD_HUMANS, ..Default::default() }
    }

    pub fn error(&mut self, e: impl std::fmt::Display) {
        self.errors += 1;
        if self.error_samples.len() < super::ERROR_SAMPLES {
            self.error_samples.push(e.to_string());
        }
    }

    pub fn merge(&mut self, s: FlooderStats) {
        self.frames_sent += s.sent;
        self.commands += s.commands;
        self.error_frames += s.error_frames;
        for e in s.errors {
            self.error(e);
        }
    }

    pub fn add_counters(&mut self, c: &ServerCounters) {
        self.server_observations += c.observations;
        self.server_dropped_observations += c.dropped_observations;
        self.server_dropped_commands += c.dropped_commands;
        self.server_rejected_frames += c.rejected_frames;
    }
}
