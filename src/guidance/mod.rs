//! Guidance parser: the paper's high-level "LLM" module. Turns a user's sentence and the current
//! guidance into a guidance patch plus a short account of what was understood.
//!
//! Two implementations sit behind `GuidanceParser`: `offline` (a documented command grammar, the
//! default, deterministic, no network) and `openai` (any OpenAI-compatible endpoint). Whatever a
//! parser returns, the values in the patch are already clamped into the ranges of
//! `crowdsim::guidance`, and every clamp is reported in `ParseOutcome::clamped`.

mod grammar;
pub mod offline;
pub mod openai;

use std::collections::BTreeMap;

use crowdsim::{Guidance, GuidancePatch, Observation, Point, guidance::Field};

/// What a parser may look at besides the sentence.
#[derive(Debug, Clone, Copy)]
pub struct ParseContext<'a> {
    /// Named places of the episode ("door" -> (x, y)), matched case-insensitively.
    pub landmarks: &'a BTreeMap<String, Point>,
    /// Earlier guidance versions, oldest first (for "resume", "as before").
    pub history: &'a [Guidance],
    /// The latest observation, when one has arrived (for "come to me").
    pub observation: Option<&'a Observation>,
}

/// A value the parser had to bring into range; reported to the user, never silently applied.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Clamp {
    pub field: Field,
    pub requested: f64,
    pub applied: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct ParseOutcome {
    /// The update to apply; empty when nothing was understood.
    pub patch: GuidancePatch,
    /// A short sentence for the user: what was understood, or that nothing was.
    pub understood: String,
    pub clamped: Vec<Clamp>,
}

#[derive(Debug, thiserror::Error)]
pub enum ParseError {
    /// The backend failed (network, timeout, malformed answer); the guidance stays as it was.
    #[error("guidance parser backend failed: {0}")]
    Backend(String),
}

#[async_trait::async_trait]
pub trait GuidanceParser: Send + Sync {
    /// `offline` or `openai`, as shown to users.
    fn name(&self) -> &'static str;

    async fn parse(
        &self,
        text: &str,
        current: &Guidance,
        ctx: ParseContext<'_>,
    ) -> Result<ParseOutcome, ParseError>;
}
