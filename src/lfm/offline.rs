//! `OfflineLfm`: the paper's LFM graph with every thought computed by code. Score is
//! `evidence::action_score`; Refine starts from a fixed blend of a_RL and a_LM for the task
//! (`start_blend`) and leaves it only for a weight pair (the aggregate's, or a_LM's share on a
//! quarter grid from a_RL alone to a_LM alone) whose fused action scores clearly higher
//! (`REFINE_MARGIN`).
//! Deterministic: the same input gives the same weights and the same thought texts.

use std::sync::Arc;
use std::time::Duration;

use crowdsim::Task;
use serde_json::json;

use super::evidence::{ActionEvidence, Horizon};
use super::got::{Thought, ThoughtOut, ThoughtText, ThoughtValue};
use super::graph::{self, Action, Judge, Refined, Scene};
use super::{Lfm, LfmError, LfmInput, LfmOutput};

pub const NAME: &str = "offline";
/// Refine tries a_LM's share at 0, 1/REFINE_GRID, ..., 1.
const REFINE_GRID: u32 = 4;
/// How much higher (in `action_score`, 0..1) a weight pair's fused action must score for Refine to
/// leave its starting blend. The score is computed against constant-velocity pedestrians, and the
/// weights that maximise it are the ones whose prediction is most flattering, so Refine does not
/// chase the best score each tick: a margin this size leaves the blend only when it breaks a rule
/// another pair keeps (predicted collision, pedestrian-first, speed, the follow band). The graph's
/// KeepBest still takes the aggregate's weights (proportional to the two scores) when they score
/// higher than the pair Refine kept.
pub const REFINE_MARGIN: f64 = 0.3;
/// a_LM's share of the blend Refine starts from, in P2P: crossing to a goal, more of the planner
/// gets there sooner ...
pub const START_LM_SHARE_P2P: f64 = 0.65;
/// ... and in HF: following a user, more of the RLNM gives a smoother ride. How the margin and
/// both shares were chosen: docs/results.md, "The offline blocks' settings".
pub const START_LM_SHARE_HF: f64 = 0.35;

/// The weights Refine starts from for `task`.
pub fn start_blend(task: Task) -> [f64; 2] {
    let lm = match task {
        Task::P2p => START_LM_SHARE_P2P,
        Task::Hf => START_LM_SHARE_HF,
    };
    [1.0 - lm, lm]
}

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

    /// Every thought is computed from the numbers; T_HRI is for a model to read.
    fn reads_lnm_prompt(&self) -> bool {
        false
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
        let ev = scene.evidence(action).clone();
        Ok(ThoughtOut {
            text: ThoughtText::on_read(move || {
                format!("{} scores {score:.3}: {}", action.label(), reasons(&ev))
            }),
            score: Some(score),
            value: ThoughtValue::on_read(move || json!({"score": score})),
            ..Default::default()
        })
    }

    async fn refine(&self, scene: &Scene, aggregate: &Thought, _pair: &Thought) -> Result<Refined, String> {
        let v = aggregate.value.to_json();
        let (Some(s1), Some(s2)) = (v["s1"].as_f64(), v["s2"].as_f64()) else {
            return Err(format!("aggregate carries no weights: {v}"));
        };
        // Local search from the task's starting blend: the aggregate weights, then a_LM's share on a
        // quarter grid from a_RL alone to a_LM alone. A pair replaces the blend only when its fused
        // action scores more than REFINE_MARGIN higher; among those the highest wins, ties keep the
        // earlier.
        let start = start_blend(scene.input.guidance.task);
        let kept = scene.fused_score(start);
        let mut best = (start, kept);
        let grid = (0..=REFINE_GRID).map(|k| {
            let w2 = k as f64 / REFINE_GRID as f64;
            [1.0 - w2, w2]
        });
        for w in std::iter::once([s1, s2]).chain(grid) {
            let score = scene.fused_score(w);
            if score > kept + REFINE_MARGIN && score > best.1 + 1e-9 {
                best = (w, score);
            }
        }
        let text = ThoughtText::on_read(move || {
            if best.0 == start {
                format!(
                    "kept the starting blend s1={:.2}, s2={:.2} (fused action scores {kept:.3}): no weight pair, the aggregate's included, scores more than {REFINE_MARGIN} higher",
                    start[0], start[1]
                )
            } else {
                format!(
                    "the starting blend scores {kept:.3}; searched a_LM's share in steps of 1/{REFINE_GRID}: s1={:.2}, s2={:.2} makes the fused action score {:.3}",
                    best.0[0], best.0[1], best.1
                )
            }
        });
        Ok(Refined { weights: best.0, text, prompt: None, raw_answer: None })
    }
}
