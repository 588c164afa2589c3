//! One episode's RLNM: the feature history it pushes every observation into, the encoding under the
//! model's conditioning (the NaviSTAR model sees fixed defaults), the call to the shared engine, and
//! the decoding of the action into a world velocity. `RlnmNavigator` serves the `sa-rlnm` and
//! `navistar` methods; `RlnmPolicy` is also a `crowdsim::Policy`, the a_RL source of the fused
//! pipeline.

use crowdsim::features::{Conditioning, FeatureConfig, FeatureHistory};
use crowdsim::{Guidance, Observation, Policy, Vec2};

use super::{RlnmEngine, RlnmError};
use crate::navigator::{Decision, Navigator};

pub struct RlnmPolicy {
    name: String,
    engine: RlnmEngine,
    history: FeatureHistory,
}

impl RlnmPolicy {
    /// `v_pref` is the robot's preferred speed (m/s), which observations do not carry.
    pub fn new(name: &str, engine: RlnmEngine, v_pref: f64) -> Self {
        let conditioning =
            if engine.info().guidance_conditioned { Conditioning::Guided } else { Conditioning::Fixed };
        let history = FeatureHistory::new(FeatureConfig { v_pref, conditioning });
        Self { name: name.to_string(), engine, history }
    }

    fn encode(
        &mut self,
        obs: &Observation,
        guidance: &Guidance,
    ) -> Result<crowdsim::features::Features, RlnmError> {
        self.history.push(obs)?;
        Ok(self.history.encode(guidance)?)
    }

    /// a_RL for this tick (world frame, m/s; within the speed limit the features were built under).
    pub async fn propose(&mut self, obs: &Observation, guidance: &Guidance) -> Result<Vec2, RlnmError> {
        let features = self.encode(obs, guidance)?;
        let frame = features.frame;
        let out = self.engine.infer(features).await?;
        Ok(frame.decode(out.action)?)
    }

    /// The same, blocking the calling thread for the inference.
    pub fn propose_blocking(&mut self, obs: &Observation, guidance: &Guidance) -> Result<Vec2, RlnmError> {
        let features = self.encode(obs, guidance)?;
        let frame = features.frame;
        let out = self.engine.infer_blocking(features)?;
        Ok(frame.decode(out.action)?)
    }
}

impl Policy for RlnmPolicy {
    fn name(&self) -> &str {
        &self.name
    }

    fn reset(&mut self) {
        self.history.clear();
    }

    /// Non-finite on failure, as the `Policy` contract allows: the caller's safety filter turns it
    /// into a stop.
    fn act(&mut self, obs: &Observation, guidance: &Guidance) -> Vec2 {
        self.propose_blocking(obs, guidance).unwrap_or_else(|e| {
            tracing::warn!(method = %self.name, error = %e, "RLNM gave no action");
            Vec2::new(f64::NAN, f64::NAN)
        })
    }
}

/// RLNM alone behind the navigator interface (`sa-rlnm`, `navistar`), speed-limited like every
/// single-policy method.
pub struct RlnmNavigator {
    policy: RlnmPolicy,
}

impl RlnmNavigator {
    pub fn new(policy: RlnmPolicy) -> Self {
        Self { policy }
    }
}

#[async_trait::async_trait]
impl Navigator for RlnmNavigator {
    fn method(&self) -> &str {
        &self.policy.name
    }

    fn reset(&mut self) {
        self.policy.reset();
    }

    async fn decide(&mut self, obs: &Observation, guidance: &Guidance) -> Decision {
        let proposal = match self.policy.propose(obs, guidance).await {
            Ok(v) => Some(v),
            Err(e) => {
                tracing::warn!(method = %self.policy.name, error = %e, "RLNM gave no action; stopping");
                None
            }
        };
        crate::navigator::single_proposal(proposal, guidance)
    }
}
