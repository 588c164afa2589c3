//! One episode's RLNM: the feature history it pushes every observation into, the encoding under the
//! model's conditioning (the NaviSTAR model sees fixed defaults), the call to the shared engine, and
//! the decoding of the action into a world velocity: the a_RL source of the fused pipeline, and
//! behind `navigator::RlnmNavigator` the `sa-rlnm` and `navistar` methods.

use crowdsim::features::{Conditioning, FeatureConfig, FeatureHistory};
use crowdsim::{Guidance, Observation, Vec2};

use super::{RlnmEngine, RlnmError};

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

    /// Forget the feature history (a new episode).
    pub fn reset(&mut self) {
        self.history.clear();
    }

    pub fn name(&self) -> &str {
        &self.name
    }
}
