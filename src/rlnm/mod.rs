//! RLNM, the paper's DRL block: a NaviSTAR-style spatio-temporal transformer policy trained with PPO
//! (`training/`), exported to ONNX and served here through ONNX Runtime. The policy input is built by
//! `crowdsim::features` only, from the last `H` observations and the guidance; the model file's
//! metadata must name the same feature spec, or it is refused at load.
//!
//! * `model`: a model opened by `onnx::open` (the runtime library from the settings or
//!   `ORT_DYLIB_PATH`), the metadata check, one batched run;
//! * `engine`: the model on its `onnx::ModelThread`, which micro-batches decisions of all episodes;
//! * `policy`: one episode's view: feature history -> engine -> world velocity (a_RL for SALM; the
//!   `sa-rlnm` and `navistar` methods through `navigator::RlnmNavigator`).
//!
//! Nothing here bounds velocities: every caller passes them through `fusion::safety`.

pub mod engine;
pub mod model;
pub mod policy;

use std::path::{Path, PathBuf};
use std::time::Duration;

pub use engine::RlnmEngine;
pub use model::{ModelInfo, PolicyOutput, RlnmModel};
pub use policy::RlnmPolicy;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RlnmError {
    #[error(transparent)]
    Runtime(#[from] crate::onnx::RuntimeError),
    #[error(
        "RLNM model {path} does not exist: export one with training/export.py (models/README.md) or set the model path"
    )]
    MissingModel { path: PathBuf },
    #[error("RLNM model {path} cannot be loaded: {reason}; re-export it with training/export.py")]
    Model { path: PathBuf, reason: String },
    #[error(
        "RLNM model {path}: metadata `{key}` is {found:?}, this build needs {expected:?}; the model was exported for \
         another feature layout: retrain and export with this commit's training/ (models/README.md)"
    )]
    Metadata { path: PathBuf, key: &'static str, found: Option<String>, expected: String },
    #[error("RLNM input refused: {0}")]
    Features(#[from] crowdsim::features::FeatureError),
    #[error("RLNM inference failed: {0}")]
    Inference(String),
    #[error("the RLNM inference thread has stopped")]
    Closed,
}

/// Where a model and the runtime come from, and how inference runs.
#[derive(Debug, Clone, PartialEq)]
pub struct RlnmConfig {
    pub model: PathBuf,
    /// The ONNX Runtime shared library; `None` reads `ORT_DYLIB_PATH`.
    pub library: Option<PathBuf>,
    /// ONNX Runtime intra-op threads per model.
    pub threads: usize,
    /// Largest micro-batch the inference thread forms.
    pub max_batch: usize,
    /// How long the thread may wait for a batch to fill while calls arrive faster than one per
    /// this; zero: it takes what has arrived (`onnx::Batching`).
    pub batch_wait: Duration,
}

impl RlnmConfig {
    pub fn new(model: impl Into<PathBuf>) -> Self {
        Self { model: model.into(), library: None, threads: 1, max_batch: 64, batch_wait: Duration::ZERO }
    }
}

/// Loads the model (and, on the first call, the runtime), checks it, and starts its inference
/// thread. Call once per model at start; share the engine between episodes.
pub fn load(cfg: &RlnmConfig) -> Result<RlnmEngine, RlnmError> {
    let library = crate::onnx::library_path(cfg.library.as_deref())?;
    let model = RlnmModel::load(&cfg.model, &library, cfg.threads)?;
    RlnmEngine::start(model, crate::onnx::Batching { max_batch: cfg.max_batch, wait: cfg.batch_wait })
}

/// `path` resolved against `root` when relative (settings name models relative to the repository).
pub fn resolve(root: &Path, path: &Path) -> PathBuf {
    if path.is_absolute() { path.to_path_buf() } else { root.join(path) }
}
