//! `OpenAiLfm`: the paper's LFM graph with the Score and Refine thoughts asked of an
//! OpenAI-compatible model. The model reads the LNM's prompt and the checklists the code filled
//! with evidence, and answers `{"score", "rationale"}` or `{"s1", "s2", "rationale"}`. Answers out
//! of [0, 1], non-finite or malformed fail their thought (and so the graph), never get clamped:
//! the navigator then falls back to RLNM-only. Every LLM call is bounded by the graph's deadline.

use std::sync::{Arc, LazyLock};
use std::time::Duration;

use serde_json::{Map, Value, json};

use super::evidence::{self, Horizon};
use super::got::{Thought, ThoughtOut};
use super::graph::{self, Action, Judge, Refined, Scene};
use super::{Lfm, LfmError, LfmInput, LfmOutput};
use crate::llm::prompts::{PromptId, Prompts};
use crate::llm::{CallRole, ChatRequest, JsonSchema, LlmClient};

static SCORE_SCHEMA: LazyLock<JsonSchema> = LazyLock::new(|| JsonSchema {
    name: "lfm_score",
    schema: json!({
        "type": "object",
        "properties": {
            "score": {"type": "number", "description": "0 = unsafe or useless, 1 = safe, compliant, good progress"},
            "rationale": {"type": "string"},
        },
        "required": ["score", "rationale"],
        "additionalProperties": false,
    }),
});

static REFINE_SCHEMA: LazyLock<JsonSchema> = LazyLock::new(|| JsonSchema {
    name: "lfm_refine",
    schema: json!({
        "type": "object",
        "properties": {
            "s1": {"type": "number", "description": "weight of a_RL, 0 to 1"},
            "s2": {"type": "number", "description": "weight of a_LM, 0 to 1"},
            "rationale": {"type": "string"},
        },
        "required": ["s1", "s2", "rationale"],
        "additionalProperties": false,
    }),
});

/// Rationales longer than this are cut in the trace (they are shown, not parsed).
const MAX_RATIONALE_CHARS: usize = 600;

pub struct OpenAiLfm {
    client: Arc<LlmClient>,
    prompts: Arc<Prompts>,
    pub horizon: Horizon,
    /// For the whole graph; the two Score calls run concurrently, Refine after them.
    pub deadline: Duration,
    /// For a small local model: one-line checklists (`evidence::checklist_line`) in the prompts
    /// instead of the full ones (the graph's thoughts keep the full text), and the graph's calls
    /// one at a time (`LlmJudge::one_at_a_time`).
    pub compact: bool,
}

impl OpenAiLfm {
    pub fn new(client: Arc<LlmClient>, prompts: Arc<Prompts>, deadline: Duration) -> Self {
        Self { client, prompts, horizon: Horizon::default(), deadline, compact: false }
    }

    /// The same with one-line checklists in its prompts (`compact`).
    pub fn compact(self, compact: bool) -> Self {
        Self { compact, ..self }
    }

    /// The same, predicting over `horizon` (the control tick's).
    pub fn with_horizon(self, horizon: Horizon) -> Self {
        Self { horizon, ..self }
    }
}

#[async_trait::async_trait]
impl Lfm for OpenAiLfm {
    fn name(&self) -> String {
        self.client.label()
    }

    async fn weigh(&self, input: &LfmInput) -> Result<LfmOutput, LfmError> {
        let judge = Arc::new(LlmJudge {
            client: Arc::clone(&self.client),
            prompts: Arc::clone(&self.prompts),
            compact: self.compact,
            one_at_a_time: tokio::sync::Mutex::new(()),
        });
        graph::run(judge, input, self.horizon, self.deadline, &self.client.label()).await
    }
}

struct LlmJudge {
    client: Arc<LlmClient>,
    prompts: Arc<Prompts>,
    compact: bool,
    /// With `compact` (a local model, which serves one prompt at a time and caches its prefix),
    /// the graph's calls go one after the other: the second Score then reads only what differs
    /// from the first, and each call's latency is its own, not a wait behind the other.
    one_at_a_time: tokio::sync::Mutex<()>,
}

/// The number at `key`, finite and in [0, 1].
fn unit(obj: &Map<String, Value>, key: &str) -> Result<f64, String> {
    let v = obj.get(key).ok_or(format!("missing `{key}`"))?;
    let x = v.as_f64().ok_or(format!("`{key}` is not a number: {v}"))?;
    if x.is_finite() && (0.0..=1.0).contains(&x) {
        Ok(x)
    } else {
        Err(format!("`{key}` = {x} is not in [0, 1]"))
    }
}

fn rationale(obj: &Map<String, Value>) -> Result<String, String> {
    let r = obj.get("rationale").and_then(Value::as_str).ok_or("missing or non-string `rationale`")?;
    Ok(r.chars().take(MAX_RATIONALE_CHARS).collect())
}

fn only_keys(obj: &Map<String, Value>, keys: &[&str]) -> Result<(), String> {
    match obj.keys().find(|k| !keys.contains(&k.as_str())) {
        Some(extra) => Err(format!("unexpected field `{extra}`")),
        None => Ok(()),
    }
}

impl LlmJudge {
    /// Renders `prompt`, asks the model under the graph's deadline, and parses with `parse`;
    /// returns the value, the user prompt and the raw answer for the thought.
    async fn ask<T>(
        &self,
        scene: &Scene,
        role: CallRole,
        prompt: PromptId,
        slots: &[(&str, &str)],
        schema: &JsonSchema,
        parse: impl FnOnce(&Map<String, Value>) -> Result<T, String>,
    ) -> Result<(T, String, String), String> {
        // The LNM's system message, so this prompt's prefix is the LNM call's (see `PromptId`).
        let system = self.prompts.render(PromptId::LnmSystem, &[]).map_err(|e| e.to_string())?;
        let user = self.prompts.render(prompt, slots).map_err(|e| e.to_string())?;
        let request =
            ChatRequest { role, system: &system, user: &user, schema, deadline: Some(scene.deadline) };
        let _turn = if self.compact { Some(self.one_at_a_time.lock().await) } else { None };
        let reply = self
            .client
            .call(request, |v| parse(v.as_object().ok_or("not an object")?))
            .await
            .map_err(|e| e.to_string())?;
        Ok((reply.value, user, reply.raw))
    }
}

#[async_trait::async_trait]
impl Judge for LlmJudge {
    async fn score(
        &self,
        scene: &Scene,
        action: Action,
        own: &Thought,
        pair: &Thought,
    ) -> Result<ThoughtOut, String> {
        let g = &scene.input.guidance;
        let (own_text, pair_text) = if self.compact {
            (
                evidence::checklist_line(action.label(), scene.evidence(action), g),
                evidence::pair_line(&scene.pair, g),
            )
        } else {
            (own.text.to_text().into_owned(), pair.text.to_text().into_owned())
        };
        let slots = [
            ("lnm_prompt", scene.input.lnm_prompt.as_str()),
            ("action_name", action.description()),
            ("checklist", own_text.as_str()),
            ("pair", pair_text.as_str()),
        ];
        let ((score, why), user, raw) = self
            .ask(scene, CallRole::LfmScore, PromptId::LfmScore, &slots, &SCORE_SCHEMA, |obj| {
                only_keys(obj, &["score", "rationale"])?;
                Ok((unit(obj, "score")?, rationale(obj)?))
            })
            .await?;
        Ok(ThoughtOut {
            text: format!("{} scores {score:.3}: {why}", action.label()).into(),
            score: Some(score),
            value: json!({"score": score}).into(),
            prompt: Some(user),
            raw_answer: Some(raw),
        })
    }

    async fn refine(&self, scene: &Scene, aggregate: &Thought, pair: &Thought) -> Result<Refined, String> {
        let (pair_text, aggregate_text) = if self.compact {
            let v = aggregate.value.to_json();
            let n = |k: &str| v.get(k).and_then(Value::as_f64).unwrap_or(0.0);
            (
                evidence::pair_line(&scene.pair, &scene.input.guidance),
                format!(
                    "scores a_RL {:.2}, a_LM {:.2}, so s1={:.2}, s2={:.2}",
                    n("score_rl"),
                    n("score_lm"),
                    n("s1"),
                    n("s2")
                ),
            )
        } else {
            (pair.text.to_text().into_owned(), aggregate.text.to_text().into_owned())
        };
        let slots = [
            ("lnm_prompt", scene.input.lnm_prompt.as_str()),
            ("aggregate", aggregate_text.as_str()),
            ("pair", pair_text.as_str()),
        ];
        let ((weights, why), user, raw) = self
            .ask(scene, CallRole::LfmRefine, PromptId::LfmRefine, &slots, &REFINE_SCHEMA, |obj| {
                only_keys(obj, &["s1", "s2", "rationale"])?;
                let w = [unit(obj, "s1")?, unit(obj, "s2")?];
                graph::normalise(w)?;
                Ok((w, rationale(obj)?))
            })
            .await?;
        Ok(Refined { weights, text: why.into(), prompt: Some(user), raw_answer: Some(raw) })
    }
}
