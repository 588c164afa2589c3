//! `OfflineLfm`: the paper's LFM graph with every thought computed by code. Score is
//! `evidence::action_score`; Refine moves half of the weight gap toward the better-scored action
//! when that makes the fused action score higher, and keeps the aggregate weights otherwise.
//! Deterministic: the same input gives the same weights and the same thought texts.

use std::sync::Arc;
use std::time::Duration;

use serde_json::json;

use super::evidence::{ActionEvidence, Horizon};
use super::got::{Thought, ThoughtOut};
use super::graph::{self, Action, Judge, Refined, Scene};
use super::{Lfm, LfmError, LfmInput, LfmOutput};

pub const NAME: &str = "offline";

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OfflineLfm {
    pub horizon: Horizon,
    pub deadline: Duration,
}

impl Default for OfflineLfm {
    fn default() -> Self {
        Self { horizon: Horizon::default(), deadline: Duration::from_secs(1) }
    }
}

#[async_trait::async_trait]
impl Lfm for OfflineLfm {
    fn name(&self) -> String {
        NAME.to_string()
    }

    async fn weigh(&self, input: &LfmInput) -> Result<LfmOutput, LfmError> {
        graph::run(Arc::new(NumericJudge), input, self.horizon, self.deadline, NAME).await
    }
}

struct NumericJudge;

/// The one-line reason a score is what it is, worst finding first.
fn reasons(ev: &ActionEvidence) -> String {
    let mut r = Vec::new();
    if let Some(t) = ev.collision_at_s {
        r.push(format!("collision predicted at {t:.2} s"));
    }
    if !ev.norm_ok {
        r.push("advances toward a pedestrian who goes first".to_string());
    }
    if !ev.distance_ok {
        r.push(format!("gap {:.2} m below the social distance", ev.min_separation_m));
    }
    if !ev.speed_ok {
        r.push("over the speed limit".to_string());
    }
    if let (Some(now), Some(after)) = (ev.target_distance_now, ev.target_distance_after) {
        r.push(format!("progress {:+.2} m", now - after));
    }
    if r.is_empty() { "no findings".to_string() } else { r.join("; ") }
}

#[async_trait::async_trait]
impl Judge for NumericJudge {
    async fn score(
        &self,
        scene: &Scene,
        action: Action,
        _own: &Thought,
        _pair: &Thought,
    ) -> Result<ThoughtOut, String> {
        let score = scene.score_of(action);
        Ok(ThoughtOut {
            text: format!("{} scores {score:.3}: {}", action.label(), reasons(scene.evidence(action))),
            score: Some(score),
            value: json!({"score": score}),
            ..Default::default()
        })
    }

    async fn refine(&self, scene: &Scene, aggregate: &Thought, _pair: &Thought) -> Result<Refined, String> {
        let v = &aggregate.value;
        let (Some(s1), Some(s2)) = (v["s1"].as_f64(), v["s2"].as_f64()) else {
            return Err(format!("aggregate carries no weights: {v}"));
        };
        let better = if v["score_rl"].as_f64() >= v["score_lm"].as_f64() { [1.0, 0.0] } else { [0.0, 1.0] };
        let shifted = [s1 + 0.5 * (better[0] - s1), s2 + 0.5 * (better[1] - s2)];
        let keep = [s1, s2];
        let (weights, text) = if scene.fused_score(shifted) > scene.fused_score(keep) + 1e-9 {
            (
                shifted,
                "moved half of the weight gap toward the better-scored action: its fused action scores higher",
            )
        } else {
            (
                keep,
                "kept the aggregate weights: shifting toward the better action does not improve the fused action",
            )
        };
        Ok(Refined { weights, text: text.to_string(), prompt: None, raw_answer: None })
    }
}
