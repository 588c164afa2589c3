//! Navigator: the per-episode pipeline that turns an observation and the current guidance into a
//! safe velocity. The server's episode actor and `salm eval` both drive one through this trait, so
//! what is measured is what is served. Baseline policies from `crowdsim::baselines` are wrapped by
//! `PolicyNavigator`; the language-backed methods (`sa-lnm`, and the fused SALM pipeline once the
//! RLNM is there) are `language::LanguageNavigator`.

pub mod language;

use std::path::Path;
use std::sync::Arc;

use crowdsim::{Guidance, Observation, Policy, Vec2, baselines};
use serde::Serialize;

use crate::cadrl::{CadrlEngine, CadrlNavigator};
use crate::config::Mode;
use crate::fusion::safety::{self, SafetyRule};
use crate::llm::blocks::LanguageBlocks;
use crate::llm::config::LlmBackend;
use crate::llm::prompts::Prompts;
use crate::llm::record::NoopSink;
use crate::memory::demos::DemoBank;
use crate::rlnm::{self, RlnmConfig, RlnmEngine, RlnmNavigator, RlnmPolicy};
use crate::srnn::{SrnnEngine, SrnnNavigator};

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

/// Why the robot did what it did: the latest language cycle's traces (prompt, raw answer, parsed
/// result, timings), as `GET /v1/episodes/{id}` shows them.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct NavigatorTrace {
    /// Observation time the cycle was computed for, seconds.
    pub t: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lnm: Option<crate::llm::BlockTrace>,
    /// The LFM's graph of thoughts, every thought with its inputs, text and score.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lfm: Option<crate::lfm::GraphTrace>,
    /// The weights the cycle produced, before ageing.
    pub weights: [f64; 2],
}

#[async_trait::async_trait]
pub trait Navigator: Send {
    /// The method name (`orca`, `salm`, ...).
    fn method(&self) -> &str;
    /// Forget per-episode state.
    fn reset(&mut self);
    async fn decide(&mut self, obs: &Observation, guidance: &Guidance) -> Decision;
    /// The latest language cycle's traces; `None` for methods without language blocks.
    fn trace(&self) -> Option<NavigatorTrace> {
        None
    }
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
}

impl std::fmt::Debug for NavigatorConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NavigatorConfig")
            .field("time_step", &self.time_step)
            .field("mode", &self.mode)
            .field("lm_half_life_s", &self.lm_half_life_s)
            .field("lockstep_every", &self.lockstep_every)
            .field("max_accel", &self.max_accel)
            .field("language", &self.language.as_ref().map(|l| l.backend.name()).unwrap_or("offline"))
            .field("demos", &self.demos.as_ref().map_or(0, |d| d.len()))
            .field("rlnm", &self.rlnm.as_ref().map(|e| e.info().path.display().to_string()))
            .field("navistar", &self.navistar.as_ref().map(|e| e.info().path.display().to_string()))
            .finish()
    }
}

/// See `NavigatorConfig::max_accel`. Chosen in session 4 among 0.75, 1.0, 1.25, 1.5, 2.0 and 3.0
/// m/s^2 by `salm eval --method salm` on seeds 4000..4999 (1,000 episodes per task, not the Table 1
/// seeds): below 1.25 more HF users are lost, above it the jerk term costs more SS than the extra
/// successes bring. (Session 2 had chosen 1.5 on the Table 1 seeds themselves.)
pub const DEFAULT_MAX_ACCEL: f64 = 1.25;

impl Default for NavigatorConfig {
    fn default() -> Self {
        Self {
            time_step: 0.25,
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
        }
    }
}

#[derive(Debug, Clone, thiserror::Error)]
pub enum BuildError {
    #[error("unknown method `{0}` (known: {known})", known = METHODS.join(", "))]
    Unknown(String),
    #[error("method `{method}` is not available: {reason}")]
    Unavailable { method: String, reason: String },
}

/// Every method name `build` accepts; the RLNM-based ones need their model loaded.
pub const METHODS: &[&str] = &[
    "linear",
    "orca",
    "orca-social",
    "social-force",
    "cadrl",
    "srnn",
    "sa-lnm",
    "sa-rlnm",
    "navistar",
    "sa-lfm",
    "salm",
];

/// Methods that run the guidance-conditioned RLNM.
pub fn needs_rlnm(method: &str) -> bool {
    matches!(method, "sa-rlnm" | "sa-lfm" | "salm")
}

/// Where the ONNX models are.
#[derive(Debug, Clone, Copy)]
pub struct ModelPaths<'a> {
    pub rlnm: &'a Path,
    pub navistar: &'a Path,
    pub cadrl: &'a Path,
    pub srnn: &'a Path,
    /// The ONNX Runtime library (`None`: `ORT_DYLIB_PATH`).
    pub library: Option<&'a Path>,
}

/// Loads the models a set of methods needs (each at most once) into `cfg`. A model that cannot be
/// loaded is left out and its reason returned, so the methods that need it fail with that reason
/// when built.
pub fn load_models(methods: &[&str], paths: ModelPaths, cfg: &mut NavigatorConfig) -> Vec<String> {
    let mut problems = Vec::new();
    let mut load = |path: &Path| {
        let mut rlnm_cfg = RlnmConfig::new(path);
        rlnm_cfg.library = paths.library.map(Path::to_path_buf);
        rlnm::load(&rlnm_cfg).map_err(|e| problems.push(e.to_string())).ok()
    };
    cfg.rlnm = methods.iter().any(|m| needs_rlnm(m)).then(|| load(paths.rlnm)).flatten();
    cfg.navistar = methods.contains(&"navistar").then(|| load(paths.navistar)).flatten();
    cfg.cadrl = methods
        .contains(&"cadrl")
        .then(|| CadrlEngine::load(paths.cadrl, paths.library).map_err(|e| problems.push(e.to_string())).ok())
        .flatten();
    cfg.srnn = methods
        .contains(&"srnn")
        .then(|| SrnnEngine::load(paths.srnn, paths.library).map_err(|e| problems.push(e.to_string())).ok())
        .flatten();
    problems
}

fn engine(method: &str, engine: &Option<RlnmEngine>, which: &str) -> Result<RlnmEngine, BuildError> {
    engine.clone().ok_or_else(|| BuildError::Unavailable {
        method: method.to_string(),
        reason: format!(
            "the {which} model is not loaded (see models/README.md; the server logs why at start)"
        ),
    })
}

/// The navigator for `method`.
pub fn build(method: &str, cfg: &NavigatorConfig) -> Result<Box<dyn Navigator>, BuildError> {
    if let Some(policy) = baselines::by_name(method, cfg.time_step) {
        return Ok(Box::new(PolicyNavigator { policy }));
    }
    let rlnm_policy = |engine: RlnmEngine| RlnmPolicy::new(method, engine, cfg.robot_v_pref);
    let language =
        |fusion, rl: Option<Box<dyn language::RlSource>>| -> Result<Box<dyn Navigator>, BuildError> {
            // Offline blocks need no configuration, so building them only fails on a broken build.
            let blocks = match &cfg.language {
                Some(b) => b.clone(),
                None => LanguageBlocks::new(
                    &LlmBackend::Offline,
                    Arc::new(Prompts::embedded()),
                    Arc::new(NoopSink),
                )
                .map_err(|e| BuildError::Unavailable { method: method.to_string(), reason: e.to_string() })?,
            };
            Ok(Box::new(language::LanguageNavigator::new(
                method,
                fusion,
                rl,
                blocks.lnm,
                blocks.lfm,
                blocks.prompts,
                cfg.clone(),
            )))
        };
    match method {
        "sa-lnm" => language(language::Fusion::LnmOnly, None),
        "sa-lfm" => {
            language(language::Fusion::Fixed, Some(Box::new(rlnm_policy(engine(method, &cfg.rlnm, "RLNM")?))))
        }
        "salm" => {
            language(language::Fusion::Lfm, Some(Box::new(rlnm_policy(engine(method, &cfg.rlnm, "RLNM")?))))
        }
        "sa-rlnm" => Ok(Box::new(RlnmNavigator::new(rlnm_policy(engine(method, &cfg.rlnm, "RLNM")?)))),
        "navistar" => {
            Ok(Box::new(RlnmNavigator::new(rlnm_policy(engine(method, &cfg.navistar, "NaviSTAR")?))))
        }
        "cadrl" => {
            let engine = cfg.cadrl.clone().ok_or_else(|| BuildError::Unavailable {
                method: method.to_string(),
                reason: "the CADRL model is not loaded (see models/README.md; the server logs why at start)"
                    .into(),
            })?;
            Ok(Box::new(CadrlNavigator::new(engine, cfg.robot_v_pref, cfg.time_step)))
        }
        "srnn" => {
            let engine = cfg.srnn.clone().ok_or_else(|| BuildError::Unavailable {
                method: method.to_string(),
                reason: "the SRNN model is not loaded (see models/README.md; the server logs why at start)"
                    .into(),
            })?;
            Ok(Box::new(SrnnNavigator::new(engine, cfg.robot_v_pref)))
        }
        _ => Err(BuildError::Unknown(method.to_string())),
    }
}

/// The decision of a method with one learned proposal (`sa-rlnm`, `navistar`, `cadrl`, `srnn`): the proposal
/// within the speed limit, reported as `rl`; no proposal (the model failed) is a stop.
pub fn single_proposal(proposal: Option<Vec2>, guidance: &Guidance) -> Decision {
    let (velocity, safety) = safety::limit(proposal.unwrap_or(Vec2::new(f64::NAN, f64::NAN)), guidance);
    Decision { velocity, sources: Sources { rl: proposal.map(|v| [v.x, v.y]), ..Default::default() }, safety }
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
