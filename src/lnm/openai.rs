//! `OpenAiLnm`: the LNM on an OpenAI-compatible model. The model sees T_HRI and answers
//! `{"vx": .., "vy": ..}`; an answer that is not exactly that (extra keys, strings, missing fields),
//! non-finite, or faster than the guidance's speed limit is refused as `LlmError::Invalid`. No
//! clamping happens here: a model that proposes 3 m/s under a 1 m/s limit has misread the scene,
//! and its direction is no more trustworthy than its speed.

use std::sync::{Arc, LazyLock};

use crowdsim::Vec2;
use serde_json::{Value, json};

use super::{Lnm, LnmError, LnmInput, LnmOutput, hri_prompt};
use crate::lfm::evidence::SPEED_EPS;
use crate::llm::prompts::{PromptId, Prompts};
use crate::llm::trace::TraceClock;
use crate::llm::{CallRole, ChatRequest, JsonSchema, LlmClient};
use crate::s2t::S2tConfig;

static VELOCITY_SCHEMA: LazyLock<JsonSchema> = LazyLock::new(|| JsonSchema {
    name: "lnm_velocity",
    schema: json!({
        "type": "object",
        "properties": {
            "vx": {"type": "number", "description": "velocity x, m/s, world frame"},
            "vy": {"type": "number", "description": "velocity y, m/s, world frame"},
        },
        "required": ["vx", "vy"],
        "additionalProperties": false,
    }),
});

pub struct OpenAiLnm {
    client: Arc<LlmClient>,
    prompts: Arc<Prompts>,
    s2t: S2tConfig,
}

impl OpenAiLnm {
    pub fn new(client: Arc<LlmClient>, prompts: Arc<Prompts>) -> Self {
        Self { client, prompts, s2t: S2tConfig::default() }
    }

    pub fn with_s2t(mut self, cfg: S2tConfig) -> Self {
        self.s2t = cfg;
        self
    }
}

/// `{"vx": number, "vy": number}` and nothing else, finite, at most `max_speed` fast.
pub fn parse_velocity(v: &Value, max_speed: f64) -> Result<Vec2, String> {
    let obj = v.as_object().ok_or("not an object")?;
    if let Some(extra) = obj.keys().find(|k| *k != "vx" && *k != "vy") {
        return Err(format!("unexpected field `{extra}`"));
    }
    let num = |k: &str| -> Result<f64, String> {
        let x = obj.get(k).ok_or(format!("missing `{k}`"))?;
        let x = x.as_f64().ok_or(format!("`{k}` is not a number: {x}"))?;
        if x.is_finite() { Ok(x) } else { Err(format!("`{k}` is not finite")) }
    };
    let (vx, vy) = (num("vx")?, num("vy")?);
    let speed = vx.hypot(vy);
    if speed > max_speed + SPEED_EPS {
        return Err(format!("speed {speed:.3} m/s exceeds the limit {max_speed:.3} m/s"));
    }
    Ok(Vec2::new(vx, vy))
}

#[async_trait::async_trait]
impl Lnm for OpenAiLnm {
    fn name(&self) -> String {
        self.client.label()
    }

    async fn act(&self, input: &LnmInput) -> Result<LnmOutput, LnmError> {
        let clock = TraceClock::start();
        let user = hri_prompt(&self.prompts, input, &self.s2t)?;
        let system = self.prompts.render(PromptId::LnmSystem, &[])?;
        let max_speed = input.guidance.max_speed;
        let request = ChatRequest {
            role: CallRole::Lnm,
            system: &system,
            user: &user,
            schema: &VELOCITY_SCHEMA,
            deadline: None,
        };
        let reply = self.client.call(request, |v| parse_velocity(v, max_speed)).await?;
        let (vx, vy) = (reply.value.x, reply.value.y);
        Ok(LnmOutput {
            velocity: reply.value,
            trace: clock.trace(
                "lnm",
                &self.client.label(),
                Some(format!("{system}\n\n{user}")),
                Some(reply.raw),
                json!({"vx": vx, "vy": vy, "attempts": reply.attempts}),
            ),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_two_finite_numbers_within_the_limit_pass() {
        assert_eq!(parse_velocity(&json!({"vx": 0.3, "vy": -0.4}), 1.0), Ok(Vec2::new(0.3, -0.4)));
        assert!(parse_velocity(&json!({"vx": 0.3}), 1.0).unwrap_err().contains("missing `vy`"));
        assert!(parse_velocity(&json!({"vx": "0.3", "vy": 0}), 1.0).is_err());
        assert!(parse_velocity(&json!({"vx": 0.9, "vy": 0.9}), 1.0).unwrap_err().contains("exceeds"));
        assert!(parse_velocity(&json!({"vx": 0.1, "vy": 0.0, "why": "x"}), 1.0).is_err());
    }
}
