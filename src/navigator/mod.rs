//! Navigator: the per-episode pipeline that turns an observation and the current guidance into a
//! safe velocity. The server's episode actor and `salm eval` both drive one through this trait, so
//! what is measured is what is served. Baseline policies from `crowdsim::baselines` are wrapped by
//! `PolicyNavigator`; the language-backed methods (`sa-lnm`, and the fused SALM pipeline once the
//! RLNM is there) are `language::LanguageNavigator`.

pub mod language;

use std::sync::Arc;

use crowdsim::{Guidance, Observation, Policy, Vec2, baselines};
use serde::Serialize;

use crate::config::Mode;
use crate::fusion::safety::{self, SafetyRule};
use crate::llm::blocks::LanguageBlocks;
use crate::llm::config::LlmBackend;
use crate::llm::prompts::Prompts;
use crate::llm::record::NoopSink;
use crate::memory::demos::DemoBank;

/// Where the command came from, per block (absent when the block did not run).
#[derive(Debug, Clone, Default, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Sources {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rl: Option<[f64; 2]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lm: Option<[f64; 2]>,
    /// Fusion weights `(s1, s2)` applied to `(rl, lm)`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub weights: Option<[f64; 2]>,
    /// Age of the language result used, seconds.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lm_age_s: Option<f64>,
}

/// One tick's output. `velocity` has passed the safety filter.
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    pub velocity: Vec2,
    pub sources: Sources,
    pub safety: SafetyRule,
}

#[async_trait::async_trait]
pub trait Navigator: Send {
    /// The method name (`orca`, `salm`, ...).
    fn method(&self) -> &str;
    /// Forget per-episode state.
    fn reset(&mut self);
    async fn decide(&mut self, obs: &Observation, guidance: &Guidance) -> Decision;
}

/// Settings every navigator is built from.
#[derive(Clone)]
pub struct NavigatorConfig {
    /// Control period, seconds.
    pub time_step: f64,
    /// Realtime (never wait for the language blocks) or lockstep (wait every `lockstep_every` ticks).
    pub mode: Mode,
    /// Realtime: a language result's weight halves every this many seconds of observation time.
    pub lm_half_life_s: f64,
    pub lockstep_every: u32,
    /// The language blocks; `None` builds the offline ones.
    pub language: Option<LanguageBlocks>,
    /// Demonstrations for the first ticks' T_H (the memory mechanism); `None` or empty: own history only.
    pub demos: Option<Arc<DemoBank>>,
}

impl std::fmt::Debug for NavigatorConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NavigatorConfig")
            .field("time_step", &self.time_step)
            .field("mode", &self.mode)
            .field("lm_half_life_s", &self.lm_half_life_s)
            .field("lockstep_every", &self.lockstep_every)
            .field("language", &self.language.as_ref().map(|l| l.backend.name()).unwrap_or("offline"))
            .field("demos", &self.demos.as_ref().map_or(0, |d| d.len()))
            .finish()
    }
}

impl Default for NavigatorConfig {
    fn default() -> Self {
        Self {
            time_step: 0.25,
            mode: Mode::Realtime,
            lm_half_life_s: 1.0,
            lockstep_every: 1,
            language: None,
            demos: None,
        }
    }
}

#[derive(Debug, Clone, thiserror::Error)]
#[error("unknown method `{0}` (known: {known})", known = METHODS.join(", "))]
pub struct UnknownMethod(pub String);

/// Every method name `build` accepts.
pub const METHODS: &[&str] = &["linear", "orca", "social-force", "sa-lnm"];

/// The navigator for `method`.
pub fn build(method: &str, cfg: &NavigatorConfig) -> Result<Box<dyn Navigator>, UnknownMethod> {
    if let Some(policy) = baselines::by_name(method, cfg.time_step) {
        return Ok(Box::new(PolicyNavigator { policy }));
    }
    match method {
        "sa-lnm" => {
            // Offline blocks need no configuration, so building them cannot fail.
            let blocks = match &cfg.language {
                Some(b) => b.clone(),
                None => LanguageBlocks::new(
                    &LlmBackend::Offline,
                    Arc::new(Prompts::embedded()),
                    Arc::new(NoopSink),
                )
                .map_err(|e| UnknownMethod(format!("{method}: {e}")))?,
            };
            Ok(Box::new(language::LanguageNavigator::new(
                method,
                language::Fusion::LnmOnly,
                None,
                blocks.lnm,
                blocks.lfm,
                blocks.prompts,
                cfg.clone(),
            )))
        }
        _ => Err(UnknownMethod(method.to_string())),
    }
}

/// A synchronous `crowdsim::Policy` behind the navigator interface, with the safety filter applied.
pub struct PolicyNavigator {
    policy: Box<dyn Policy>,
}

impl PolicyNavigator {
    pub fn new(policy: Box<dyn Policy>) -> Self {
        Self { policy }
    }
}

#[async_trait::async_trait]
impl Navigator for PolicyNavigator {
    fn method(&self) -> &str {
        self.policy.name()
    }

    fn reset(&mut self) {
        self.policy.reset();
    }

    async fn decide(&mut self, obs: &Observation, guidance: &Guidance) -> Decision {
        let proposal = self.policy.act(obs, guidance);
        let (velocity, safety) = safety::limit(proposal, guidance);
        Decision { velocity, sources: Sources::default(), safety }
    }
}
