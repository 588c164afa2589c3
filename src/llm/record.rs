//! The record every LLM call leaves (role, model, latency, tokens, outcome, prompt hash) and the
//! `CallSink` it is handed to. The server's sink writes the LLM-calls table; this module only
//! defines the record and two sinks that need no storage. The prompt itself is not in the record,
//! only its SHA-256, so the table stays small and can be joined against traces that keep the text.

use std::collections::BTreeMap;
use std::sync::Mutex;

use serde::Serialize;
use sha2::{Digest, Sha256};

/// Which block made the call.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CallRole {
    Guidance,
    Lnm,
    LfmScore,
    LfmRefine,
}

impl CallRole {
    pub fn as_str(self) -> &'static str {
        match self {
            CallRole::Guidance => "guidance",
            CallRole::Lnm => "lnm",
            CallRole::LfmScore => "lfm_score",
            CallRole::LfmRefine => "lfm_refine",
        }
    }
}

/// How a call ended, as stored and counted in `/metrics`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CallOutcome {
    Ok,
    Deadline,
    QuotaExhausted,
    RateLimited,
    HttpError,
    Connection,
    Refused,
    Truncated,
    Protocol,
    NotJson,
    Invalid,
}

impl CallOutcome {
    pub fn as_str(self) -> &'static str {
        match self {
            CallOutcome::Ok => "ok",
            CallOutcome::Deadline => "deadline",
            CallOutcome::QuotaExhausted => "quota_exhausted",
            CallOutcome::RateLimited => "rate_limited",
            CallOutcome::HttpError => "http_error",
            CallOutcome::Connection => "connection",
            CallOutcome::Refused => "refused",
            CallOutcome::Truncated => "truncated",
            CallOutcome::Protocol => "protocol",
            CallOutcome::NotJson => "not_json",
            CallOutcome::Invalid => "invalid",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LlmCallRecord {
    pub role: CallRole,
    pub model: String,
    /// Wall-clock start, milliseconds since the Unix epoch.
    pub started_at_ms: u64,
    /// From the call's start to its outcome, queueing and retries included.
    pub latency_ms: u64,
    pub attempts: u32,
    pub prompt_tokens: Option<u32>,
    pub completion_tokens: Option<u32>,
    pub outcome: CallOutcome,
    /// The error's message when the outcome is not `ok`.
    pub error: Option<String>,
    /// SHA-256 (lower-case hex) of the system and user messages, separated by a NUL byte.
    pub prompt_hash: String,
}

/// Where call records go. Called once per call, on the caller's task: keep it cheap and
/// non-blocking (queue to a writer rather than write to disk inline).
pub trait CallSink: Send + Sync {
    fn record(&self, record: LlmCallRecord);
}

/// Drops every record (offline runs, tests that do not look).
#[derive(Debug, Default, Clone, Copy)]
pub struct NoopSink;

impl CallSink for NoopSink {
    fn record(&self, _record: LlmCallRecord) {}
}

/// Keeps every record in memory, in arrival order (tests, short evaluations).
#[derive(Debug, Default)]
pub struct MemorySink {
    records: Mutex<Vec<LlmCallRecord>>,
}

impl MemorySink {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn records(&self) -> Vec<LlmCallRecord> {
        self.records.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }
}

impl CallSink for MemorySink {
    fn record(&self, record: LlmCallRecord) {
        self.records.lock().unwrap_or_else(|e| e.into_inner()).push(record);
    }
}

/// What a call summary needs of one call, stored or in memory.
#[derive(Debug, Clone, Copy)]
pub struct CallFacts<'a> {
    pub role: &'a str,
    pub latency_ms: u64,
    pub outcome: &'a str,
    pub prompt_tokens: Option<u64>,
    pub completion_tokens: Option<u64>,
}

impl<'a> From<&'a LlmCallRecord> for CallFacts<'a> {
    fn from(r: &'a LlmCallRecord) -> Self {
        Self {
            role: r.role.as_str(),
            latency_ms: r.latency_ms,
            outcome: r.outcome.as_str(),
            prompt_tokens: r.prompt_tokens.map(u64::from),
            completion_tokens: r.completion_tokens.map(u64::from),
        }
    }
}

/// One role's calls summarised (`salm calls`, `salm eval`'s report).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RoleSummary {
    pub role: String,
    pub calls: usize,
    /// Outcome -> count (`ok`, `deadline`, `invalid`, ...).
    pub outcomes: BTreeMap<String, usize>,
    pub p50_ms: u64,
    pub p95_ms: u64,
    pub max_ms: u64,
    pub mean_prompt_tokens: Option<f64>,
    pub mean_completion_tokens: Option<f64>,
}

/// Per role, in the pipeline's order; latency percentiles over every call, whatever its outcome
/// (a call that ran out of time counts at its deadline).
pub fn summarise<'a>(calls: impl IntoIterator<Item = CallFacts<'a>>) -> Vec<RoleSummary> {
    let order = ["guidance", "lnm", "lfm_score", "lfm_refine"];
    let mut by_role: BTreeMap<(usize, &str), Vec<CallFacts<'a>>> = BTreeMap::new();
    for c in calls {
        let rank = order.iter().position(|o| *o == c.role).unwrap_or(order.len());
        by_role.entry((rank, c.role)).or_default().push(c);
    }
    by_role
        .into_iter()
        .map(|((_, role), calls)| {
            let mut lat: Vec<u64> = calls.iter().map(|c| c.latency_ms).collect();
            lat.sort_unstable();
            let pct = |p: f64| lat[((lat.len() - 1) as f64 * p).round() as usize];
            let mean = |f: fn(&CallFacts<'a>) -> Option<u64>| {
                let v: Vec<f64> = calls.iter().filter_map(f).map(|x| x as f64).collect();
                (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
            };
            let mut outcomes = BTreeMap::new();
            for c in &calls {
                *outcomes.entry(c.outcome.to_string()).or_insert(0) += 1;
            }
            RoleSummary {
                role: role.to_string(),
                calls: calls.len(),
                outcomes,
                p50_ms: pct(0.5),
                p95_ms: pct(0.95),
                max_ms: *lat.last().unwrap_or(&0),
                mean_prompt_tokens: mean(|c| c.prompt_tokens),
                mean_completion_tokens: mean(|c| c.completion_tokens),
            }
        })
        .collect()
}

/// The `prompt_hash` of a system + user message pair.
pub fn prompt_hash(system: &str, user: &str) -> String {
    let mut hasher = Sha256::new();
    hasher.update(system.as_bytes());
    hasher.update([0u8]);
    hasher.update(user.as_bytes());
    hex(&hasher.finalize())
}

fn hex(bytes: &[u8]) -> String {
    use std::fmt::Write;
    bytes.iter().fold(String::with_capacity(bytes.len() * 2), |mut s, b| {
        let _ = write!(s, "{b:02x}");
        s
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prompt_hash_is_sha256_hex_and_separates_the_messages() {
        // sha256("") is the well-known e3b0...; with the NUL separator the empty pair is sha256("\0").
        assert_eq!(prompt_hash("", ""), "6e340b9cffb37a989ca544e6bb780a2c78901d3fb33738768511a30617afa01d");
        assert_ne!(prompt_hash("ab", "c"), prompt_hash("a", "bc"));
        assert_eq!(prompt_hash("s", "u").len(), 64);
    }

    fn facts(role: &'static str, latency_ms: u64, outcome: &'static str) -> CallFacts<'static> {
        CallFacts { role, latency_ms, outcome, prompt_tokens: Some(100), completion_tokens: None }
    }

    #[test]
    fn roles_come_in_pipeline_order_with_their_percentiles_and_outcomes() {
        let mut calls: Vec<CallFacts> = (1..=20).map(|i| facts("lnm", i * 100, "ok")).collect();
        calls.push(facts("guidance", 50, "deadline"));
        let s = summarise(calls);
        assert_eq!(s.iter().map(|r| r.role.as_str()).collect::<Vec<_>>(), ["guidance", "lnm"]);
        let lnm = &s[1];
        assert_eq!((lnm.calls, lnm.p50_ms, lnm.p95_ms, lnm.max_ms), (20, 1100, 1900, 2000));
        assert_eq!(lnm.outcomes["ok"], 20);
        assert_eq!(lnm.mean_prompt_tokens, Some(100.0));
        assert_eq!(lnm.mean_completion_tokens, None);
        assert_eq!(s[0].outcomes["deadline"], 1);
    }
}
