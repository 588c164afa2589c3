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
use crowdsim::{Guidance, Observation, Task};
use serde::Serialize;

use crate::control::{Decision, Method, Navigator};
use crate::fusion::safety::SafetyRule;
use crate::guidance::{Applied, GuidanceParser, ParseContext};
use crate::recording::EpisodeMemory;

pub mod memory;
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
    run_episode_observed(env, navigator, parser, None, &mut |_| {}).await
}

/// What the harness saw and did at one tick, for whoever watches a run (demonstrations,
/// recordings).
pub struct Tick<'a> {
    pub observation: &'a Observation,
    /// The method's guidance, under which it decided this step.
    pub guidance: &'a Guidance,
    /// What the method decided; its velocity is what the robot executes.
    pub decision: &'a Decision,
    /// How long the method took to decide.
    pub decided_in: Duration,
    /// The sentences read since the previous tick, in order, with what each did.
    pub heard: &'a [Heard],
}

/// A sentence the method read, and what reading it did.
pub struct Heard {
    pub text: String,
    pub applied: Applied,
}

/// The guidance a method starts an episode with, before anything is said: the task's defaults,
/// with the user the simulator names.
pub fn initial_guidance(env: &Env) -> Guidance {
    let mut guidance = Guidance::default_for(env.task());
    guidance.user_id = env.user_id();
    guidance
}

/// A sentence being read while the robot goes on (paced runs), and what reading it did.
type Reading<'p> = Pin<Box<dyn Future<Output = Heard> + Send + 'p>>;

/// `run_episode`, calling `on_tick` at every tick the robot executes (demonstrations, recordings).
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
    on_tick: &mut (dyn FnMut(&Tick<'_>) + Send),
) -> EpisodeMetrics {
    navigator.reset();
    let mut guidance = initial_guidance(env);
    let mut history: Vec<Guidance> = Vec::new();
    let mut queued: VecDeque<String> = VecDeque::new();
    let mut reading: Option<Reading<'_>> = None;
    let mut heard: Vec<Heard> = Vec::new();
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
                    history.push(std::mem::replace(&mut guidance, applied.next.clone()));
                }
                heard.push(Heard { text, applied });
            }
        } else if reading.is_none()
            && let Some(text) = queued.pop_front()
        {
            reading = Some(read_later(parser, text, &guidance, env, &history, &obs));
        }
        let deciding = Instant::now();
        let decision = navigator.decide(&obs, &guidance).await;
        let decided_in = deciding.elapsed();
        if decision.safety == SafetyRule::NonFinite {
            env.abort(format!("{} proposed a non-finite velocity", navigator.method()));
            break;
        }
        on_tick(&Tick {
            observation: &obs,
            guidance: &guidance,
            decision: &decision,
            decided_in,
            heard: &heard,
        });
        heard.clear();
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
                    done = r => {
                        reading = None;
                        if !done.applied.changed.is_empty() {
                            history.push(std::mem::replace(&mut guidance, done.applied.next.clone()));
                        }
                        heard.push(done);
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
        let applied = crate::guidance::apply_sentence(parser, &text, &guidance, ctx).await;
        Heard { text, applied }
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
    /// Whether to keep each episode's memory (`memory::Recorder`) for a recording.
    pub record: bool,
}

/// Runs `plan` with a fresh env per episode, calling `on_episode` after each (progress bars) and
/// `on_env` with each finished env (rendering) and, when the plan records, its memory.
pub async fn evaluate(
    plan: &EvalPlan<'_>,
    navigator: &mut dyn Navigator,
    parser: &dyn GuidanceParser,
    mut on_episode: impl FnMut(&EpisodeMetrics),
    mut on_env: impl FnMut(&Env, Option<EpisodeMemory>),
) -> Result<EvalReport, EnvError> {
    let started = Instant::now();
    let mut per_episode = Vec::with_capacity(plan.episodes);
    let mut steps = 0usize;
    for i in 0..plan.episodes {
        let mut env = Env::new(plan.scenario, plan.task, plan.seed + i as u64)?;
        let mut recorder = plan.record.then(|| memory::Recorder::new(&env, parser.name()));
        let m = run_episode_observed(&mut env, navigator, parser, plan.pace, &mut |tick| {
            if let Some(r) = recorder.as_mut() {
                r.tick(tick);
            }
        })
        .await;
        steps += m.steps;
        on_episode(&m);
        on_env(&env, recorder.map(|r| r.finish(&env, navigator.method())));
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
