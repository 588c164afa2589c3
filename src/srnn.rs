//! SRNN, the paper's structural-RNN baseline (DS-RNN, Liu et al., ICRA 2021; `training/srnn.py`),
//! served from ONNX. The network is recurrent: each step's graph takes the hidden states of the
//! node RNN, the temporal edge RNN and one spatial edge RNN per human, and returns the new ones.
//! Those states live in the episode's navigator, so a robot that reconnects to its episode resumes
//! them and a new episode (or `reset`) starts from zeros; each human's spatial state follows their
//! tracking id (`crowdsim::srnn::SpatialSlots`). A server restart revives an episode with zeroed
//! states. Like the paper's baseline it takes only the task target from the guidance (the goal, or
//! the follow point in HF); the safety filter's speed limit bounds it like every method.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crowdsim::srnn::{self, EDGE_DIM, INPUT_SPEC, Input, ROBOT_NODE_DIM, SpatialSlots};
use crowdsim::task::navigation_target;
use crowdsim::{Guidance, Observation, Vec2};
use ort::session::Session;
use ort::value::Tensor;

use crate::control::{Decision, Method, Navigator};
use crate::onnx::{ModelThread, OpenError, Opened, RuntimeError, Serve};

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SrnnError {
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    #[error(
        "SRNN model {path} does not exist: train and export one with training/srnn.py (models/README.md)"
    )]
    MissingModel { path: PathBuf },
    #[error("SRNN model {path} cannot be used: {reason}; re-export it with training/export_srnn.py")]
    Model { path: PathBuf, reason: String },
    #[error("SRNN inference failed: {0}")]
    Inference(String),
}

impl OpenError for SrnnError {
    fn missing(path: &Path) -> Self {
        SrnnError::MissingModel { path: path.to_path_buf() }
    }

    fn unusable(path: &Path, reason: String) -> Self {
        SrnnError::Model { path: path.to_path_buf(), reason }
    }
}

/// What the model file's metadata says about its recurrent states.
#[derive(Debug, Clone, PartialEq)]
pub struct SrnnInfo {
    pub path: PathBuf,
    /// Node RNN hidden size.
    pub node_rnn: usize,
    /// Edge RNN hidden size (temporal and per human).
    pub edge_rnn: usize,
    pub training_commit: Option<String>,
}

/// The recurrent states of one episode.
#[derive(Debug, Clone, PartialEq)]
pub struct SrnnState {
    pub node: Vec<f32>,
    pub temporal: Vec<f32>,
    pub spatial: SpatialSlots,
}

impl SrnnState {
    pub fn zeros(info: &SrnnInfo) -> Self {
        Self {
            node: vec![0.0; info.node_rnn],
            temporal: vec![0.0; info.edge_rnn],
            spatial: SpatialSlots::new(info.edge_rnn),
        }
    }
}

/// One step's result: the velocity (world frame, m/s, before any clip) and the new states.
struct StepOut {
    velocity: [f32; 2],
    node: Vec<f32>,
    temporal: Vec<f32>,
    spatial: Vec<f32>,
}

/// The network in ONNX Runtime, one step at batch 1.
pub struct SrnnModel {
    session: Session,
    info: SrnnInfo,
}

impl SrnnModel {
    /// Loads ONNX Runtime from `library` (first call in the process) and the model at `path`.
    pub fn load(path: &Path, library: &Path) -> Result<Self, SrnnError> {
        let Opened { session, metadata: meta } = crate::onnx::open::<SrnnError>(path, library, 1)?;
        let bad = |reason: String| SrnnError::Model { path: path.to_path_buf(), reason };
        match meta.get("input_spec") {
            Some(spec) if spec == INPUT_SPEC => {}
            found => {
                return Err(bad(format!(
                    "metadata input_spec is {found:?}, this build needs {INPUT_SPEC:?}"
                )));
            }
        }
        let size = |key: &str| -> Result<usize, SrnnError> {
            meta.get(key)
                .and_then(|v| v.parse().ok())
                .filter(|v: &usize| *v > 0)
                .ok_or_else(|| bad(format!("metadata `{key}` is missing or not a positive size")))
        };
        let info = SrnnInfo {
            path: path.to_path_buf(),
            node_rnn: size("node_rnn")?,
            edge_rnn: size("edge_rnn")?,
            training_commit: meta.get("training_commit").map(str::to_string),
        };
        Ok(Self { session, info })
    }

    pub fn info(&self) -> &SrnnInfo {
        &self.info
    }

    /// One step from `input` and the states `state` (spatial rows in `input.ids` order).
    fn step(
        &mut self,
        input: &Input,
        node: &[f32],
        temporal: &[f32],
        spatial: Vec<f32>,
    ) -> Result<StepOut, SrnnError> {
        let n = input.spatial_edges.len();
        let fail = |e: ort::Error| SrnnError::Inference(e.to_string());
        let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
        let edges: Vec<f32> = input.spatial_edges.iter().flatten().copied().collect();
        if !finite(&input.robot_node) || !finite(&input.temporal_edge) || !finite(&edges) {
            return Err(SrnnError::Inference("the input is not finite".into()));
        }
        let (hn, he) = (self.info.node_rnn, self.info.edge_rnn);
        let outputs = self
            .session
            .run(ort::inputs![
                "robot_node" => Tensor::from_array(([1, ROBOT_NODE_DIM], input.robot_node.to_vec())).map_err(fail)?,
                "temporal_edges" => Tensor::from_array(([1, EDGE_DIM], input.temporal_edge.to_vec())).map_err(fail)?,
                "spatial_edges" => Tensor::from_array(([1, n, EDGE_DIM], edges)).map_err(fail)?,
                "h_node" => Tensor::from_array(([1, hn], node.to_vec())).map_err(fail)?,
                "h_temporal" => Tensor::from_array(([1, he], temporal.to_vec())).map_err(fail)?,
                "h_spatial" => Tensor::from_array(([1, n, he], spatial)).map_err(fail)?,
            ])
            .map_err(fail)?;
        let take = |name: &str, len: usize| -> Result<Vec<f32>, SrnnError> {
            let (_, v) = outputs[name].try_extract_tensor::<f32>().map_err(fail)?;
            if v.len() != len || !finite(v) {
                return Err(SrnnError::Inference(format!(
                    "output {name}: {} numbers, wanted {len} finite",
                    v.len()
                )));
            }
            Ok(v.to_vec())
        };
        let action = take("action", 2)?;
        Ok(StepOut {
            velocity: [action[0], action[1]],
            node: take("h_node_out", hn)?,
            temporal: take("h_temporal_out", he)?,
            spatial: take("h_spatial_out", n * he)?,
        })
    }

    /// One step of an episode whose states are `state`: returns the velocity (world frame, m/s)
    /// and advances `state`. On an error `state` is left as it was.
    pub fn advance(&mut self, input: &Input, state: &mut SrnnState) -> Result<Vec2, SrnnError> {
        let spatial = state.spatial.gather(&input.ids);
        let out = self.step(input, &state.node, &state.temporal, spatial)?;
        state.node = out.node;
        state.temporal = out.temporal;
        state.spatial.scatter(&input.ids, &out.spatial);
        Ok(Vec2::new(f64::from(out.velocity[0]), f64::from(out.velocity[1])))
    }
}

/// One episode's step at a time (batch 1): each carries its own states.
impl Serve for SrnnModel {
    type Call = (Input, SrnnState);
    type Answer = (Result<Vec2, SrnnError>, SrnnState);

    fn serve(&mut self, calls: Vec<Self::Call>) -> Vec<Self::Answer> {
        calls
            .into_iter()
            .map(|(input, mut state)| {
                let v = self.advance(&input, &mut state);
                (v, state)
            })
            .collect()
    }
}

/// A loaded model on its thread, shared by every episode that runs `srnn`.
#[derive(Clone)]
pub struct SrnnEngine {
    thread: ModelThread<SrnnModel>,
    info: Arc<SrnnInfo>,
}

impl SrnnEngine {
    /// Takes ownership of a loaded model and starts its thread.
    pub fn new(model: SrnnModel) -> Result<Self, SrnnError> {
        let info = Arc::new(model.info().clone());
        let thread = ModelThread::start("srnn", &info.path, model, crate::onnx::Batching::SINGLE)
            .map_err(|e| SrnnError::Inference(format!("cannot start the model's thread: {e}")))?;
        Ok(Self { thread, info })
    }

    pub fn load(path: &Path, library: Option<&Path>) -> Result<Self, SrnnError> {
        let library = crate::onnx::library_path(library)?;
        Self::new(SrnnModel::load(path, &library)?)
    }

    pub fn info(&self) -> &SrnnInfo {
        &self.info
    }

    /// `SrnnModel::advance` on the model's thread. If the step panics the states are lost, and the
    /// episode goes on from zeros.
    pub async fn advance(&self, input: Input, state: SrnnState) -> (Result<Vec2, SrnnError>, SrnnState) {
        match self.thread.call((input, state)).await {
            Ok(done) => done,
            Err(e) => (Err(SrnnError::Inference(e.to_string())), SrnnState::zeros(&self.info)),
        }
    }
}

/// `srnn` behind the navigator interface, holding its episode's recurrent states.
pub struct SrnnNavigator {
    engine: SrnnEngine,
    state: Option<SrnnState>,
    v_pref: f64,
}

impl SrnnNavigator {
    /// `v_pref` is the robot's preferred speed (m/s), which observations do not carry: the robot
    /// node's sixth number, and the norm DS-RNN clips its action to.
    pub fn new(engine: SrnnEngine, v_pref: f64) -> Self {
        let state = Some(SrnnState::zeros(engine.info()));
        Self { engine, state, v_pref }
    }

    /// The recurrent states now (for inspection and tests).
    pub fn state(&self) -> Option<&SrnnState> {
        self.state.as_ref()
    }

    async fn propose(&mut self, obs: &Observation, guidance: &Guidance) -> Result<Vec2, SrnnError> {
        let target = navigation_target(obs, guidance);
        // Without a target the network still steps (its states stay current) and the robot stops.
        let input = srnn::input(obs, target.unwrap_or(obs.robot.position()), self.v_pref);
        let state = self.state.take().unwrap_or_else(|| SrnnState::zeros(self.engine.info()));
        let (velocity, state) = self.engine.advance(input, state).await;
        self.state = Some(state);
        let v = velocity?;
        if target.is_none() {
            return Ok(Vec2::zeros());
        }
        // DS-RNN's `clip_action`: a holonomic velocity longer than v_pref is scaled back to it.
        let norm = v.norm();
        Ok(if norm > self.v_pref { v * (self.v_pref / norm) } else { v })
    }
}

#[async_trait::async_trait]
impl Navigator for SrnnNavigator {
    fn method(&self) -> Method {
        Method::Srnn
    }

    fn reset(&mut self) {
        self.state = Some(SrnnState::zeros(self.engine.info()));
    }

    async fn decide(&mut self, obs: &Observation, guidance: &Guidance) -> Decision {
        let proposal = match self.propose(obs, guidance).await {
            Ok(v) => Some(v),
            Err(e) => {
                tracing::warn!(error = %e, "SRNN gave no action; stopping");
                None
            }
        };
        crate::control::single_proposal(proposal, guidance)
    }
}
