//! Navigator: the per-episode pipeline that turns an observation and the current guidance into a
//! safe velocity. The server's episode actor and `salm eval` both drive one through this trait, so
//! what is measured is what is served. Baseline policies from `crowdsim::baselines` are wrapped by
//! `PolicyNavigator`; the SALM pipeline (RLNM || LNM -> LFM -> decoder) implements the same trait.

use crowdsim::{Guidance, Observation, Policy, Vec2, baselines};
use serde::Serialize;

use crate::fusion::safety::{self, SafetyRule};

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
#[derive(Debug, Clone)]
pub struct NavigatorConfig {
    /// Control period, seconds.
    pub time_step: f64,
}

impl Default for NavigatorConfig {
    fn default() -> Self {
        Self { time_step: 0.25 }
    }
}

#[derive(Debug, Clone, thiserror::Error)]
#[error("unknown method `{0}` (known: {known})", known = METHODS.join(", "))]
pub struct UnknownMethod(pub String);

/// Every method name `build` accepts.
pub const METHODS: &[&str] = baselines::NAMES;

/// The navigator for `method`.
pub fn build(method: &str, cfg: &NavigatorConfig) -> Result<Box<dyn Navigator>, UnknownMethod> {
    let policy =
        baselines::by_name(method, cfg.time_step).ok_or_else(|| UnknownMethod(method.to_string()))?;
    Ok(Box::new(PolicyNavigator { policy }))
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
