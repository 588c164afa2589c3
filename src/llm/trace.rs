//! `BlockTrace`: what a block (guidance parser, LNM) did on its latest call, kept so a user can see
//! why the robot did what it did. The server keeps the latest per episode and block and serves it;
//! the LFM's richer trace is `lfm::GraphTrace`, one thought per graph vertex. A part of either may be
//! `Written` only when it is read: a trace lives until the next cycle replaces it and is seldom read.

use std::sync::Arc;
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
    pub parsed: Written<serde_json::Value>,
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
        parsed: impl Into<Written<serde_json::Value>>,
    ) -> BlockTrace {
        BlockTrace {
            block: block.to_string(),
            backend: backend.to_string(),
            prompt,
            raw_answer,
            parsed: parsed.into(),
            started_at_ms: self.started_at_ms(),
            latency_ms: self.elapsed_ms(),
        }
    }
}

/// A part of a trace written when its block computes it (`Now`), or only when it is read (`OnRead`:
/// the trace served or compared, or a later thought's prompt), each time it is read. A trace is kept
/// until the next cycle replaces it and is rarely read, so what is written on reading costs nothing
/// in the cycles nobody looks at.
#[derive(Clone)]
pub enum Written<T> {
    Now(T),
    OnRead(Arc<dyn Fn() -> T + Send + Sync>),
}

impl<T> Written<T> {
    /// What `write` writes, each time it is read.
    pub fn on_read(write: impl Fn() -> T + Send + Sync + 'static) -> Self {
        Written::OnRead(Arc::new(write))
    }
}

impl<T: Clone> Written<T> {
    /// What it is now, written if it is written on reading.
    pub fn get(&self) -> std::borrow::Cow<'_, T> {
        match self {
            Written::Now(v) => std::borrow::Cow::Borrowed(v),
            Written::OnRead(f) => std::borrow::Cow::Owned(f()),
        }
    }
}

impl<T: Default> Default for Written<T> {
    fn default() -> Self {
        Written::Now(T::default())
    }
}

impl<T> From<T> for Written<T> {
    fn from(v: T) -> Self {
        Written::Now(v)
    }
}

impl<T: Clone + PartialEq> PartialEq for Written<T> {
    fn eq(&self, other: &Self) -> bool {
        self.get() == other.get()
    }
}

impl<T: Clone + std::fmt::Debug> std::fmt::Debug for Written<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        std::fmt::Debug::fmt(&*self.get(), f)
    }
}

impl<T: Clone + Serialize> Serialize for Written<T> {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        self.get().serialize(serializer)
    }
}

impl Written<serde_json::Value> {
    /// `value` kept as it is, written as JSON (as `serde_json::to_value` writes it) when read.
    pub fn deferred<T: Serialize + Send + Sync + 'static>(value: T) -> Self {
        Written::on_read(move || serde_json::to_value(&value).unwrap_or(serde_json::Value::Null))
    }

    /// The value as JSON.
    pub fn to_json(&self) -> std::borrow::Cow<'_, serde_json::Value> {
        self.get()
    }
}
