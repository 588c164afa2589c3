//! LLM providers: one OpenAI-compatible chat-completions client shared by the guidance parser, the
//! LNM and the LFM, plus the prompt templates they render and the traces they leave.
//!
//! - `config`: `LlmConfig` (one backend: URL, model, key, sampling, deadline, structured-output
//!   capability), the per-backend presets, and the clap `LlmArgs` that `salm serve` and `salm eval`
//!   flatten in (`--llm offline|openai`, `SALM_LLM_*`).
//! - `client`: `LlmClient::call`, one chat completion with JSON output, retried the way OpenAI's own
//!   SDK retries, bounded by a per-call deadline and a per-backend concurrency limit.
//! - `record`: the `LlmCallRecord` every call leaves, handed to a `CallSink` (the server stores them
//!   in SQLite; a no-op and an in-memory sink live here).
//! - `prompts`: the `prompts/` templates with `{{slot}}`s, embedded as defaults, checked at load.
//! - `trace`: `BlockTrace`, what each block last did, as the server exposes it.
//!
//! This module knows nothing of navigation: the blocks own their prompts' meaning and validate
//! what comes back; the client only guarantees transport, JSON shape and bookkeeping.

pub mod client;
pub mod config;
pub mod gbnf;
pub mod prompts;
pub mod record;
pub mod retry;
pub mod trace;

pub use client::{ChatRequest, JsonSchema, LlmClient, LlmReply};
pub use config::{
    BackendPreset, LlmArgs, LlmBackend, LlmChoice, LlmConfig, LlmConfigError, StructuredOutput,
};
pub use prompts::{PromptError, PromptId, Prompts};
pub use record::{CallOutcome, CallRole, CallSink, LlmCallRecord, MemorySink, NoopSink};
pub use trace::BlockTrace;

/// Why a chat completion did not yield a usable answer. Every case is final for this call: the
/// retries the client makes on its own have already happened.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LlmError {
    /// The call's deadline passed before an answer arrived (waiting for a slot included).
    #[error("no answer within the {deadline_ms} ms deadline (after {attempts} attempt(s))")]
    Deadline { deadline_ms: u64, attempts: u32 },
    /// The account has no quota left; retrying cannot help.
    #[error("the backend reports insufficient quota: {message}")]
    InsufficientQuota { message: String },
    /// The backend answered with an HTTP error (retries, if any, are exhausted).
    #[error("HTTP {status} from the backend after {attempts} attempt(s): {message}")]
    Http { status: u16, message: String, attempts: u32 },
    /// The backend could not be reached (refused, reset, DNS, TLS).
    #[error("cannot reach the backend after {attempts} attempt(s): {message}")]
    Connection { message: String, attempts: u32 },
    /// The model declined to answer (OpenAI's `message.refusal`).
    #[error("the model refused: {0}")]
    Refused(String),
    /// The answer was cut off by `max_tokens`, so it cannot be trusted to be complete.
    #[error("the answer was truncated at max_tokens")]
    Truncated,
    /// The HTTP body is not a chat completion, or it has no message content.
    #[error("malformed chat completion: {0}")]
    Protocol(String),
    /// The message content is not a JSON object.
    #[error("the answer is not JSON: {0}")]
    NotJson(String),
    /// The content is JSON but not what the block asked for (missing field, NaN, out of range).
    #[error("the answer is invalid: {0}")]
    Invalid(String),
}

impl LlmError {
    /// The outcome recorded for a call that ended with this error.
    pub fn outcome(&self) -> CallOutcome {
        match self {
            LlmError::Deadline { .. } => CallOutcome::Deadline,
            LlmError::InsufficientQuota { .. } => CallOutcome::QuotaExhausted,
            LlmError::Http { status: 429, .. } => CallOutcome::RateLimited,
            LlmError::Http { .. } => CallOutcome::HttpError,
            LlmError::Connection { .. } => CallOutcome::Connection,
            LlmError::Refused(_) => CallOutcome::Refused,
            LlmError::Truncated => CallOutcome::Truncated,
            LlmError::Protocol(_) => CallOutcome::Protocol,
            LlmError::NotJson(_) => CallOutcome::NotJson,
            LlmError::Invalid(_) => CallOutcome::Invalid,
        }
    }
}
