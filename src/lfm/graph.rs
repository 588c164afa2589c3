//! The paper's LFM graph of thoughts, and the operations both backends share.
//!
//! ```text
//! layer 1  checklist_rl      checklist_lm      checklist_pair      (Generate: evidence by code)
//!              |    \______________|___________/    |
//! layer 2  score_rl                score_lm          |             (Score: the backend's judge)
//!              \_________ aggregate _________/       |             (Aggregate: normalised scores,
//! layer 3           (also reads both checklists)     |              also reads both checklists)
//! layer 4               refine ---------------------/              (Refine: the backend's judge)
//!                       keep_best (refine, aggregate)              (KeepBest: better fused action)
//! ```
//!
//! Generate and Aggregate are code in both backends; Score and Refine go through a `Judge`. Every
//! weight pair a thought proposes is scored by code as the fused action it would execute, which is
//! what KeepBest compares.

use std::sync::{Arc, LazyLock, Mutex};
use std::time::Duration;

use crowdsim::Vec2;
use serde_json::json;
use tokio::time::Instant;

use super::evidence::{self, ActionEvidence, Forecast, Horizon, PairEvidence};
use super::got::{
    self, GraphSpec, NodeId, NodeSpec, Operation, Operations, Thought, ThoughtOut, ThoughtText, ThoughtValue,
};
use super::{LfmError, LfmInput, LfmOutput};

pub const CHECKLIST_RL: NodeId = 0;
pub const CHECKLIST_LM: NodeId = 1;
pub const CHECKLIST_PAIR: NodeId = 2;
pub const SCORE_RL: NodeId = 3;
pub const SCORE_LM: NodeId = 4;
pub const AGGREGATE: NodeId = 5;
pub const REFINE: NodeId = 6;
pub const KEEP_BEST: NodeId = 7;

/// The graph above, built once (`paper_graph`).
static PAPER_GRAPH: LazyLock<GraphSpec> = LazyLock::new(paper_graph);

/// The graph above. Node ids are the constants of this module.
pub fn paper_graph() -> GraphSpec {
    let mut g = GraphSpec::new();
    let nodes = [
        (CHECKLIST_RL, "checklist_rl", Operation::Generate, 1, vec![]),
        (CHECKLIST_LM, "checklist_lm", Operation::Generate, 1, vec![]),
        (CHECKLIST_PAIR, "checklist_pair", Operation::Generate, 1, vec![]),
        (SCORE_RL, "score_rl", Operation::Score, 2, vec![CHECKLIST_RL, CHECKLIST_PAIR]),
        (SCORE_LM, "score_lm", Operation::Score, 2, vec![CHECKLIST_LM, CHECKLIST_PAIR]),
        (
            AGGREGATE,
            "aggregate",
            Operation::Aggregate,
            3,
            vec![SCORE_RL, SCORE_LM, CHECKLIST_RL, CHECKLIST_LM],
        ),
        (REFINE, "refine", Operation::Refine, 4, vec![AGGREGATE, CHECKLIST_PAIR]),
        // Refine first: on a tie the refined weights are kept.
        (KEEP_BEST, "keep_best", Operation::KeepBest, 4, vec![REFINE, AGGREGATE]),
    ];
    for (expected, name, op, layer, deps) in nodes {
        // A constant table: any mistake in it fails every test that runs the LFM, at once.
        let id =
            g.add(name, op, layer, &deps).unwrap_or_else(|e| panic!("the paper graph is malformed: {e}"));
        assert_eq!(id, expected, "node `{name}` must have the id of its constant");
    }
    g
}

/// Which of the two proposals a thought is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    Rl,
    Lm,
}

impl Action {
    pub fn label(self) -> &'static str {
        match self {
            Action::Rl => "a_RL",
            Action::Lm => "a_LM",
        }
    }

    pub fn description(self) -> &'static str {
        match self {
            Action::Rl => "a_RL (the learned policy's action)",
            Action::Lm => "a_LM (the language model's action)",
        }
    }
}

/// Everything the thoughts of one `weigh` call read, evidence precomputed.
#[derive(Debug)]
pub struct Scene {
    pub input: LfmInput,
    pub horizon: Horizon,
    pub rl: ActionEvidence,
    pub lm: ActionEvidence,
    pub pair: PairEvidence,
    /// When the whole graph must be done; LLM-backed thoughts pass it on to their calls.
    pub deadline: Instant,
    /// The crowd predicted once for every action the thoughts judge.
    forecast: Forecast,
    /// `action_score` of each fused action judged so far, by its velocity's bits: the thoughts
    /// judge some actions more than once (a_RL alone, a_LM alone, the weights Refine keeps).
    scored: Mutex<Vec<([u64; 2], f64)>>,
}

impl Scene {
    pub fn new(input: &LfmInput, horizon: Horizon, deadline: Instant) -> Result<Self, LfmError> {
        let now = input.history.last().ok_or(LfmError::NoObservation)?;
        let a_rl = finite(input.a_rl, "a_RL")?;
        let a_lm = finite(input.a_lm, "a_LM")?;
        let (g, recent) = (&input.guidance, input.recent_actions.as_slice());
        let forecast = Forecast::new(now, g, horizon);
        let (rl, lm) = (forecast.evaluate(a_rl, recent), forecast.evaluate(a_lm, recent));
        let pair = forecast.evaluate_pair(a_rl, a_lm, recent);
        // The three actions already judged, with the same memory the fused ones are.
        let scored = [(a_rl, &rl), (a_lm, &lm), ((a_rl + a_lm) * 0.5, &pair.blend)]
            .map(|(v, ev)| (bits(v), evidence::action_score(ev, g, horizon)));
        Ok(Self {
            rl,
            lm,
            pair,
            input: input.clone(),
            horizon,
            deadline,
            forecast,
            scored: Mutex::new(scored.to_vec()),
        })
    }

    pub fn evidence(&self, action: Action) -> &ActionEvidence {
        match action {
            Action::Rl => &self.rl,
            Action::Lm => &self.lm,
        }
    }

    pub fn score_of(&self, action: Action) -> f64 {
        evidence::action_score(self.evidence(action), &self.input.guidance, self.horizon)
    }

    /// The code's score of the action `weights` would execute.
    pub fn fused_score(&self, weights: [f64; 2]) -> f64 {
        let a = Vec2::new(self.input.a_rl[0], self.input.a_rl[1]) * weights[0]
            + Vec2::new(self.input.a_lm[0], self.input.a_lm[1]) * weights[1];
        let key = bits(a);
        let mut scored = self.scored.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(&(_, score)) = scored.iter().find(|(k, _)| *k == key) {
            return score;
        }
        let ev = self.forecast.evaluate(a, &self.input.recent_actions);
        let score = evidence::action_score(&ev, &self.input.guidance, self.horizon);
        scored.push((key, score));
        score
    }
}

/// A velocity's exact identity: two actions with the same bits have the same evidence.
fn bits(v: Vec2) -> [u64; 2] {
    [v.x.to_bits(), v.y.to_bits()]
}

fn finite(a: Vec2, name: &'static str) -> Result<Vec2, LfmError> {
    if a.x.is_finite() && a.y.is_finite() { Ok(a) } else { Err(LfmError::NonFiniteAction(name)) }
}

/// A Refine answer before the code scores it.
#[derive(Debug, Clone, PartialEq)]
pub struct Refined {
    /// Unnormalised weights, each finite and in [0, 1], not both zero.
    pub weights: [f64; 2],
    pub text: ThoughtText,
    pub prompt: Option<String>,
    pub raw_answer: Option<String>,
}

/// The backend-specific thoughts: Score (layer 2) and Refine (layer 4).
#[async_trait::async_trait]
pub trait Judge: Send + Sync + 'static {
    /// A score in [0, 1] for `action`, from its checklist thought and the pair's.
    async fn score(
        &self,
        scene: &Scene,
        action: Action,
        own: &Thought,
        pair: &Thought,
    ) -> Result<ThoughtOut, String>;

    /// Weights refined from the aggregate thought and the pair's checklist.
    async fn refine(&self, scene: &Scene, aggregate: &Thought, pair: &Thought) -> Result<Refined, String>;
}

struct LfmOperations<J> {
    scene: Arc<Scene>,
    judge: Arc<J>,
}

#[async_trait::async_trait]
impl<J: Judge> Operations for LfmOperations<J> {
    async fn run(&self, node: &NodeSpec, inputs: &[Arc<Thought>]) -> Result<ThoughtOut, String> {
        let s = &self.scene;
        match node.id {
            CHECKLIST_RL | CHECKLIST_LM => {
                let action = if node.id == CHECKLIST_RL { Action::Rl } else { Action::Lm };
                let ev = s.evidence(action);
                let scene = Arc::clone(s);
                Ok(ThoughtOut {
                    text: ThoughtText::on_read(move || {
                        let ev = scene.evidence(action);
                        evidence::checklist(action.label(), ev, &scene.input.guidance, scene.horizon)
                    }),
                    value: ThoughtValue::deferred(ev.clone()),
                    ..Default::default()
                })
            }
            CHECKLIST_PAIR => {
                let scene = Arc::clone(s);
                Ok(ThoughtOut {
                    text: ThoughtText::on_read(move || {
                        evidence::pair_checklist(&scene.pair, &scene.input.guidance, scene.horizon)
                    }),
                    value: ThoughtValue::deferred(s.pair.clone()),
                    ..Default::default()
                })
            }
            SCORE_RL | SCORE_LM => {
                let action = if node.id == SCORE_RL { Action::Rl } else { Action::Lm };
                let out = self.judge.score(s, action, &inputs[0], &inputs[1]).await?;
                match out.score {
                    Some(x) if x.is_finite() && (0.0..=1.0).contains(&x) => Ok(out),
                    other => Err(format!("score {other:?} is not in [0, 1]")),
                }
            }
            AGGREGATE => Ok(aggregate(s, &inputs[0], &inputs[1])),
            REFINE => {
                let refined = self.judge.refine(s, &inputs[0], &inputs[1]).await?;
                let w = normalise(refined.weights)?;
                let fused = s.fused_score(w);
                let why = refined.text;
                Ok(ThoughtOut {
                    text: ThoughtText::on_read(move || {
                        format!(
                            "{}\nrefined weights s1={:.3}, s2={:.3}; fused action scores {fused:.3}",
                            why.to_text(),
                            w[0],
                            w[1]
                        )
                    }),
                    score: Some(fused),
                    value: ThoughtValue::on_read(move || json!({"s1": w[0], "s2": w[1]})),
                    prompt: refined.prompt,
                    raw_answer: refined.raw_answer,
                })
            }
            other => Err(format!("no operation for node {other}")),
        }
    }
}

/// Layer 3: the two scores normalised into weights. Two zero scores give all weight to a_RL, the
/// paper's lower bound.
fn aggregate(s: &Scene, score_rl: &Thought, score_lm: &Thought) -> ThoughtOut {
    let (a, b) = (score_rl.score.unwrap_or(0.0), score_lm.score.unwrap_or(0.0));
    let w = if a + b > 1e-9 { [a / (a + b), b / (a + b)] } else { [1.0, 0.0] };
    let fused = s.fused_score(w);
    let (text_rl, text_lm) = (score_rl.text.clone(), score_lm.text.clone());
    ThoughtOut {
        text: ThoughtText::on_read(move || {
            let first = |t: &ThoughtText| t.to_text().lines().next().unwrap_or("").to_string();
            format!(
                "a_RL scored {a:.3} ({}); a_LM scored {b:.3} ({}).\nweights from the scores: s1={:.3}, s2={:.3}; the fused action scores {fused:.3}",
                first(&text_rl),
                first(&text_lm),
                w[0],
                w[1]
            )
        }),
        score: Some(fused),
        value: ThoughtValue::on_read(move || json!({"s1": w[0], "s2": w[1], "score_rl": a, "score_lm": b})),
        ..Default::default()
    }
}

/// Weights each in [0, 1], not both zero, scaled to sum to 1.
pub fn normalise(w: [f64; 2]) -> Result<[f64; 2], String> {
    if !w.iter().all(|x| x.is_finite() && (0.0..=1.0).contains(x)) {
        return Err(format!("weights {w:?} are not each in [0, 1]"));
    }
    let sum = w[0] + w[1];
    if sum <= 1e-9 {
        return Err("both weights are zero".into());
    }
    Ok([w[0] / sum, w[1] / sum])
}

/// Runs the paper's graph with `judge` and reads the weights off the KeepBest thought.
pub async fn run<J: Judge>(
    judge: Arc<J>,
    input: &LfmInput,
    horizon: Horizon,
    deadline: Duration,
    backend: &str,
) -> Result<LfmOutput, LfmError> {
    let scene = Arc::new(Scene::new(input, horizon, Instant::now() + deadline)?);
    let ops = Arc::new(LfmOperations { scene, judge });
    let trace = got::execute(&PAPER_GRAPH, ops, deadline, backend).await?;
    let v = trace.thoughts[KEEP_BEST].value.to_json();
    let w = match (v["s1"].as_f64(), v["s2"].as_f64()) {
        (Some(s1), Some(s2)) => normalise([s1, s2]).map_err(LfmError::NoWeights)?,
        _ => return Err(LfmError::NoWeights(v.to_string())),
    };
    Ok(LfmOutput { weights: w, graph: trace })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_paper_graph_has_its_constants_as_node_ids() {
        let g = paper_graph();
        let names: Vec<&str> = g.nodes().iter().map(|n| n.name).collect();
        assert_eq!(names[CHECKLIST_RL], "checklist_rl");
        assert_eq!(names[AGGREGATE], "aggregate");
        assert_eq!(names[KEEP_BEST], "keep_best");
        assert_eq!(names.len(), KEEP_BEST + 1);
    }
}
