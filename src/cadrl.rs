//! CADRL, the paper's value-network baseline (Chen et al., ICRA 2017, as CrowdNav trains it;
//! `training/cadrl.py`), served from ONNX: the value network of one robot and one human. Each
//! decision builds the 81 x N joint states of `crowdsim::cadrl`'s one-step lookahead, makes one
//! batched call on the model's thread (`onnx::ModelThread`), and picks the best action. Like the paper's baseline it takes only the task target from the guidance (the goal,
//! or the follow point in HF); the safety filter's speed limit bounds it like every method.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crowdsim::cadrl::{self, Human, JOINT_STATE_DIM, JOINT_STATE_SPEC, Reward, Robot};
use crowdsim::task::navigation_target;
use crowdsim::{Guidance, Observation, Vec2};
use ort::session::Session;
use ort::value::Tensor;
use serde::Deserialize;

use crate::control::{Decision, Method, Navigator};
use crate::onnx::{Metadata, ModelThread, OpenError, Opened, RuntimeError, Serve};

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CadrlError {
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    #[error(
        "CADRL model {path} does not exist: train and export one with training/cadrl.py (models/README.md)"
    )]
    MissingModel { path: PathBuf },
    #[error("CADRL model {path} cannot be used: {reason}; re-export it with training/export_cadrl.py")]
    Model { path: PathBuf, reason: String },
    #[error("CADRL inference failed: {0}")]
    Inference(String),
}

impl OpenError for CadrlError {
    fn missing(path: &Path) -> Self {
        CadrlError::MissingModel { path: path.to_path_buf() }
    }

    fn unusable(path: &Path, reason: String) -> Self {
        CadrlError::Model { path: path.to_path_buf(), reason }
    }
}

/// What the lookahead needs from the model file's metadata.
#[derive(Debug, Clone, PartialEq)]
pub struct CadrlInfo {
    pub path: PathBuf,
    /// The 81 actions for v_pref = 1 (world frame), scaled by the robot's v_pref.
    pub actions: Vec<Vec2>,
    pub gamma: f64,
    pub reward: Reward,
    pub training_commit: Option<String>,
}

#[derive(Deserialize)]
struct RewardMeta {
    success: f64,
    collision: f64,
    discomfort_dist: f64,
    discomfort_penalty_factor: f64,
}

/// The value network in ONNX Runtime: `joint_state [N, 13]` -> `value [N, 1]`.
pub struct CadrlModel {
    session: Session,
    info: CadrlInfo,
}

impl CadrlModel {
    /// Loads ONNX Runtime from `library` (first call in the process) and the model at `path`.
    pub fn load(path: &Path, library: &Path) -> Result<Self, CadrlError> {
        let Opened { session, metadata } = crate::onnx::open::<CadrlError>(path, library, 1)?;
        let info = Self::read_info(path, &metadata)?;
        Ok(Self { session, info })
    }

    fn read_info(path: &Path, meta: &Metadata) -> Result<CadrlInfo, CadrlError> {
        let bad = |reason: String| CadrlError::Model { path: path.to_path_buf(), reason };
        let get = |key: &str| meta.get(key);
        match get("joint_state_spec") {
            Some(spec) if spec == JOINT_STATE_SPEC => {}
            found => {
                return Err(bad(format!(
                    "metadata joint_state_spec is {found:?}, this build needs {JOINT_STATE_SPEC:?}"
                )));
            }
        }
        let actions: Vec<[f64; 2]> = get("actions")
            .and_then(|a| serde_json::from_str(a).ok())
            .ok_or_else(|| bad("metadata `actions` is missing or not a list of [vx, vy]".into()))?;
        let gamma: f64 = get("gamma")
            .and_then(|g| g.parse().ok())
            .filter(|g: &f64| (0.0..=1.0).contains(g))
            .ok_or_else(|| bad("metadata `gamma` is missing or not in [0, 1]".into()))?;
        let reward: RewardMeta = get("reward")
            .and_then(|r| serde_json::from_str(r).ok())
            .ok_or_else(|| bad("metadata `reward` is missing or malformed".into()))?;
        if actions.is_empty() || actions.iter().flatten().any(|v| !v.is_finite()) {
            return Err(bad("metadata `actions` is empty or not finite".into()));
        }
        Ok(CadrlInfo {
            path: path.to_path_buf(),
            actions: actions.iter().map(|a| Vec2::new(a[0], a[1])).collect(),
            gamma,
            reward: Reward {
                success: reward.success,
                collision: reward.collision,
                discomfort_dist: reward.discomfort_dist,
                discomfort_penalty_factor: reward.discomfort_penalty_factor,
            },
            training_commit: get("training_commit").map(str::to_string),
        })
    }

    pub fn info(&self) -> &CadrlInfo {
        &self.info
    }

    /// The values of `rows` (a whole number of joint states).
    pub fn values(&mut self, rows: Vec<f32>) -> Result<Vec<f32>, CadrlError> {
        let n = rows.len() / JOINT_STATE_DIM;
        if n == 0 || !rows.len().is_multiple_of(JOINT_STATE_DIM) || !rows.iter().all(|v| v.is_finite()) {
            return Err(CadrlError::Inference(format!(
                "{} input numbers are not finite joint states",
                rows.len()
            )));
        }
        let fail = |e: ort::Error| CadrlError::Inference(e.to_string());
        let input = Tensor::from_array(([n, JOINT_STATE_DIM], rows)).map_err(fail)?;
        let outputs = self.session.run(ort::inputs!["joint_state" => input]).map_err(fail)?;
        let (_, values) = outputs["value"].try_extract_tensor::<f32>().map_err(fail)?;
        if values.len() != n || !values.iter().all(|v| v.is_finite()) {
            return Err(CadrlError::Inference(format!(
                "{} values for {n} joint states, or not finite",
                values.len()
            )));
        }
        Ok(values.to_vec())
    }
}

/// One decision's rows at a time: the lookahead is already one batch.
impl Serve for CadrlModel {
    type Call = Vec<f32>;
    type Answer = Result<Vec<f32>, CadrlError>;

    fn serve(&mut self, calls: Vec<Vec<f32>>) -> Vec<Self::Answer> {
        calls.into_iter().map(|rows| self.values(rows)).collect()
    }
}

/// A loaded model on its thread, shared by every episode that runs `cadrl`.
#[derive(Clone)]
pub struct CadrlEngine {
    thread: ModelThread<CadrlModel>,
    info: Arc<CadrlInfo>,
}

impl CadrlEngine {
    /// Takes ownership of a loaded model and starts its thread.
    pub fn new(model: CadrlModel) -> Result<Self, CadrlError> {
        let info = Arc::new(model.info().clone());
        let thread = ModelThread::start("cadrl", &info.path, model, crate::onnx::Batching::SINGLE)
            .map_err(|e| CadrlError::Inference(format!("cannot start the model's thread: {e}")))?;
        Ok(Self { thread, info })
    }

    pub fn load(path: &Path, library: Option<&Path>) -> Result<Self, CadrlError> {
        let library = crate::onnx::library_path(library)?;
        Self::new(CadrlModel::load(path, &library)?)
    }

    pub fn info(&self) -> &CadrlInfo {
        &self.info
    }

    /// The values of `rows`, computed on the model's thread.
    pub async fn values(&self, rows: Vec<f32>) -> Result<Vec<f32>, CadrlError> {
        self.thread.call(rows).await.map_err(|e| CadrlError::Inference(e.to_string()))?
    }
}

/// `cadrl` behind the navigator interface.
pub struct CadrlNavigator {
    engine: CadrlEngine,
    actions: Vec<Vec2>,
    v_pref: f64,
    time_step: f64,
}

impl CadrlNavigator {
    /// `v_pref` is the robot's preferred speed (m/s), which observations do not carry; the model's
    /// actions are for v_pref = 1 and scale with it.
    pub fn new(engine: CadrlEngine, v_pref: f64, time_step: f64) -> Self {
        let actions = engine.info().actions.iter().map(|a| a * v_pref).collect();
        Self { engine, actions, v_pref, time_step }
    }

    /// The lookahead's choice, or why there is none.
    async fn propose(&self, obs: &Observation, guidance: &Guidance) -> Result<Vec2, CadrlError> {
        let Some(goal) = navigation_target(obs, guidance) else { return Ok(Vec2::zeros()) };
        let robot = Robot {
            position: obs.robot.position(),
            velocity: obs.robot.velocity(),
            radius: obs.robot.radius,
            goal,
            v_pref: self.v_pref,
        };
        let humans: Vec<Human> = obs
            .humans
            .iter()
            .map(|h| Human { position: h.position(), velocity: h.velocity(), radius: h.radius })
            .collect();
        let dt = self.time_step;
        if let Some(k) = cadrl::without_network(&robot, &humans, &self.actions, dt) {
            return Ok(self.actions[k]);
        }
        let mut rows = Vec::new();
        cadrl::lookahead_rows(&robot, &humans, &self.actions, dt, &mut rows);
        let values = self.engine.values(rows).await?;
        let info = self.engine.info();
        Ok(self.actions[cadrl::choose(&robot, &humans, &self.actions, &values, info.gamma, dt, &info.reward)])
    }
}

#[async_trait::async_trait]
impl Navigator for CadrlNavigator {
    fn method(&self) -> Method {
        Method::Cadrl
    }

    fn reset(&mut self) {}

    async fn decide(&mut self, obs: &Observation, guidance: &Guidance) -> Decision {
        let proposal = match self.propose(obs, guidance).await {
            Ok(v) => Some(v),
            Err(e) => {
                tracing::warn!(error = %e, "CADRL gave no action; stopping");
                None
            }
        };
        crate::control::single_proposal(proposal, guidance)
    }
}
