//! One RLNM ONNX model in ONNX Runtime: opened by `onnx::open`, its metadata checked against the
//! compiled feature layout, and a batch run. Synchronous on purpose: `engine.rs` hands a `RlnmModel`
//! to its own `onnx::ModelThread`; the benchmark and the parity test call it directly.

use std::path::{Path, PathBuf};

use crowdsim::features::{self, ACTION_DIM, F_G, F_H, F_R, FEATURE_SPEC, Features, H, N_MAX};
use ort::session::Session;
use ort::value::Tensor;

use super::RlnmError;
use crate::onnx::{Metadata, OpenError, Opened};

/// The input and output names `training/export.py` writes.
pub const INPUTS: [&str; 4] = ["human", "mask", "robot", "guidance"];
pub const OUTPUTS: [&str; 2] = ["action", "value"];

/// What a model file says about itself (its `metadata_props`).
#[derive(Debug, Clone, PartialEq)]
pub struct ModelInfo {
    pub path: PathBuf,
    pub feature_spec: String,
    /// False for the NaviSTAR variant, trained on fixed default guidance.
    pub guidance_conditioned: bool,
    pub training_commit: Option<String>,
    /// The training configuration, JSON as written by the trainer.
    pub config: Option<String>,
}

/// The policy's answer for one input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolicyOutput {
    /// Action in the target frame, `[-1, 1]` per component (decode with the input's `TargetFrame`).
    pub action: [f32; ACTION_DIM],
    pub value: f32,
}

pub struct RlnmModel {
    session: Session,
    info: ModelInfo,
    // Reused per call so a decision allocates only its output.
    human: Vec<f32>,
    mask: Vec<f32>,
    robot: Vec<f32>,
    guidance: Vec<f32>,
}

fn model_error(path: &Path, reason: impl std::fmt::Display) -> RlnmError {
    RlnmError::Model { path: path.to_path_buf(), reason: reason.to_string() }
}

impl OpenError for RlnmError {
    fn missing(path: &Path) -> Self {
        RlnmError::MissingModel { path: path.to_path_buf() }
    }

    fn unusable(path: &Path, reason: String) -> Self {
        model_error(path, reason)
    }
}

impl RlnmModel {
    /// Loads ONNX Runtime from `library` (first call in the process) and the model at `path`, and
    /// checks the model against the compiled feature layout.
    pub fn load(path: &Path, library: &Path, threads: usize) -> Result<Self, RlnmError> {
        let Opened { session, metadata } = crate::onnx::open::<RlnmError>(path, library, threads)?;
        let info = check_metadata(path, &metadata)?;
        for name in INPUTS {
            if !session.inputs().iter().any(|i| i.name() == name) {
                return Err(model_error(path, format!("the graph has no input `{name}`")));
            }
        }
        for name in OUTPUTS {
            if !session.outputs().iter().any(|o| o.name() == name) {
                return Err(model_error(path, format!("the graph has no output `{name}`")));
            }
        }
        Ok(Self {
            session,
            info,
            human: Vec::new(),
            mask: Vec::new(),
            robot: Vec::new(),
            guidance: Vec::new(),
        })
    }

    pub fn info(&self) -> &ModelInfo {
        &self.info
    }

    /// Runs one batch. Every input must be finite (a non-finite one is refused before the model).
    pub fn run(&mut self, batch: &[&Features]) -> Result<Vec<PolicyOutput>, RlnmError> {
        if batch.is_empty() {
            return Ok(Vec::new());
        }
        let b = batch.len();
        self.human.clear();
        self.mask.clear();
        self.robot.clear();
        self.guidance.clear();
        for f in batch {
            check_input(f)?;
            self.human.extend_from_slice(&f.human);
            self.mask.extend_from_slice(&f.mask);
            self.robot.extend_from_slice(&f.robot);
            self.guidance.extend_from_slice(&f.guidance);
        }
        let inference = |e: ort::Error| RlnmError::Inference(e.to_string());
        let human = Tensor::from_array(([b, H, N_MAX, F_H], self.human.clone())).map_err(inference)?;
        let mask = Tensor::from_array(([b, H, N_MAX], self.mask.clone())).map_err(inference)?;
        let robot = Tensor::from_array(([b, F_R], self.robot.clone())).map_err(inference)?;
        let guidance = Tensor::from_array(([b, F_G], self.guidance.clone())).map_err(inference)?;
        let outputs = self
            .session
            .run(ort::inputs!["human" => human, "mask" => mask, "robot" => robot, "guidance" => guidance])
            .map_err(inference)?;
        let (_, action) = outputs["action"].try_extract_tensor::<f32>().map_err(inference)?;
        let (_, value) = outputs["value"].try_extract_tensor::<f32>().map_err(inference)?;
        if action.len() != b * ACTION_DIM || value.len() != b {
            return Err(RlnmError::Inference(format!(
                "the model returned {} action and {} value numbers for a batch of {b}",
                action.len(),
                value.len()
            )));
        }
        if !action.iter().chain(value).all(|v| v.is_finite()) {
            return Err(RlnmError::Inference("the model returned a non-finite output".into()));
        }
        Ok((0..b)
            .map(|i| PolicyOutput { action: [action[2 * i], action[2 * i + 1]], value: value[i] })
            .collect())
    }
}

fn check_input(f: &Features) -> Result<(), RlnmError> {
    let sizes = [
        (f.human.len(), H * N_MAX * F_H),
        (f.mask.len(), H * N_MAX),
        (f.robot.len(), F_R),
        (f.guidance.len(), F_G),
    ];
    if sizes.iter().any(|(got, want)| got != want) {
        return Err(RlnmError::Features(features::FeatureError::BufferSize {
            name: "policy input",
            got: f.human.len() + f.mask.len() + f.robot.len() + f.guidance.len(),
            want: sizes.iter().map(|(_, w)| w).sum(),
        }));
    }
    let finite = |s: &[f32]| s.iter().all(|v| v.is_finite());
    if !(finite(&f.human) && finite(&f.mask) && finite(&f.robot) && finite(&f.guidance)) {
        return Err(RlnmError::Features(features::FeatureError::NonFinite("a policy input")));
    }
    Ok(())
}

fn check_metadata(path: &Path, meta: &Metadata) -> Result<ModelInfo, RlnmError> {
    let get = |key: &'static str| meta.get(key).map(str::to_string);
    let require = |key: &'static str, expected: String| -> Result<String, RlnmError> {
        match get(key) {
            Some(found) if found == expected => Ok(found),
            found => Err(RlnmError::Metadata { path: path.to_path_buf(), key, found, expected }),
        }
    };
    let feature_spec = require("feature_spec", FEATURE_SPEC.to_string())?;
    require("H", H.to_string())?;
    require("N_max", N_MAX.to_string())?;
    require("F_H", F_H.to_string())?;
    require("F_R", F_R.to_string())?;
    require("F_G", F_G.to_string())?;
    let guidance_conditioned = match meta.get("guidance_conditioned") {
        Some("true") => true,
        Some("false") => false,
        found => {
            return Err(RlnmError::Metadata {
                path: path.to_path_buf(),
                key: "guidance_conditioned",
                found: found.map(str::to_string),
                expected: "true or false".into(),
            });
        }
    };
    Ok(ModelInfo {
        path: path.to_path_buf(),
        feature_spec,
        guidance_conditioned,
        training_commit: get("training_commit"),
        config: get("config"),
    })
}
