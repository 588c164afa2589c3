//! The Python module `crowdsim_py._native`: one class, `NativeVecEnv`, that steps `n` training
//! episodes per call in Rust (the GIL released) and hands back numpy arrays. The gymnasium-facing
//! classes (`CrowdEnv`, `VecCrowdEnv`) are thin Python in `python/crowdsim_py/__init__.py`; the
//! single env is this class with `n = 1` and no auto-reset.
//!
//! Episode seeds: env `i`'s `k`-th episode after `reset(seed)` runs seed `seed + i + k * n`, so a
//! vector env replays exactly the episodes single envs reset with those seeds would.

use std::collections::HashMap;

use numpy::{AllowTypeChange, PyArray1, PyArray2, PyArrayLike2, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crowdsim::Vec2;
use crowdsim::baselines;
use crowdsim::features::{self, Conditioning, FeatureSlices};
use crowdsim::metrics::Outcome;
use crowdsim::scenario::{Scenario, ScenarioMix};

use crate::episode::{EpisodeConfig, TaskChoice, TrainingEpisode};
use crate::reward::RewardConfig;

const HUMAN_LEN: usize = features::H * features::N_MAX * features::F_H;
const MASK_LEN: usize = features::H * features::N_MAX;

/// Outcome codes in `info["outcome"]`: 0 while the episode runs.
fn outcome_code(o: Option<&Outcome>) -> i8 {
    match o {
        None => 0,
        Some(Outcome::Success) => 1,
        Some(Outcome::Collision) => 2,
        Some(Outcome::Timeout) => 3,
        Some(Outcome::LostUser) => 4,
        Some(Outcome::Error) => 5,
    }
}

fn reward_config(weights: Option<HashMap<String, f64>>) -> PyResult<RewardConfig> {
    let mut cfg = RewardConfig::default();
    for (key, value) in weights.unwrap_or_default() {
        if !value.is_finite() {
            return Err(PyValueError::new_err(format!("reward weight `{key}` is not finite")));
        }
        let slot = match key.as_str() {
            "success" => &mut cfg.success,
            "collision" => &mut cfg.collision,
            "lost_user" => &mut cfg.lost_user,
            "timeout" => &mut cfg.timeout,
            "progress" => &mut cfg.progress,
            "intrusion" => &mut cfg.intrusion,
            "discomfort" => &mut cfg.discomfort,
            "speeding" => &mut cfg.speeding,
            "norm_violation" => &mut cfg.norm_violation,
            "follow_band" => &mut cfg.follow_band,
            "meet_user" => &mut cfg.meet_user,
            "step" => &mut cfg.step,
            other => return Err(PyValueError::new_err(format!("unknown reward weight `{other}`"))),
        };
        *slot = value;
    }
    Ok(cfg)
}

fn pair<T: Copy>(key: &str, v: Vec<T>) -> PyResult<(T, T)> {
    match v[..] {
        [a, b] => Ok((a, b)),
        _ => Err(PyValueError::new_err(format!("scenario_mix `{key}` is a pair [min, max]"))),
    }
}

/// The `scenario_mix` dict as a `ScenarioMix` around `base` (a generated scenario).
fn scenario_mix_of(d: &Bound<'_, PyDict>, base: &Scenario) -> PyResult<ScenarioMix> {
    let Some(crowd) = &base.crowd else {
        return Err(PyValueError::new_err("scenario_mix needs a generated scenario (a [crowd] table)"));
    };
    let mut mix = ScenarioMix {
        humans: (crowd.humans, crowd.humans),
        radius: (crowd.radius, crowd.radius),
        user_probability: 1.0,
        humans_per_metre: None,
    };
    for (key, value) in d.iter() {
        let key: String = key.extract()?;
        match key.as_str() {
            "humans" => mix.humans = pair(&key, value.extract()?)?,
            "radius" => mix.radius = pair(&key, value.extract()?)?,
            "user_probability" => mix.user_probability = value.extract()?,
            "humans_per_metre" => mix.humans_per_metre = value.extract()?,
            other => {
                return Err(PyValueError::new_err(format!(
                    "unknown scenario_mix key `{other}` (humans, radius, user_probability, humans_per_metre)"
                )));
            }
        }
    }
    mix.validate().map_err(|e| PyValueError::new_err(format!("scenario_mix: {e}")))?;
    Ok(mix)
}

/// Per-env results of one call, before they become numpy arrays.
#[derive(Default)]
struct Batch {
    human: Vec<f32>,
    mask: Vec<f32>,
    robot: Vec<f32>,
    guidance: Vec<f32>,
    reward: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    outcome: Vec<i8>,
    episode_return: Vec<f32>,
    episode_length: Vec<i32>,
    episode_intrusion_ratio: Vec<f32>,
    episode_seed: Vec<u64>,
    task_hf: Vec<bool>,
    feedback_fired: Vec<bool>,
    min_gap: Vec<f32>,
    intrusion: Vec<bool>,
}

impl Batch {
    fn new(n: usize) -> Self {
        Self {
            human: vec![0.0; n * HUMAN_LEN],
            mask: vec![0.0; n * MASK_LEN],
            robot: vec![0.0; n * features::F_R],
            guidance: vec![0.0; n * features::F_G],
            ..Default::default()
        }
    }

    fn slices(&mut self, i: usize) -> FeatureSlices<'_> {
        FeatureSlices {
            human: &mut self.human[i * HUMAN_LEN..(i + 1) * HUMAN_LEN],
            mask: &mut self.mask[i * MASK_LEN..(i + 1) * MASK_LEN],
            robot: &mut self.robot[i * features::F_R..(i + 1) * features::F_R],
            guidance: &mut self.guidance[i * features::F_G..(i + 1) * features::F_G],
        }
    }

    fn observation<'py>(&mut self, py: Python<'py>, n: usize) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let h = (features::H, features::N_MAX);
        d.set_item(
            "human",
            PyArray1::from_vec(py, std::mem::take(&mut self.human)).reshape([n, h.0, h.1, features::F_H])?,
        )?;
        d.set_item("mask", PyArray1::from_vec(py, std::mem::take(&mut self.mask)).reshape([n, h.0, h.1])?)?;
        d.set_item(
            "robot",
            PyArray1::from_vec(py, std::mem::take(&mut self.robot)).reshape([n, features::F_R])?,
        )?;
        d.set_item(
            "guidance",
            PyArray1::from_vec(py, std::mem::take(&mut self.guidance)).reshape([n, features::F_G])?,
        )?;
        Ok(d)
    }
}

/// What `step_all` moves each env by.
#[derive(Clone, Copy)]
enum Actions<'a> {
    /// Policy actions, `[n * 2]`, target frame, in `[-1, 1]`.
    Policy(&'a [f32]),
    /// World velocities, `[n * 2]`, m/s.
    Velocity(&'a [f64]),
}

#[pyclass(module = "crowdsim_py._native")]
pub struct NativeVecEnv {
    config: EpisodeConfig,
    autoreset: bool,
    base_seed: u64,
    episodes_started: Vec<u64>,
    episodes: Vec<Option<TrainingEpisode>>,
}

impl NativeVecEnv {
    fn n(&self) -> usize {
        self.episodes.len()
    }

    fn next_episode(&mut self, i: usize) -> Result<(), String> {
        let k = self.episodes_started[i];
        let seed = self.base_seed.wrapping_add(i as u64).wrapping_add(k.wrapping_mul(self.n() as u64));
        self.episodes[i] = Some(TrainingEpisode::start(&self.config, seed)?);
        self.episodes_started[i] = k + 1;
        Ok(())
    }

    fn reset_all(&mut self, seed: u64) -> Result<Batch, String> {
        self.base_seed = seed;
        self.episodes_started.iter_mut().for_each(|k| *k = 0);
        let n = self.n();
        let mut batch = Batch::new(n);
        for i in 0..n {
            self.next_episode(i)?;
            let ep = self.episodes[i].as_mut().expect("just started");
            ep.write_observation(batch.slices(i)).map_err(|e| e.to_string())?;
        }
        Ok(batch)
    }

    fn episode(&self, i: usize) -> PyResult<&TrainingEpisode> {
        self.episodes.get(i).and_then(|e| e.as_ref()).ok_or_else(|| {
            PyValueError::new_err("no such episode (index out of range, or reset() not called)")
        })
    }

    fn step_all(&mut self, actions: Actions<'_>) -> Result<Batch, String> {
        let n = self.n();
        let mut b = Batch::new(n);
        for i in 0..n {
            let ep = self.episodes[i].as_mut().ok_or("call reset() before step()")?;
            let report = match actions {
                Actions::Policy(a) => ep.step([a[2 * i], a[2 * i + 1]])?,
                Actions::Velocity(v) => ep.step_velocity(Vec2::new(v[2 * i], v[2 * i + 1]))?,
            };
            let done = report.outcome.is_some();
            b.reward.push(report.reward as f32);
            b.terminated.push(done && report.outcome != Some(Outcome::Timeout));
            b.truncated.push(report.outcome == Some(Outcome::Timeout));
            b.outcome.push(outcome_code(report.outcome.as_ref()));
            b.episode_return.push(ep.episode_return as f32);
            b.episode_length.push(ep.steps as i32);
            b.episode_intrusion_ratio.push(ep.intrusions as f32 / ep.steps.max(1) as f32);
            b.episode_seed.push(ep.seed());
            b.task_hf.push(ep.task() == crowdsim::Task::Hf);
            b.feedback_fired.push(report.feedback_fired);
            b.min_gap.push(report.min_gap.min(f64::from(f32::MAX)) as f32);
            b.intrusion.push(report.intrusion);
            if done && self.autoreset {
                self.next_episode(i)?;
            }
            // Without auto-reset a finished env still reports its final observation.
            let ep = self.episodes[i].as_mut().expect("present");
            ep.write_observation(b.slices(i)).map_err(|e| e.to_string())?;
        }
        Ok(b)
    }
}

#[pymethods]
impl NativeVecEnv {
    /// `n` episodes of `task` ("p2p", "hf" or "mixed") in the default circle-crossing scenario or
    /// the one in `scenario_toml`. `guidance_conditioned=False` is the NaviSTAR variant (fixed
    /// social distance 0.4 and speed 1.0 in features and reward). `randomize_guidance` is the chance
    /// that an episode's initial social distance, speed limit and norm are re-drawn. `reward` maps
    /// weight names (see `RewardConfig`) to values. `scenario_mix` draws each episode's scene around
    /// the scenario (`ScenarioMix`): a dict with `humans` (`[min, max]` pedestrians), `radius`
    /// (`[min, max]` metres), `user_probability` (chance a P2P episode has the user) and
    /// `humans_per_metre` (a cap on the count by the drawn radius), each defaulting to the
    /// scenario's own value (user: always; no cap).
    #[new]
    #[allow(clippy::too_many_arguments)] // Python's keyword arguments, one each
    #[pyo3(signature = (n, task = "mixed", guidance_conditioned = true, randomize_guidance = 0.0,
        autoreset = true, scenario_toml = None, reward = None, scenario_mix = None))]
    fn new(
        n: usize,
        task: &str,
        guidance_conditioned: bool,
        randomize_guidance: f64,
        autoreset: bool,
        scenario_toml: Option<&str>,
        reward: Option<HashMap<String, f64>>,
        scenario_mix: Option<Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        if n == 0 {
            return Err(PyValueError::new_err("n must be at least 1"));
        }
        if !(0.0..=1.0).contains(&randomize_guidance) {
            return Err(PyValueError::new_err("randomize_guidance is a probability in [0, 1]"));
        }
        let scenario = match scenario_toml {
            Some(text) => Scenario::from_toml(text, "scenario_toml")
                .map_err(|e| PyValueError::new_err(e.to_string()))?,
            None => Scenario::default_circle(),
        };
        let config = EpisodeConfig {
            task: TaskChoice::parse(task).map_err(PyValueError::new_err)?,
            conditioning: if guidance_conditioned { Conditioning::Guided } else { Conditioning::Fixed },
            mix: scenario_mix.map(|d| scenario_mix_of(&d, &scenario)).transpose()?,
            scenario,
            randomize_guidance,
            reward: reward_config(reward)?,
        };
        Ok(Self {
            config,
            autoreset,
            base_seed: 0,
            episodes_started: vec![0; n],
            episodes: (0..n).map(|_| None).collect(),
        })
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.n()
    }

    /// Starts every env afresh (env `i` on seed `seed + i`); returns the batched observation.
    fn reset<'py>(&mut self, py: Python<'py>, seed: u64) -> PyResult<Bound<'py, PyDict>> {
        let mut batch = py.detach(|| self.reset_all(seed)).map_err(PyRuntimeError::new_err)?;
        batch.observation(py, self.n())
    }

    /// Steps every env by its action row (`[n, 2]`, target frame, in `[-1, 1]`). Returns
    /// `(obs, reward, terminated, truncated, info)`; with auto-reset an env that finished starts its
    /// next episode and `obs` is that episode's first observation, while `info` still describes the
    /// step that ended the old one.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyArrayLike2<'py, f32, AllowTypeChange>,
    ) -> PyResult<(
        Bound<'py, PyDict>,
        Bound<'py, PyAny>,
        Bound<'py, PyAny>,
        Bound<'py, PyAny>,
        Bound<'py, PyDict>,
    )> {
        let n = self.n();
        let flat = finite_rows(&actions, n, "actions")?;
        let b = py.detach(|| self.step_all(Actions::Policy(&flat))).map_err(PyRuntimeError::new_err)?;
        step_result(py, n, b)
    }

    /// `step` with world velocities (`[n, 2]`, m/s, clamped by the env to the robot's v_pref)
    /// instead of policy actions: for policies that choose velocities themselves (CADRL's discrete
    /// action set, a baseline's command). Returns what `step` returns.
    #[allow(clippy::type_complexity)]
    fn step_velocity<'py>(
        &mut self,
        py: Python<'py>,
        velocities: PyArrayLike2<'py, f64, AllowTypeChange>,
    ) -> PyResult<(
        Bound<'py, PyDict>,
        Bound<'py, PyAny>,
        Bound<'py, PyAny>,
        Bound<'py, PyAny>,
        Bound<'py, PyDict>,
    )> {
        let n = self.n();
        let flat = finite_rows(&velocities, n, "velocities")?;
        let b = py.detach(|| self.step_all(Actions::Velocity(&flat))).map_err(PyRuntimeError::new_err)?;
        step_result(py, n, b)
    }

    /// Env `i`'s raw agent states now, world frame, SI units: a dict with `robot` (float64 `[8]`:
    /// px, py, vx, vy, radius, gx, gy, v_pref; gx, gy is the navigation target under the active
    /// guidance, NaN without one), `humans` (float64 `[N, 5]`: px, py, vx, vy, radius, in tracking-id
    /// order), `human_ids` (uint32 `[N]`), `t` and `time_step` (s).
    fn raw_state<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Bound<'py, PyDict>> {
        let ep = self.episode(i)?;
        let obs = ep.observation();
        let target = ep.navigation_target().unwrap_or(Vec2::new(f64::NAN, f64::NAN));
        let r = &obs.robot;
        let robot =
            vec![r.px, r.py, r.vx, r.vy, r.radius, target.x, target.y, self.config.scenario.robot.v_pref];
        let humans: Vec<Vec<f64>> =
            obs.humans.iter().map(|h| vec![h.px, h.py, h.vx, h.vy, h.radius]).collect();
        let humans = if humans.is_empty() {
            numpy::PyArray2::<f64>::zeros(py, [0, 5], false)
        } else {
            PyArray2::from_vec2(py, &humans).map_err(|e| PyRuntimeError::new_err(e.to_string()))?
        };
        let d = PyDict::new(py);
        d.set_item("robot", PyArray1::from_vec(py, robot))?;
        d.set_item("humans", humans)?;
        d.set_item(
            "human_ids",
            PyArray1::from_vec(py, obs.humans.iter().map(|h| h.id).collect::<Vec<u32>>()),
        )?;
        d.set_item("t", obs.t)?;
        d.set_item("time_step", ep.time_step())?;
        Ok(d)
    }

    /// Every env's SRNN input now (`crowdsim::srnn`, the layout DS-RNN's network reads): a dict of
    /// float32 arrays `robot_node [n, 7]`, `temporal_edges [n, 2]`, `spatial_edges [n, N, 2]`, and
    /// `human_ids` uint32 `[n, N]`. Every env must hold the same number of humans `N` (fixed in a
    /// generated scene); an env without a navigation target is given its own position as target.
    fn srnn_input<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let n = self.n();
        let v_pref = self.config.scenario.robot.v_pref;
        let mut inputs = Vec::with_capacity(n);
        for i in 0..n {
            let ep = self.episode(i)?;
            let obs = ep.observation();
            let target = ep.navigation_target().unwrap_or(obs.robot.position());
            inputs.push(crowdsim::srnn::input(&obs, target, v_pref));
        }
        let humans = inputs[0].spatial_edges.len();
        if let Some(i) = inputs.iter().position(|x| x.spatial_edges.len() != humans) {
            return Err(PyRuntimeError::new_err(format!(
                "env {i} has {} humans in view and env 0 has {humans}: SRNN batches need equal counts",
                inputs[i].spatial_edges.len()
            )));
        }
        let flat = |f: &dyn Fn(&crowdsim::srnn::Input) -> Vec<f32>| -> Vec<f32> {
            inputs.iter().flat_map(f).collect()
        };
        let d = PyDict::new(py);
        d.set_item(
            "robot_node",
            PyArray1::from_vec(py, flat(&|x| x.robot_node.to_vec()))
                .reshape([n, crowdsim::srnn::ROBOT_NODE_DIM])?,
        )?;
        d.set_item(
            "temporal_edges",
            PyArray1::from_vec(py, flat(&|x| x.temporal_edge.to_vec()))
                .reshape([n, crowdsim::srnn::EDGE_DIM])?,
        )?;
        d.set_item(
            "spatial_edges",
            PyArray1::from_vec(py, flat(&|x| x.spatial_edges.iter().flatten().copied().collect()))
                .reshape([n, humans, crowdsim::srnn::EDGE_DIM])?,
        )?;
        let ids: Vec<u32> =
            inputs.iter().flat_map(|x| x.ids.iter().map(|id| id.unwrap_or(u32::MAX))).collect();
        d.set_item("human_ids", PyArray1::from_vec(py, ids).reshape([n, humans])?)?;
        Ok(d)
    }

    /// The world velocity (m/s) that the baseline `name` (`crowdsim::baselines::NAMES`; `orca` is
    /// CrowdNav's ORCA robot) commands for env `i`'s current observation under the active guidance
    /// (the env's ground truth), for imitation learning. `safety_space` (m) is added to the robot's
    /// and every human's radius in what the baseline sees (CrowdNav's ORCA demonstrator uses 0.15).
    #[pyo3(signature = (i, name = "orca", safety_space = 0.0))]
    fn baseline_velocity(&self, i: usize, name: &str, safety_space: f64) -> PyResult<(f64, f64)> {
        if !safety_space.is_finite() || safety_space < 0.0 {
            return Err(PyValueError::new_err("safety_space must be finite and non-negative"));
        }
        let ep = self.episode(i)?;
        let mut policy = baselines::by_name(name, ep.time_step()).ok_or_else(|| {
            PyValueError::new_err(format!("unknown baseline `{name}` (one of {:?})", baselines::NAMES))
        })?;
        let v = ep.baseline_velocity(policy.as_mut(), safety_space);
        Ok((v.x, v.y))
    }

    /// The guidance env `i` is conditioned on now, as JSON (for debugging and tests).
    fn guidance_json(&self, i: usize) -> PyResult<String> {
        let ep = self.episode(i)?;
        let g = ep.policy_guidance();
        Ok(format!(
            "{{\"task\": \"{}\", \"social_distance_m\": {}, \"max_speed\": {}, \"norm\": \"{}\", \"follow_distance_m\": {}}}",
            g.task, g.social_distance_m, g.max_speed, g.norm, g.follow_distance_m
        ))
    }
}

/// A `[n, 2]` array as a flat row-major vector, refused unless its shape is right and every number
/// is finite; `name` names it in the error.
fn finite_rows<T: numpy::Element + Copy + Into<f64>>(
    array: &PyArrayLike2<'_, T, AllowTypeChange>,
    n: usize,
    name: &str,
) -> PyResult<Vec<T>> {
    if array.shape() != [n, 2] {
        return Err(PyValueError::new_err(format!(
            "{name} must have shape ({n}, 2), got {:?}",
            array.shape()
        )));
    }
    let flat: Vec<T> = array.as_array().iter().copied().collect();
    if !flat.iter().all(|v| (*v).into().is_finite()) {
        return Err(PyValueError::new_err(format!("{name} must be finite")));
    }
    Ok(flat)
}

/// `(obs, reward, terminated, truncated, info)` of one step, as numpy arrays.
#[allow(clippy::type_complexity)]
fn step_result<'py>(
    py: Python<'py>,
    n: usize,
    mut b: Batch,
) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyDict>)>
{
    let obs = b.observation(py, n)?;
    let info = PyDict::new(py);
    info.set_item("outcome", PyArray1::from_vec(py, std::mem::take(&mut b.outcome)))?;
    info.set_item("episode_return", PyArray1::from_vec(py, std::mem::take(&mut b.episode_return)))?;
    info.set_item("episode_length", PyArray1::from_vec(py, std::mem::take(&mut b.episode_length)))?;
    info.set_item(
        "episode_intrusion_ratio",
        PyArray1::from_vec(py, std::mem::take(&mut b.episode_intrusion_ratio)),
    )?;
    info.set_item("episode_seed", PyArray1::from_vec(py, std::mem::take(&mut b.episode_seed)))?;
    info.set_item("task_hf", PyArray1::from_vec(py, std::mem::take(&mut b.task_hf)))?;
    info.set_item("feedback_fired", PyArray1::from_vec(py, std::mem::take(&mut b.feedback_fired)))?;
    info.set_item("min_gap", PyArray1::from_vec(py, std::mem::take(&mut b.min_gap)))?;
    info.set_item("intrusion", PyArray1::from_vec(py, std::mem::take(&mut b.intrusion)))?;
    Ok((
        obs,
        PyArray1::from_vec(py, b.reward).into_any(),
        PyArray1::from_vec(py, b.terminated).into_any(),
        PyArray1::from_vec(py, b.truncated).into_any(),
        info,
    ))
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<NativeVecEnv>()?;
    m.add("FEATURE_SPEC", features::FEATURE_SPEC)?;
    m.add("H", features::H)?;
    m.add("N_MAX", features::N_MAX)?;
    m.add("F_H", features::F_H)?;
    m.add("F_R", features::F_R)?;
    m.add("F_G", features::F_G)?;
    m.add("ACTION_DIM", features::ACTION_DIM)?;
    m.add("SRNN_INPUT_SPEC", crowdsim::srnn::INPUT_SPEC)?;
    crate::cadrl::register(m)?;
    Ok(())
}
