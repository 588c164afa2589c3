//! Navigators that use the language blocks: `sa-lnm` (the LNM alone) and the fused pipeline
//! (`salm`: RLNM || LNM -> LFM -> decoder; `sa-lfm`: fixed 0.5/0.5 weights), which takes its a_RL
//! from any `RlSource`.
//!
//! Two modes (`control::Mode`). Lockstep: every k-th tick waits for the LNM (run concurrently
//! with the RL source) and then the LFM. Realtime: a language cycle runs in a background task, at most
//! one in flight; each tick uses the latest finished result while it is fresh, its weight halving
//! every `lm_half_life_s` of observation time, and never waits. A guidance change cancels a cycle
//! begun under the old guidance. Every proposal ends in `fusion::safety::filter`.

use std::collections::VecDeque;
use std::sync::Arc;

use crowdsim::{Guidance, Observation, Policy, Vec2};
use tokio::task::JoinHandle;

use super::{LanguageBlocks, NavigatorConfig};
use crate::control::{Decision, Method, Mode, Navigator, NavigatorTrace, Sources, wire};
use crate::fusion::{decoder, safety};
use crate::lfm::{Lfm, LfmInput};
use crate::llm::prompts::Prompts;
use crate::lnm::{self, Lnm, LnmInput};
use crate::memory::demos::Situation;
use crate::metric_names;
use crate::rlnm::RlnmPolicy;
use crate::s2t::S2tConfig;

/// Observations kept for the prompts (S2T uses the last few).
const HISTORY: usize = 8;
/// Executed actions kept as a_M for the LFM and T_H.
const RECENT_ACTIONS: usize = 5;
/// Demonstrations shown in T_H while the episode's own history is short.
const DEMONSTRATIONS_SHOWN: usize = 3;
/// T_H when no executed action is listed (`S2tConfig::actions_shown` 0): where the last one is.
const LAST_ACTION_IS_THE_VELOCITY: &str = "the last executed action is the robot's velocity v in the state";
/// `sa-lnm` drives on an a_LM at most this many half-lives old, then stops until a newer one arrives.
const LNM_ONLY_MAX_HALF_LIVES: f64 = 2.0;

/// How the language result is combined with a_RL.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fusion {
    /// `sa-lnm`: a_LM alone.
    LnmOnly,
    /// `sa-lfm`: fixed (0.5, 0.5).
    Fixed,
    /// `salm`: the LFM's weights.
    Lfm,
}

/// A source of a_RL: the RLNM (its inference runs on the engine's thread, so awaiting it never
/// blocks the runtime), or any `crowdsim::Policy`. `None`: no proposal this tick.
#[async_trait::async_trait]
pub trait RlSource: Send {
    fn reset(&mut self);
    async fn propose(&mut self, obs: &Observation, guidance: &Guidance) -> Option<Vec2>;
}

#[async_trait::async_trait]
impl RlSource for Box<dyn Policy> {
    fn reset(&mut self) {
        Policy::reset(self.as_mut());
    }
    async fn propose(&mut self, obs: &Observation, guidance: &Guidance) -> Option<Vec2> {
        let v = self.act(obs, guidance);
        crowdsim::geometry::is_finite(v).then_some(v)
    }
}

#[async_trait::async_trait]
impl RlSource for RlnmPolicy {
    fn reset(&mut self) {
        RlnmPolicy::reset(self);
    }
    async fn propose(&mut self, obs: &Observation, guidance: &Guidance) -> Option<Vec2> {
        RlnmPolicy::propose(self, obs, guidance)
            .await
            .map_err(|e| tracing::warn!(error = %e, "RLNM gave no action this tick"))
            .ok()
    }
}

struct CycleResult {
    a_lm: Vec2,
    weights: [f64; 2],
    obs_t: f64,
    trace: NavigatorTrace,
}

struct Cycle {
    handle: JoinHandle<(Option<Vec2>, Option<CycleResult>)>,
    guidance_version: u32,
}

struct Blocks {
    lnm: Arc<dyn Lnm>,
    lfm: Arc<dyn Lfm>,
    prompts: Arc<Prompts>,
    s2t: S2tConfig,
}

impl Blocks {
    /// Whether a block of the cycle reads the LNM's prompt: the LNM itself, or the LFM (T_HRI).
    fn reads_prompt(&self, fusion: Fusion) -> bool {
        self.lnm.reads_prompt() || (fusion == Fusion::Lfm && self.lfm.reads_lnm_prompt())
    }
}

pub struct LanguageNavigator {
    method: Method,
    fusion: Fusion,
    rl: Option<Box<dyn RlSource>>,
    blocks: Arc<Blocks>,
    cfg: NavigatorConfig,
    history: VecDeque<Observation>,
    recent_actions: VecDeque<Vec2>,
    latest: Option<CycleResult>,
    latest_version: u32,
    in_flight: Option<Cycle>,
    ticks: u64,
}

impl LanguageNavigator {
    pub fn new(
        method: Method,
        fusion: Fusion,
        rl: Option<Box<dyn RlSource>>,
        blocks: LanguageBlocks,
        cfg: NavigatorConfig,
    ) -> Self {
        let LanguageBlocks { lnm, lfm, prompts, s2t, .. } = blocks;
        Self {
            method,
            fusion,
            rl,
            blocks: Arc::new(Blocks { lnm, lfm, prompts, s2t }),
            cfg,
            history: VecDeque::with_capacity(HISTORY),
            recent_actions: VecDeque::with_capacity(RECENT_ACTIONS),
            latest: None,
            latest_version: 0,
            in_flight: None,
            ticks: 0,
        }
    }

    /// T_H, the memory mechanism: for the first ticks, the demonstrations nearest the current
    /// situation; then the episode's own executed actions, oldest first, which replace them.
    fn memory_text(&self, obs: &Observation, guidance: &Guidance) -> String {
        let mut lines = Vec::new();
        if self.recent_actions.len() < RECENT_ACTIONS
            && let Some(bank) = &self.cfg.demos
        {
            let situation = Situation::of(obs, guidance);
            lines.extend(bank.nearest(&situation, DEMONSTRATIONS_SHOWN).into_iter().map(|d| d.text()));
        }
        if self.recent_actions.is_empty() {
            return lines.join("\n");
        }
        if self.blocks.s2t.actions_shown == 0 {
            // The same words every tick, so they stay in a caching server's prefix.
            lines.push(LAST_ACTION_IS_THE_VELOCITY.to_string());
            return lines.join("\n");
        }
        let skip = self.recent_actions.len().saturating_sub(self.blocks.s2t.actions_shown);
        let decimals = self.blocks.s2t.decimals;
        let actions: Vec<String> = self
            .recent_actions
            .iter()
            .skip(skip)
            .map(|a| format!("({:.*}, {:.*})", decimals, a.x, decimals, a.y))
            .collect();
        lines.push(format!(
            "executed in the last {} ticks, oldest first: {}",
            actions.len(),
            actions.join(" ")
        ));
        lines.join("\n")
    }

    fn cycle_inputs(&self, obs: &Observation, guidance: &Guidance) -> (LnmInput, Vec<Vec2>) {
        // Blocks that read no prompt (the offline ones) read the last two observations at most.
        let prompted = self.blocks.reads_prompt(self.fusion);
        let skip = if prompted { 0 } else { self.history.len().saturating_sub(2) };
        let input = LnmInput {
            history: self.history.iter().skip(skip).cloned().collect(),
            guidance: guidance.clone(),
            memory: if prompted { self.memory_text(obs, guidance) } else { String::new() },
            additional: String::new(),
        };
        (input, self.recent_actions.iter().copied().collect())
    }

    fn clear_language(&mut self) {
        if let Some(c) = self.in_flight.take() {
            c.handle.abort();
        }
        self.latest = None;
    }
}

/// T_HRI as the LFM is shown it: rendered for an LFM that reads it, empty for one that does not
/// (the offline LFM). Nothing is lost by not rendering it: the templates are checked when they are
/// loaded (`Prompts::load`), so rendering fails only for an input with no observation, and the
/// cycle has returned before this for one.
fn lfm_prompt(blocks: &Blocks, input: &LnmInput) -> Result<String, lnm::LnmError> {
    if blocks.lfm.reads_lnm_prompt() {
        lnm::hri_prompt(&blocks.prompts, input, &blocks.s2t)
    } else {
        Ok(String::new())
    }
}

/// One language cycle: the LNM concurrently with `a_rl` (the RLNM's inference for this tick), then
/// (for `salm`) the LFM on the pair. Returns a_RL and the cycle's result. A failure falls back (LNM
/// failure: no result, RLNM only; LFM failure: RLNM-only weights for this cycle).
async fn run_cycle(
    blocks: Arc<Blocks>,
    fusion: Fusion,
    input: LnmInput,
    recent: Vec<Vec2>,
    a_rl: impl std::future::Future<Output = Option<Vec2>>,
) -> (Option<Vec2>, Option<CycleResult>) {
    let (a_rl, lm) = tokio::join!(a_rl, blocks.lnm.act(&input));
    let Some(obs_t) = input.history.last().map(|o| o.t) else { return (a_rl, None) };
    let lm = match lm {
        Ok(out) => out,
        Err(e) => {
            metrics::counter!(metric_names::LLM_FALLBACKS, "role" => "lnm", "kind" => e.kind()).increment(1);
            return (a_rl, None);
        }
    };
    let (weights, graph) = match fusion {
        Fusion::LnmOnly => ([0.0, 1.0], None),
        Fusion::Fixed => ([0.5, 0.5], None),
        Fusion::Lfm => match lfm_prompt(&blocks, &input) {
            // The LFM judges the LNM's prompt; without it there is nothing to judge, so this cycle
            // falls back like a failed LFM.
            Err(e) => {
                tracing::warn!(error = %e, "the LNM's prompt cannot be rendered for the LFM; RLNM only this cycle");
                metrics::counter!(metric_names::LLM_FALLBACKS, "role" => "lfm", "kind" => "prompt")
                    .increment(1);
                ([1.0, 0.0], None)
            }
            Ok(prompt) => {
                let lfm_input = LfmInput {
                    history: input.history.clone(),
                    guidance: input.guidance.clone(),
                    a_rl: a_rl.unwrap_or_else(Vec2::zeros),
                    a_lm: lm.velocity,
                    recent_actions: recent,
                    lnm_prompt: prompt,
                };
                match blocks.lfm.weigh(&lfm_input).await {
                    Ok(out) => (out.weights, Some(out.graph)),
                    Err(e) => {
                        metrics::counter!(metric_names::LLM_FALLBACKS, "role" => "lfm", "kind" => e.kind())
                            .increment(1);
                        ([1.0, 0.0], e.graph().cloned())
                    }
                }
            }
        },
    };
    let trace = NavigatorTrace { t: obs_t, lnm: Some(lm.trace), lfm: graph, weights };
    (a_rl, Some(CycleResult { a_lm: lm.velocity, weights, obs_t, trace }))
}

#[async_trait::async_trait]
impl Navigator for LanguageNavigator {
    fn method(&self) -> Method {
        self.method
    }

    fn reset(&mut self) {
        self.clear_language();
        self.history.clear();
        self.recent_actions.clear();
        self.ticks = 0;
        if let Some(rl) = self.rl.as_mut() {
            rl.reset();
        }
    }

    fn trace(&self) -> Option<NavigatorTrace> {
        self.latest.as_ref().map(|r| r.trace.clone())
    }

    async fn decide(&mut self, obs: &Observation, guidance: &Guidance) -> Decision {
        if self.history.len() == HISTORY {
            self.history.pop_front();
        }
        self.history.push_back(obs.clone());
        if guidance.version != self.latest_version {
            self.clear_language();
            self.latest_version = guidance.version;
        }
        let lockstep_tick = self.cfg.mode == Mode::Lockstep
            && self.ticks.is_multiple_of(u64::from(self.cfg.lockstep_every.max(1)));
        self.ticks += 1;
        let a_rl = if lockstep_tick {
            // The RLNM and the LNM run at the same time; the LFM then weighs both.
            let (input, recent) = self.cycle_inputs(obs, guidance);
            let rl = self.rl.as_mut();
            let rl_now = async move {
                match rl {
                    Some(rl) => rl.propose(obs, guidance).await,
                    None => None,
                }
            };
            let (a_rl, result) = run_cycle(self.blocks.clone(), self.fusion, input, recent, rl_now).await;
            self.latest = result;
            a_rl
        } else {
            let a_rl = match self.rl.as_mut() {
                Some(rl) => rl.propose(obs, guidance).await,
                None => None,
            };
            if let Some(cycle) = self.in_flight.take_if(|c| c.handle.is_finished())
                && let Ok((_, Some(result))) = cycle.handle.await
                && cycle.guidance_version == guidance.version
            {
                self.latest = Some(result);
            }
            if self.cfg.mode == Mode::Realtime && self.in_flight.is_none() {
                let (input, recent) = self.cycle_inputs(obs, guidance);
                let cycle =
                    run_cycle(self.blocks.clone(), self.fusion, input, recent, std::future::ready(a_rl));
                self.in_flight =
                    Some(Cycle { handle: tokio::spawn(cycle), guidance_version: guidance.version });
            }
            a_rl
        };

        let half_life = self.cfg.lm_half_life_s;
        let (proposal, sources) = match (&self.latest, a_rl) {
            (Some(r), rl) => {
                let age = (obs.t - r.obs_t).max(0.0);
                let a_lm = r.a_lm;
                let (proposal, weights) = match rl {
                    Some(a_rl) => {
                        let w = decoder::aged(r.weights, age, half_life);
                        (decoder::fuse(a_rl, a_lm, w), Some(w))
                    }
                    None if age <= LNM_ONLY_MAX_HALF_LIVES * half_life || lockstep_tick => (a_lm, None),
                    None => (Vec2::zeros(), None),
                };
                let sources =
                    Sources { rl: rl.map(wire), lm: Some(wire(r.a_lm)), weights, lm_age_s: Some(age) };
                (proposal, sources)
            }
            (None, Some(a_rl)) => {
                (a_rl, Sources { rl: Some(wire(a_rl)), weights: Some([1.0, 0.0]), ..Default::default() })
            }
            // The LNM alone with no answer yet: stand still rather than guess.
            (None, None) => (Vec2::zeros(), Sources::default()),
        };
        let mut alternatives = Vec::with_capacity(2);
        alternatives.extend(a_rl);
        if let Some(r) = &self.latest {
            alternatives.push(r.a_lm);
        }
        let current = Vec2::new(obs.robot.vx, obs.robot.vy);
        let proposal = decoder::limit_acceleration(proposal, current, self.cfg.max_accel, self.cfg.time_step);
        let (velocity, safety) = safety::filter(proposal, &alternatives, obs, guidance, self.cfg.time_step);
        if self.recent_actions.len() == RECENT_ACTIONS {
            self.recent_actions.pop_front();
        }
        self.recent_actions.push_back(velocity);
        Decision { velocity, sources, safety, twist: None }
    }
}

impl Drop for LanguageNavigator {
    fn drop(&mut self) {
        if let Some(c) = self.in_flight.take() {
            c.handle.abort();
        }
    }
}
