//! The large language navigation model (LNM): the prompt T_HRI = {T_T, T_G, T_D, T_H, T_A} plus the
//! S2T-encoded state in, a_LM = [vx, vy] out.
//!
//! Two implementations behind `Lnm`: `OpenAiLnm` asks an OpenAI-compatible model and refuses any
//! answer that is missing, non-finite or over the speed limit; `OfflineLnm` is a deterministic
//! guidance-aware sampling planner (named "offline planner" wherever it appears) that scores
//! velocity candidates with the same evidence the offline LFM uses. Neither bounds the velocity
//! for execution: the decoder's safety filter does that, once, before a command leaves.
//!
//! The navigator builds one `LnmInput` per cycle, calls `act`, and hands `hri_prompt` of the same
//! input to the LFM (the paper feeds the LNM's prompt into the LFM).

pub mod offline;
pub mod openai;

use std::sync::Arc;

use crowdsim::{Guidance, Observation, Vec2};

use crate::llm::prompts::{PromptError, PromptId, Prompts};
use crate::llm::{BlockTrace, LlmError};
use crate::s2t::{self, S2tConfig};

pub use offline::OfflineLnm;
pub use openai::OpenAiLnm;

#[derive(Debug, Clone, PartialEq)]
pub struct LnmInput {
    /// Observations, oldest first; the last one is now (the last two only, when no block reads a
    /// prompt: `Lnm::reads_prompt`). Shared: the LFM's input holds the same.
    pub history: Arc<[Observation]>,
    pub guidance: Guidance,
    /// T_H: demonstrations first, then the episode's own executed history, as text (memory's job).
    pub memory: String,
    /// T_A: anything else worth saying (the user's latest words, a recent fallback); may be empty.
    pub additional: String,
}

impl LnmInput {
    pub fn now(&self) -> Result<&Observation, LnmError> {
        self.history.last().ok_or(LnmError::NoObservation)
    }

    /// The tick measured from the last two observations, else the default control tick.
    pub fn time_step(&self) -> f64 {
        match &self.history[..] {
            [.., a, b] if (b.t - a.t).is_finite() && b.t > a.t && b.t - a.t <= 2.0 => b.t - a.t,
            _ => crowdsim::CONTROL_TICK_S,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct LnmOutput {
    /// a_LM in m/s, world frame; finite and within the guidance's speed limit.
    pub velocity: Vec2,
    pub trace: BlockTrace,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LnmError {
    #[error("the LNM needs at least one observation")]
    NoObservation,
    #[error(transparent)]
    Prompt(#[from] PromptError),
    /// The model's call failed or its answer was refused (not JSON, missing, NaN, too fast, late).
    #[error("LNM: {0}")]
    Llm(#[from] LlmError),
}

impl LnmError {
    /// A short label for counting fallbacks (`/metrics`): the call outcome for LLM failures.
    pub fn kind(&self) -> &'static str {
        match self {
            LnmError::NoObservation => "no_observation",
            LnmError::Prompt(_) => "prompt",
            LnmError::Llm(e) => e.outcome().as_str(),
        }
    }
}

#[async_trait::async_trait]
pub trait Lnm: Send + Sync {
    /// `offline planner` or `openai:<model>`, as shown in traces.
    fn name(&self) -> String;

    /// Whether `act` reads more than the last two observations and the guidance: a prompt's
    /// history and memory text (`LnmInput::memory`). One that does not (the offline planner) is
    /// given the last two observations and no memory text, unless the LFM reads the prompt.
    fn reads_prompt(&self) -> bool {
        true
    }

    async fn act(&self, input: &LnmInput) -> Result<LnmOutput, LnmError>;
}

/// The slots of the LNM prompt, in the order `hri_prompt` fills them.
const HRI_SLOTS: [&str; 8] =
    ["time_step", "robot_radius", "max_speed", "guidance", "history", "additional", "state", "straight"];

/// T_HRI for `input`: the LNM prompt with every section filled. The LFM receives this same text.
pub fn hri_prompt(prompts: &Prompts, input: &LnmInput, cfg: &S2tConfig) -> Result<String, LnmError> {
    let now = input.now()?;
    let or_none = |s: &str| if s.trim().is_empty() { "none".to_string() } else { s.trim_end().to_string() };
    let values = [
        format!("{:.2}", input.time_step()),
        format!("{:.2}", now.robot.radius),
        format!("{:.2}", input.guidance.max_speed),
        s2t::encode_guidance(&input.guidance, cfg.decimals),
        or_none(&input.memory),
        or_none(&input.additional),
        s2t::encode(&input.history, &input.guidance, cfg),
        straight_line(now, &input.guidance),
    ];
    let slots: Vec<(&str, &str)> = HRI_SLOTS.iter().copied().zip(values.iter().map(String::as_str)).collect();
    Ok(prompts.render(PromptId::Lnm, &slots)?)
}

/// The speed of `straight_line`'s velocity as a share of the limit: a margin for a small model that
/// copies it rounded ("-0.98" written back as "-1.0" is over a 1 m/s limit, and refused).
const STRAIGHT_LINE_SHARE: f64 = 0.9;

/// The velocity straight to the navigation target just under the speed limit, as the LNM's
/// question states it, in the answer's own form (a small model copies an answer's form far more
/// reliably than it does arithmetic): `{"vx": 0.36, "vy": 0.00}`. The model still chooses whether
/// and how to deviate from it.
pub fn straight_line(now: &Observation, guidance: &Guidance) -> String {
    let p = now.robot.position();
    match crowdsim::task::navigation_target(now, guidance) {
        Some(target) if (target - p).norm() > 1e-9 => {
            let v = (target - p) * (STRAIGHT_LINE_SHARE * guidance.max_speed / (target - p).norm());
            let n = |x: f64| if x.abs() < 0.005 { 0.0 } else { x };
            format!("{{\"vx\": {:.2}, \"vy\": {:.2}}}", n(v.x), n(v.y))
        }
        Some(_) => "{\"vx\": 0.00, \"vy\": 0.00} (the robot is at the target)".to_string(),
        None => "{\"vx\": 0.00, \"vy\": 0.00} (there is no target now)".to_string(),
    }
}
