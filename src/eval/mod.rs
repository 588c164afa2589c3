//! The evaluation harness: runs a navigator on the crowd simulator episode by episode and scores it
//! with `crowdsim::metrics`. The method sees only what a deployed robot would: observations and the
//! user's sentences, which its own guidance parser turns into guidance; the env judges against the
//! ground truth. The server's episode actor drives navigators the same way, so what is measured
//! here is what is served.

use std::collections::VecDeque;
use std::pin::Pin;
use std::time::{Duration, Instant};

use crowdsim::env::{Env, EnvError};
use crowdsim::metrics::{self, Aggregate, EpisodeMetrics};
use crowdsim::scenario::Scenario;
use crowdsim::{Guidance, Observation, Task, Vec2};
use serde::Serialize;

use crate::control::{Method, Navigator};
use crate::fusion::safety::SafetyRule;
use crate::guidance::{Applied, GuidanceParser, ParseContext};

pub mod table;

/// A run's report, as `salm eval --json` writes it.
#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    pub method: Method,
    /// The scenario's name (its `name`, or its file name).
    pub scenario: String,
    pub task: Task,
    pub episodes: usize,
    pub seed: u64,
    pub parser: String,
    #[serde(flatten)]
    pub aggregate: Aggregate,
    /// Simulator steps per wall-clock second over the whole run (timing; varies run to run).
    pub steps_per_s: f64,
    /// Wall-clock seconds for the whole run (timing).
    pub wall_s: f64,
    /// Whether every step took one control tick of wall-clock time (`EvalPlan::pace`).
    pub paced: bool,
    /// The language model's calls per role (empty offline), filled in by the caller that owns the
    /// calls' sink.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub llm_calls: Vec<crate::llm::record::RoleSummary>,
    pub per_episode: Vec<EpisodeMetrics>,
}

/// One episode: the method parses each utterance as it arrives and drives the robot until the env
/// says the episode is over.
pub async fn run_episode(
    env: &mut Env,
    navigator: &mut dyn Navigator,
    parser: &dyn GuidanceParser,
) -> EpisodeMetrics {
    run_episode_observed(env, navigator, parser, None, &mut |_, _, _| {}).await
}

/// A sentence being read while the robot goes on (paced runs).
type Reading<'p> = Pin<Box<dyn Future<Output = Applied> + Send + 'p>>;

/// `run_episode`, calling `on_step(observation, the method's guidance, executed velocity)` at every
/// tick (demonstration recording).
///
/// `pace`: `None` steps as fast as the method answers, each sentence read before the next step.
/// `Some(tick)` runs the way a robot meets the server: every step takes `tick` of wall-clock time
/// (the method's own time included), a sentence is read while the robot goes on under the guidance
/// in force, and its result applies from the first step after it arrives; sentences are read one
/// at a time, in order. With a realtime navigator, language results likewise apply when they come.
pub async fn run_episode_observed(
    env: &mut Env,
    navigator: &mut dyn Navigator,
    parser: &dyn GuidanceParser,
    pace: Option<Duration>,
    on_step: &mut (dyn FnMut(&Observation, &Guidance, Vec2) + Send),
) -> EpisodeMetrics {
    navigator.reset();
    let mut guidance = Guidance::default_for(env.task());
    guidance.user_id = env.user_id();
    let mut history: Vec<Guidance> = Vec::new();
    let mut queued: VecDeque<String> = VecDeque::new();
    let mut reading: Option<Reading<'_>> = None;
    loop {
        let tick_started = tokio::time::Instant::now();
        let obs = env.observation();
        queued.extend(env.take_utterances().into_iter().map(|u| u.text));
        if pace.is_none() {
            for text in queued.drain(..) {
                let ctx =
                    ParseContext { landmarks: env.landmarks(), history: &history, observation: Some(&obs) };
                // Exactly as in the service: a failure leaves the guidance as it was.
                let applied = crate::guidance::apply_sentence(parser, &text, &guidance, ctx).await;
                if !applied.changed.is_empty() {
                    history.push(std::mem::replace(&mut guidance, applied.next));
                }
            }
        } else if reading.is_none()
            && let Some(text) = queued.pop_front()
        {
            reading = Some(read_later(parser, text, &guidance, env, &history, &obs));
        }
        let decision = navigator.decide(&obs, &guidance).await;
        if decision.safety == SafetyRule::NonFinite {
            env.abort(format!("{} proposed a non-finite velocity", navigator.method()));
            break;
        }
        on_step(&obs, &guidance, decision.velocity);
        // A unicycle's navigator says the twist its base drives; a holonomic robot moves at the
        // velocity.
        let stepped = match decision.twist {
            Some(twist) => env.drive(twist),
            None => env.step(decision.velocity),
        };
        if stepped.done.is_some() {
            break;
        }
        if let Some(tick) = pace {
            let next_tick = tick_started + tick;
            // The sentence in reading makes progress while the robot waits for its next tick.
            while let Some(r) = reading.as_mut() {
                tokio::select! {
                    applied = r => {
                        reading = None;
                        if !applied.changed.is_empty() {
                            history.push(std::mem::replace(&mut guidance, applied.next));
                        }
                    }
                    _ = tokio::time::sleep_until(next_tick) => break,
                }
            }
            tokio::time::sleep_until(next_tick).await;
        }
    }
    env.metrics()
}

/// A sentence read against a copy of what the parser may see, so the env can step meanwhile.
fn read_later<'p>(
    parser: &'p dyn GuidanceParser,
    text: String,
    guidance: &Guidance,
    env: &Env,
    history: &[Guidance],
    obs: &Observation,
) -> Reading<'p> {
    let (guidance, landmarks, history, obs) =
        (guidance.clone(), env.landmarks().clone(), history.to_vec(), obs.clone());
    Box::pin(async move {
        let ctx = ParseContext { landmarks: &landmarks, history: &history, observation: Some(&obs) };
        crate::guidance::apply_sentence(parser, &text, &guidance, ctx).await
    })
}

/// Everything a run needs.
pub struct EvalPlan<'a> {
    pub scenario: &'a Scenario,
    pub task: Task,
    pub episodes: usize,
    /// Episode `i` uses seed `seed + i`.
    pub seed: u64,
    /// Wall-clock time per step (`run_episode_observed`); `None`: as fast as the method answers.
    pub pace: Option<Duration>,
}

/// Runs `plan` with a fresh env per episode, calling `on_episode` after each (progress bars) and
/// `on_env` with each finished env (rendering).
pub async fn evaluate(
    plan: &EvalPlan<'_>,
    navigator: &mut dyn Navigator,
    parser: &dyn GuidanceParser,
    mut on_episode: impl FnMut(&EpisodeMetrics),
    mut on_env: impl FnMut(&Env),
) -> Result<EvalReport, EnvError> {
    let started = Instant::now();
    let mut per_episode = Vec::with_capacity(plan.episodes);
    let mut steps = 0usize;
    for i in 0..plan.episodes {
        let mut env = Env::new(plan.scenario, plan.task, plan.seed + i as u64)?;
        let m = run_episode_observed(&mut env, navigator, parser, plan.pace, &mut |_, _, _| {}).await;
        steps += m.steps;
        on_episode(&m);
        on_env(&env);
        per_episode.push(m);
    }
    let wall_s = started.elapsed().as_secs_f64();
    Ok(EvalReport {
        method: navigator.method(),
        scenario: plan.scenario.name.clone().unwrap_or_else(|| "unnamed".into()),
        task: plan.task,
        episodes: plan.episodes,
        seed: plan.seed,
        parser: parser.name().to_string(),
        aggregate: metrics::aggregate(&per_episode),
        steps_per_s: if wall_s > 0.0 { steps as f64 / wall_s } else { 0.0 },
        wall_s,
        paced: plan.pace.is_some(),
        llm_calls: Vec::new(),
        per_episode,
    })
}
