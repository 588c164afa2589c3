//! `BlockTrace`: what a block (guidance parser, LNM) did on its latest call, kept so a user can see
//! why the robot did what it did. The server keeps the latest per episode and block and serves it;
//! the LFM's richer trace is `lfm::GraphTrace`, one thought per graph vertex.

use std::time::{Instant, SystemTime};

use serde::Serialize;

#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct BlockTrace {
    /// `guidance`, `lnm` or `lfm`.
    pub block: String,
    /// `offline planner`, `offline grammar`, or `openai:<model>`.
    pub backend: String,
    /// The rendered prompt (system and user message), when the backend uses one.
    pub prompt: Option<String>,
    /// The model's answer as written, when there was one.
    pub raw_answer: Option<String>,
    /// What the block made of it (its output, and for the offline planner its scoring).
    #[schema(value_type = Object)]
    pub parsed: serde_json::Value,
    /// Wall-clock start, milliseconds since the Unix epoch.
    pub started_at_ms: u64,
    pub latency_ms: f64,
}

/// The start of a traced call: a wall-clock stamp for `started_at_ms` and a monotonic one for
/// `latency_ms`.
#[derive(Debug, Clone, Copy)]
pub struct TraceClock {
    wall: SystemTime,
    mono: Instant,
}

impl TraceClock {
    pub fn start() -> Self {
        Self { wall: SystemTime::now(), mono: Instant::now() }
    }

    pub fn started_at_ms(&self) -> u64 {
        self.wall.duration_since(SystemTime::UNIX_EPOCH).map_or(0, |d| d.as_millis() as u64)
    }

    pub fn elapsed_ms(&self) -> f64 {
        self.mono.elapsed().as_secs_f64() * 1000.0
    }

    /// A trace stamped from this clock.
    pub fn trace(
        &self,
        block: &str,
        backend: &str,
        prompt: Option<String>,
        raw_answer: Option<String>,
        parsed: serde_json::Value,
    ) -> BlockTrace {
        BlockTrace {
            block: block.to_string(),
            backend: backend.to_string(),
            prompt,
            raw_answer,
            parsed,
            started_at_ms: self.started_at_ms(),
            latency_ms: self.elapsed_ms(),
        }
    }
}
