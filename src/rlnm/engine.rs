//! The RLNM's inference thread: each loaded model is owned by its `onnx::ModelThread`, and requests
//! from every episode queue there; the thread takes whatever has arrived (up to `max_batch`) and runs
//! it as one batch, so decisions of episodes that tick together are micro-batched without waiting
//! for stragglers. One bad input does not fail its batch-mates: a batch that fails is retried one by
//! one. Dropping the last `RlnmEngine` ends the thread after its current batch.

use crowdsim::features::Features;

use super::RlnmError;
use super::model::{ModelInfo, PolicyOutput, RlnmModel};
use crate::onnx::{Batching, CallError, ModelThread, Serve};

impl Serve for RlnmModel {
    type Call = Features;
    type Answer = Result<PolicyOutput, RlnmError>;

    fn serve(&mut self, calls: Vec<Features>) -> Vec<Self::Answer> {
        let refs: Vec<&Features> = calls.iter().collect();
        match self.run(&refs) {
            Ok(outputs) => outputs.into_iter().map(Ok).collect(),
            // One bad input must not fail its batch-mates: retry each alone.
            Err(_) if calls.len() > 1 => {
                calls.iter().map(|f| self.run(&[f]).map(|mut o| o.remove(0))).collect()
            }
            Err(e) => vec![Err(e)],
        }
    }
}

/// A handle to a model's inference thread; cheap to clone, shared by every episode using it.
#[derive(Clone)]
pub struct RlnmEngine {
    thread: ModelThread<RlnmModel>,
    info: ModelInfo,
}

impl RlnmEngine {
    /// Takes ownership of a loaded model and starts its thread.
    pub fn start(model: RlnmModel, batching: Batching) -> Result<Self, RlnmError> {
        let info = model.info().clone();
        let thread = ModelThread::start("rlnm", &info.path, model, batching)
            .map_err(|e| RlnmError::Inference(format!("cannot start the inference thread: {e}")))?;
        Ok(Self { thread, info })
    }

    pub fn info(&self) -> &ModelInfo {
        &self.info
    }

    /// The policy's output for `features`, computed on the inference thread.
    pub async fn infer(&self, features: Features) -> Result<PolicyOutput, RlnmError> {
        match self.thread.call(features).await {
            Ok(answer) => answer,
            Err(CallError::Stopped) => Err(RlnmError::Closed),
            Err(e @ CallError::Panicked) => Err(RlnmError::Inference(e.to_string())),
        }
    }
}
