//! The large language feedback model (LFM): weighs a_RL (the RLNM's action) against a_LM (the
//! LNM's) and returns the fusion weights (s1, s2), each in [0, 1], summing to 1, that the decoder
//! uses as a = s1 a_RL + s2 a_LM.
//!
//! Both implementations run the paper's graph of thoughts (`graph::paper_graph`) on the engine in
//! `got`: layer 1 generates checklists for a_RL, a_LM and the pair, filled with numeric evidence
//! computed by code (`evidence`); layer 2 scores each action; layer 3 aggregates the scores into
//! weights; layer 4 refines them, and a KeepBest vertex keeps whichever weight pair gives the
//! better fused action by the code's evidence. `OfflineLfm` computes every thought numerically;
//! `OpenAiLfm` asks an OpenAI-compatible model for the Score and Refine thoughts. Every call
//! returns the whole graph (`GraphTrace`), on failure inside the error, for inspection.
//!
//! The navigator builds one `LfmInput` per cycle (the LNM's prompt comes from `lnm::hri_prompt`);
//! on an error it falls back to RLNM-only, which this module does not decide.

pub mod evidence;
pub mod got;
pub mod graph;
pub mod offline;
pub mod openai;

use std::sync::Arc;

use crowdsim::{Guidance, Observation, Vec2};

pub use got::{GotError, GraphTrace, Thought, ThoughtText, ThoughtValue, Written};
pub use offline::OfflineLfm;
pub use openai::OpenAiLfm;

#[derive(Debug, Clone, PartialEq)]
pub struct LfmInput {
    /// Observations, oldest first; the last one is now.
    pub history: Arc<[Observation]>,
    pub guidance: Guidance,
    pub a_rl: Vec2,
    pub a_lm: Vec2,
    /// a_M: the most recent executed actions, oldest first.
    pub recent_actions: Vec<Vec2>,
    /// T_HRI as the LNM saw it.
    pub lnm_prompt: String,
}

#[derive(Debug, Clone, PartialEq)]
pub struct LfmOutput {
    /// (s1, s2): the weights of a_RL and a_LM.
    pub weights: [f64; 2],
    pub graph: GraphTrace,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LfmError {
    #[error("the LFM needs at least one observation")]
    NoObservation,
    #[error("{0} is not a finite velocity")]
    NonFiniteAction(&'static str),
    /// A thought failed (LLM error, invalid answer) or the graph missed its deadline.
    #[error("LFM: {0}")]
    Graph(#[from] GotError),
    #[error("the LFM graph ended without valid weights: {0}")]
    NoWeights(String),
}

impl LfmError {
    /// A short label for counting fallbacks (`/metrics`).
    pub fn kind(&self) -> &'static str {
        match self {
            LfmError::NoObservation => "no_observation",
            LfmError::NonFiniteAction(_) => "non_finite_action",
            LfmError::Graph(GotError::Deadline { .. }) => "deadline",
            LfmError::Graph(GotError::Failed { .. }) => "thought_failed",
            LfmError::NoWeights(_) => "no_weights",
        }
    }

    /// The graph as far as it got, when it ran at all.
    pub fn graph(&self) -> Option<&GraphTrace> {
        match self {
            LfmError::Graph(e) => Some(e.trace()),
            _ => None,
        }
    }
}

#[async_trait::async_trait]
pub trait Lfm: Send + Sync {
    /// `offline` or `openai:<model>`, as shown in traces.
    fn name(&self) -> String;

    /// Whether `weigh` reads `LfmInput::lnm_prompt`; one that does not is given it empty, and the
    /// navigator only checks that it renders.
    fn reads_lnm_prompt(&self) -> bool {
        true
    }

    async fn weigh(&self, input: &LfmInput) -> Result<LfmOutput, LfmError>;
}
