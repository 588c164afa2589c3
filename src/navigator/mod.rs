//! The assembly of navigators: `NavigatorConfig` (the settings and loaded models every navigator is
//! built from), `load_models` and `build(method)`. The contract they implement (`Navigator`,
//! `Decision`) is `control`; the model methods live with their models (`rlnm`, `cadrl`, `srnn`);
//! baseline policies from `crowdsim::baselines` are wrapped by `PolicyNavigator`; the language-backed
//! methods (`sa-lnm`, `sa-lfm`, `salm`) are `language::LanguageNavigator`, built from the
//! `blocks::LanguageBlocks` of one backend. A unicycle robot's navigator is the method's, behind
//! `unicycle::UnicycleNavigator` (the twist tracking).

pub mod blocks;
pub mod language;
pub mod unicycle;

use std::path::Path;
use std::sync::Arc;

use crowdsim::{Guidance, Observation, Policy, baselines};

pub use blocks::LanguageBlocks;

use crate::cadrl::{CadrlEngine, CadrlNavigator};
use crate::control::{Decision, Method, Mode, Model, Navigator, Sources};
use crate::fusion::safety;
use crate::memory::demos::DemoBank;
use crate::rlnm::{self, RlnmConfig, RlnmEngine, RlnmPolicy};
use crate::srnn::{SrnnEngine, SrnnNavigator};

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
    /// The guidance-conditioned RLNM, when loaded (`sa-rlnm`, `sa-lfm`, `salm`).
    pub rlnm: Option<RlnmEngine>,
    /// The NaviSTAR model, when loaded (`navistar`).
    pub navistar: Option<RlnmEngine>,
    /// The CADRL value network, when loaded (`cadrl`).
    pub cadrl: Option<CadrlEngine>,
    /// The SRNN policy, when loaded (`srnn`).
    pub srnn: Option<SrnnEngine>,
    /// The robot's preferred speed (m/s), which observations do not carry.
    pub robot_v_pref: f64,
    /// The decoder's acceleration limit (m/s^2): a fused command changes the robot's current
    /// velocity by at most this times the time step (0: no limit). The safety filter runs after it.
    pub max_accel: f64,
    /// The robot's kinematics: a unicycle's navigator tracks the method's velocity with a twist
    /// (`unicycle`), within these limits.
    pub kinematics: crowdsim::Kinematics,
}

impl std::fmt::Debug for NavigatorConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NavigatorConfig")
            .field("time_step", &self.time_step)
            .field("mode", &self.mode)
            .field("lm_half_life_s", &self.lm_half_life_s)
            .field("lockstep_every", &self.lockstep_every)
            .field("max_accel", &self.max_accel)
            .field("kinematics", &self.kinematics)
            .field("language", &self.language.as_ref().map(|l| l.backend.name()).unwrap_or("offline"))
            .field("demos", &self.demos.as_ref().map_or(0, |d| d.len()))
            .field("rlnm", &self.rlnm.as_ref().map(|e| e.info().path.display().to_string()))
            .field("navistar", &self.navistar.as_ref().map(|e| e.info().path.display().to_string()))
            .finish()
    }
}

/// See `NavigatorConfig::max_accel`: a lower limit loses more HF users, a higher one costs more in
/// jerk than it gains in successes (how it was chosen: docs/results.md, "The offline blocks'
/// settings").
pub const DEFAULT_MAX_ACCEL: f64 = 1.25;

impl Default for NavigatorConfig {
    fn default() -> Self {
        Self {
            time_step: crowdsim::CONTROL_TICK_S,
            mode: Mode::Realtime,
            lm_half_life_s: 1.0,
            lockstep_every: 1,
            language: None,
            demos: None,
            rlnm: None,
            navistar: None,
            cadrl: None,
            srnn: None,
            robot_v_pref: 1.0,
            max_accel: DEFAULT_MAX_ACCEL,
            kinematics: crowdsim::Kinematics::default(),
        }
    }
}

#[derive(Debug, Clone, thiserror::Error)]
pub enum BuildError {
    #[error("method `{method}` is not available: {reason}")]
    Unavailable { method: Method, reason: String },
}

/// Where the ONNX models are, and how the policies' threads batch.
#[derive(Debug, Clone, Copy)]
pub struct ModelPaths<'a> {
    pub rlnm: &'a Path,
    pub navistar: &'a Path,
    pub cadrl: &'a Path,
    pub srnn: &'a Path,
    /// The ONNX Runtime library (`None`: `ORT_DYLIB_PATH`).
    pub library: Option<&'a Path>,
    /// How long the RLNM's and NaviSTAR's threads may wait to fill a batch while calls arrive
    /// faster than one per this (`onnx::Batching`); zero: never.
    pub batch_wait: std::time::Duration,
}

/// Loads the models a set of methods needs (each at most once) into `cfg`; a relative path is found
/// as `onnx::locate` says. A model that cannot be loaded is left out and its reason returned (each
/// reason once), so the methods that need it fail when built.
pub fn load_models(methods: &[Method], paths: ModelPaths, cfg: &mut NavigatorConfig) -> Vec<String> {
    // One missing runtime fails every model the same way: it is reported once.
    let problems = std::cell::RefCell::new(Vec::new());
    let report = |e: String| {
        let mut problems = problems.borrow_mut();
        if !problems.contains(&e) {
            problems.push(e);
        }
    };
    let needed = |model: Model| methods.iter().any(|m| m.model() == Some(model));
    let load = |path: &Path| {
        let mut rlnm_cfg = RlnmConfig::new(crate::onnx::locate(path));
        rlnm_cfg.library = paths.library.map(Path::to_path_buf);
        rlnm_cfg.batch_wait = paths.batch_wait;
        rlnm::load(&rlnm_cfg).map_err(|e| report(e.to_string())).ok()
    };
    cfg.rlnm = needed(Model::Rlnm).then(|| load(paths.rlnm)).flatten();
    cfg.navistar = needed(Model::Navistar).then(|| load(paths.navistar)).flatten();
    cfg.cadrl = needed(Model::Cadrl)
        .then(|| {
            CadrlEngine::load(&crate::onnx::locate(paths.cadrl), paths.library)
                .map_err(|e| report(e.to_string()))
                .ok()
        })
        .flatten();
    cfg.srnn = needed(Model::Srnn)
        .then(|| {
            SrnnEngine::load(&crate::onnx::locate(paths.srnn), paths.library)
                .map_err(|e| report(e.to_string()))
                .ok()
        })
        .flatten();
    problems.into_inner()
}

/// `model`'s engine from `cfg`, or why `method` cannot run.
fn loaded<E: Clone>(method: Method, model: Model, engine: &Option<E>) -> Result<E, BuildError> {
    engine.clone().ok_or_else(|| BuildError::Unavailable {
        method,
        reason: format!(
            "the {} model did not load (its reason is reported when the models load; see models/README.md)",
            model.label()
        ),
    })
}

/// The navigator for `method`, for the robot `cfg.kinematics` describes; refused when the method
/// cannot drive it (`Method::drives`).
pub fn build(method: Method, cfg: &NavigatorConfig) -> Result<Box<dyn Navigator>, BuildError> {
    method.drives(cfg.kinematics.kind).map_err(|reason| BuildError::Unavailable { method, reason })?;
    let navigator = build_holonomic(method, cfg)?;
    Ok(match cfg.kinematics.kind {
        crowdsim::Drive::Holonomic => navigator,
        crowdsim::Drive::Unicycle => {
            Box::new(unicycle::UnicycleNavigator::new(navigator, cfg.kinematics, cfg.time_step))
        }
    })
}

/// The method's own navigator, proposing world-frame velocities.
fn build_holonomic(method: Method, cfg: &NavigatorConfig) -> Result<Box<dyn Navigator>, BuildError> {
    if let Some(name) = method.baseline() {
        let policy =
            baselines::by_name(name, cfg.time_step).expect("every baseline method is a crowdsim baseline");
        return Ok(Box::new(PolicyNavigator { method, policy }));
    }
    let rlnm_policy = |engine: RlnmEngine| RlnmPolicy::new(method.name(), engine, cfg.robot_v_pref);
    let language =
        |fusion, rl: Option<Box<dyn language::RlSource>>| -> Result<Box<dyn Navigator>, BuildError> {
            let blocks = cfg.language.clone().unwrap_or_else(|| LanguageBlocks::offline(cfg.time_step));
            Ok(Box::new(language::LanguageNavigator::new(method, fusion, rl, blocks, cfg.clone())))
        };
    match method {
        Method::SaLnm => language(language::Fusion::LnmOnly, None),
        Method::SaLfm => language(
            language::Fusion::Fixed,
            Some(Box::new(rlnm_policy(loaded(method, Model::Rlnm, &cfg.rlnm)?))),
        ),
        Method::Salm => language(
            language::Fusion::Lfm,
            Some(Box::new(rlnm_policy(loaded(method, Model::Rlnm, &cfg.rlnm)?))),
        ),
        Method::SaRlnm => {
            Ok(Box::new(RlnmNavigator::new(method, rlnm_policy(loaded(method, Model::Rlnm, &cfg.rlnm)?))))
        }
        Method::Navistar => Ok(Box::new(RlnmNavigator::new(
            method,
            rlnm_policy(loaded(method, Model::Navistar, &cfg.navistar)?),
        ))),
        Method::Cadrl => Ok(Box::new(CadrlNavigator::new(
            loaded(method, Model::Cadrl, &cfg.cadrl)?,
            cfg.robot_v_pref,
            cfg.time_step,
        ))),
        Method::Srnn => {
            Ok(Box::new(SrnnNavigator::new(loaded(method, Model::Srnn, &cfg.srnn)?, cfg.robot_v_pref)))
        }
        Method::Linear | Method::Orca | Method::OrcaSocial | Method::SocialForce => {
            unreachable!("baselines are built above")
        }
    }
}

/// RLNM alone behind the navigator interface (`sa-rlnm`, `navistar`), speed-limited like every
/// single-policy method.
pub struct RlnmNavigator {
    method: Method,
    policy: RlnmPolicy,
}

impl RlnmNavigator {
    pub fn new(method: Method, policy: RlnmPolicy) -> Self {
        Self { method, policy }
    }
}

#[async_trait::async_trait]
impl Navigator for RlnmNavigator {
    fn method(&self) -> Method {
        self.method
    }

    fn reset(&mut self) {
        self.policy.reset();
    }

    async fn decide(&mut self, obs: &Observation, guidance: &Guidance) -> Decision {
        let proposal = match self.policy.propose(obs, guidance).await {
            Ok(v) => Some(v),
            Err(e) => {
                tracing::warn!(method = %self.method, error = %e, "RLNM gave no action; stopping");
                None
            }
        };
        crate::control::single_proposal(proposal, guidance)
    }
}

/// A synchronous `crowdsim::Policy` behind the navigator interface, with the safety filter applied.
pub struct PolicyNavigator {
    method: Method,
    policy: Box<dyn Policy>,
}

#[async_trait::async_trait]
impl Navigator for PolicyNavigator {
    fn method(&self) -> Method {
        self.method
    }

    fn reset(&mut self) {
        self.policy.reset();
    }

    async fn decide(&mut self, obs: &Observation, guidance: &Guidance) -> Decision {
        let proposal = self.policy.act(obs, guidance);
        let (velocity, safety) = safety::limit(proposal, guidance);
        Decision { velocity, sources: Sources::default(), safety, twist: None }
    }
}
