//! One training episode: a `crowdsim::Env`, the feature history the policy reads, the guidance the
//! policy is conditioned on, and the reward bookkeeping. Pure Rust, so the Python classes in `lib.rs`
//! only move arrays; nothing here knows about Python.
//!
//! The guidance is the env's ground truth (the policy is trained on what the user meant; the parser
//! is tested separately), optionally with the initial social distance, speed limit and norm
//! re-drawn per episode (`randomize_guidance`) so the policy sees the whole range. A field that the
//! mid-episode feedback changes takes the env's new value from then on, as the real feedback does.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crowdsim::env::Env;
use crowdsim::env::EnvError;
use crowdsim::features::{
    Conditioning, FeatureConfig, FeatureError, FeatureHistory, FeatureSlices, TargetFrame,
};
use crowdsim::metrics::Outcome;
use crowdsim::scenario::{Scenario, ScenarioMix};
use crowdsim::task::{self, FOLLOW_BAND_HALF_WIDTH};
use crowdsim::{Field, Guidance, Norm, Observation, Policy, Task, Vec2};

use crate::reward::{self, RewardConfig, RewardTerms, Transition};

/// Which task an episode runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TaskChoice {
    P2p,
    Hf,
    /// P2P for even episode seeds, HF for odd ones: one policy for both tasks, reproducibly.
    Mixed,
}

impl TaskChoice {
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "p2p" => Ok(TaskChoice::P2p),
            "hf" => Ok(TaskChoice::Hf),
            "mixed" => Ok(TaskChoice::Mixed),
            other => Err(format!("unknown task `{other}` (expected p2p, hf or mixed)")),
        }
    }

    pub fn for_seed(self, seed: u64) -> Task {
        match self {
            TaskChoice::P2p => Task::P2p,
            TaskChoice::Hf => Task::Hf,
            TaskChoice::Mixed if seed % 2 == 0 => Task::P2p,
            TaskChoice::Mixed => Task::Hf,
        }
    }
}

#[derive(Debug, Clone)]
pub struct EpisodeConfig {
    pub scenario: Scenario,
    pub task: TaskChoice,
    pub conditioning: Conditioning,
    /// Probability that an episode's initial social distance, speed limit and norm are re-drawn.
    pub randomize_guidance: f64,
    pub reward: RewardConfig,
    /// Each episode's crowd size, radius and user drawn around `scenario` (absent: the scenario as
    /// it is).
    pub mix: Option<ScenarioMix>,
}

/// Draws of a mixed scene per episode before giving up: a draw whose pedestrians do not fit on its
/// circle is drawn again (from the same seeded generator).
const MIX_DRAWS: usize = 64;

/// Social distances (m) and speed limits (m/s) the re-draw picks from: the useful part of each range
/// on a 0.1 grid (speeds above the robot's 1 m/s v_pref would change nothing).
const SOCIAL_DISTANCE_CHOICES: [f64; 14] =
    [0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.4, 1.5];
const SPEED_CHOICES: [f64; 7] = [0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0];
/// HF re-draws keep the speed limit above the user's walking pace (0.7 m/s in the default
/// scenario), so every training episode can be won.
const HF_SPEED_CHOICES: [f64; 3] = [0.8, 0.9, 1.0];
/// Share of re-drawn episodes that ask for pedestrian-first.
const PEDESTRIAN_FIRST_SHARE: f64 = 0.3;

#[derive(Debug, Clone, Copy, Default)]
struct Override {
    social_distance_m: Option<f64>,
    max_speed: Option<f64>,
    norm: Option<Norm>,
}

/// What a step reports besides the next observation.
#[derive(Debug, Clone)]
pub struct StepReport {
    pub reward: f64,
    pub terms: RewardTerms,
    pub outcome: Option<Outcome>,
    pub feedback_fired: bool,
    /// Smallest surface gap to a pedestrian after the step (m).
    pub min_gap: f64,
    /// A pedestrian is inside the active social distance after the step.
    pub intrusion: bool,
}

pub struct TrainingEpisode {
    seed: u64,
    env: Env,
    history: FeatureHistory,
    conditioning: Conditioning,
    reward_cfg: RewardConfig,
    overrides: Override,
    frame: Option<TargetFrame>,
    user_met: bool,
    pub episode_return: f64,
    pub steps: usize,
    pub intrusions: usize,
}

/// The env of one mixed episode: a scene drawn from `mix` around `base` with the episode's seed,
/// drawn again while its pedestrians cannot be placed.
fn mixed_env(base: &Scenario, mix: &ScenarioMix, task: Task, seed: u64) -> Result<Env, String> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(8);
    let mut last = String::new();
    for _ in 0..MIX_DRAWS {
        let scenario = mix.draw(base, task == Task::Hf, &mut rng);
        match Env::new(&scenario, task, seed) {
            Ok(env) => return Ok(env),
            Err(EnvError::Placement(e)) => last = e.to_string(),
            Err(e) => return Err(e.to_string()),
        }
    }
    Err(format!("no scene of the mix could be placed in {MIX_DRAWS} draws: {last}"))
}

impl TrainingEpisode {
    pub fn start(cfg: &EpisodeConfig, seed: u64) -> Result<Self, String> {
        let task = cfg.task.for_seed(seed);
        let mut env = match &cfg.mix {
            None => Env::new(&cfg.scenario, task, seed).map_err(|e| e.to_string())?,
            Some(mix) => mixed_env(&cfg.scenario, mix, task, seed)?,
        };
        env.set_recording(false);
        env.take_utterances();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(7);
        let overrides = if rng.random_bool(cfg.randomize_guidance.clamp(0.0, 1.0)) {
            Override {
                social_distance_m: Some(
                    SOCIAL_DISTANCE_CHOICES[rng.random_range(0..SOCIAL_DISTANCE_CHOICES.len())],
                ),
                max_speed: Some(if task == Task::Hf {
                    HF_SPEED_CHOICES[rng.random_range(0..HF_SPEED_CHOICES.len())]
                } else {
                    SPEED_CHOICES[rng.random_range(0..SPEED_CHOICES.len())]
                }),
                norm: Some(if rng.random_bool(PEDESTRIAN_FIRST_SHARE) {
                    Norm::PedestrianFirst
                } else {
                    Norm::RobotFirst
                }),
            }
        } else {
            Override::default()
        };
        let feature_cfg = FeatureConfig { v_pref: cfg.scenario.robot.v_pref, conditioning: cfg.conditioning };
        let mut history = FeatureHistory::new(feature_cfg);
        history.push(&env.observation()).map_err(|e| e.to_string())?;
        Ok(Self {
            seed,
            env,
            history,
            conditioning: cfg.conditioning,
            reward_cfg: cfg.reward,
            overrides,
            frame: None,
            user_met: false,
            episode_return: 0.0,
            steps: 0,
            intrusions: 0,
        })
    }

    /// The scene this episode runs in (the drawn one under a mix).
    pub fn env(&self) -> &Env {
        &self.env
    }

    pub fn seed(&self) -> u64 {
        self.seed
    }

    pub fn task(&self) -> Task {
        self.env.task()
    }

    pub fn is_done(&self) -> bool {
        self.env.is_done()
    }

    /// The active guidance: ground truth with this episode's re-drawn preferences, before conditioning.
    pub fn active_guidance(&self) -> Guidance {
        let mut g = self.env.truth().clone();
        let changed: &[Field] = self.env.feedback().map_or(&[], |f| f.changed.as_slice());
        if let Some(v) = self.overrides.social_distance_m
            && !changed.contains(&Field::SocialDistanceM)
        {
            g.social_distance_m = v;
        }
        if let Some(v) = self.overrides.max_speed
            && !changed.contains(&Field::MaxSpeed)
        {
            g.max_speed = v;
        }
        if let Some(n) = self.overrides.norm
            && !changed.contains(&Field::Norm)
        {
            g.norm = n;
        }
        g
    }

    /// The guidance the policy is given and rewarded against.
    pub fn policy_guidance(&self) -> Guidance {
        self.conditioning.apply(&self.active_guidance())
    }

    /// Writes the current policy input into `out`.
    pub fn write_observation(&mut self, out: FeatureSlices<'_>) -> Result<(), FeatureError> {
        let frame = self.history.encode_into(&self.active_guidance(), out)?;
        self.frame = Some(frame);
        Ok(())
    }

    /// What the robot observes now (raw agent states, world frame).
    pub fn observation(&self) -> Observation {
        self.env.observation()
    }

    /// The control period (s).
    pub fn time_step(&self) -> f64 {
        self.env.time_step()
    }

    /// Where the robot should be heading now under the active guidance (`task::navigation_target`).
    pub fn navigation_target(&self) -> Option<Vec2> {
        task::navigation_target(&self.env.observation(), &self.active_guidance())
    }

    /// The world velocity `policy` commands for the current observation and the active guidance (the
    /// env's ground truth, with this episode's re-drawn preferences). `safety_space` (m) is added to
    /// every radius the policy sees, the robot's and each human's, as CrowdNav's ORCA demonstrator
    /// does with its `safety_space`.
    pub fn baseline_velocity(&self, policy: &mut dyn Policy, safety_space: f64) -> Vec2 {
        let mut obs = self.env.observation();
        obs.robot.radius += safety_space;
        for h in &mut obs.humans {
            h.radius += safety_space;
        }
        policy.act(&obs, &self.active_guidance())
    }

    /// Moves the robot by the policy action (target frame, `[-1, 1]`), decoded in the frame of the
    /// last observation written.
    pub fn step(&mut self, action: [f32; 2]) -> Result<StepReport, String> {
        if self.env.is_done() {
            return Err("the episode is over: reset before stepping again".into());
        }
        let frame = self.frame.ok_or("no observation was written for this step")?;
        let velocity = frame.decode(action).map_err(|e| e.to_string())?;
        self.step_velocity(velocity)
    }

    /// Moves the robot by a world velocity (m/s; the env clamps it to the robot's v_pref).
    pub fn step_velocity(&mut self, velocity: Vec2) -> Result<StepReport, String> {
        if self.env.is_done() {
            return Err("the episode is over: reset before stepping again".into());
        }
        if !(velocity.x.is_finite() && velocity.y.is_finite()) {
            return Err("the velocity is not finite".into());
        }
        let before: Observation = self.env.observation();
        let result = self.env.step(velocity);
        let after = self.env.observation();
        let follow_required = self.env.task() == Task::Hf && self.user_met;
        if self.env.task() == Task::Hf
            && let Some(user) = after.user(self.env.user_id())
        {
            let dist = (user.position() - after.robot.position()).norm();
            self.user_met |= dist <= self.env.truth().follow_distance_m + FOLLOW_BAND_HALF_WIDTH;
        }
        let met_user = self.user_met && !follow_required;
        let g = self.policy_guidance();
        let terms = reward::reward(
            &self.reward_cfg,
            &Transition {
                before: &before,
                after: &after,
                velocity: after.robot.velocity(),
                guidance: &g,
                follow_required,
                met_user,
                outcome: result.done.as_ref(),
            },
        );
        let min_gap = task::min_pedestrian_gap(&after, &g);
        let intrusion = min_gap < g.social_distance_m;
        self.history.push(&after).map_err(|e| e.to_string())?;
        let reward = terms.total();
        self.episode_return += reward;
        self.steps += 1;
        self.intrusions += usize::from(intrusion);
        Ok(StepReport {
            reward,
            terms,
            outcome: result.done,
            feedback_fired: result.feedback_fired,
            min_gap,
            intrusion,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crowdsim::features::{F_G, F_H, F_R, H, N_MAX};

    fn cfg(task: TaskChoice, randomize: f64) -> EpisodeConfig {
        EpisodeConfig {
            scenario: Scenario::default_circle(),
            task,
            conditioning: Conditioning::Guided,
            randomize_guidance: randomize,
            reward: RewardConfig::default(),
            mix: None,
        }
    }

    fn observe(ep: &mut TrainingEpisode) -> Vec<f32> {
        let (mut h, mut m, mut r, mut g) =
            (vec![0.0; H * N_MAX * F_H], vec![0.0; H * N_MAX], [0.0; F_R], [0.0; F_G]);
        ep.write_observation(FeatureSlices { human: &mut h, mask: &mut m, robot: &mut r, guidance: &mut g })
            .unwrap();
        h.extend(m);
        h.extend(r);
        h.extend(g);
        h
    }

    #[test]
    fn a_mix_gives_empty_scenes_crowds_of_twenty_long_and_short_trips_with_and_without_the_user() {
        let mut c = cfg(TaskChoice::Mixed, 0.0);
        c.scenario = Scenario::navistar();
        c.mix = Some(ScenarioMix {
            humans: (0, 20),
            radius: (2.0, 9.0),
            user_probability: 0.5,
            humans_per_metre: Some(20.0 / 9.0),
        });
        let (mut counts, mut trips, mut p2p_users) = (Vec::new(), Vec::new(), Vec::new());
        for seed in 0..300u64 {
            let mut ep = TrainingEpisode::start(&c, seed).unwrap();
            let pedestrians = ep.env().observation().humans.len() - usize::from(ep.env().user_id().is_some());
            counts.push(pedestrians);
            let trip = (ep.env().observation().robot.position() - ep.navigation_target().unwrap()).norm();
            if ep.task() == Task::P2p {
                trips.push(trip);
                p2p_users.push(ep.env().user_id().is_some());
            } else {
                assert!(ep.env().user_id().is_some(), "HF always has its user");
            }
            // The empty scene is a real input: every mask entry 0, the features finite.
            let obs = observe(&mut ep);
            assert!(obs.iter().all(|v| v.is_finite()));
            if pedestrians == 0 && ep.env().user_id().is_none() {
                assert!(obs[H * N_MAX * F_H..H * N_MAX * F_H + H * N_MAX].iter().all(|m| *m == 0.0));
            }
            assert_eq!(
                TrainingEpisode::start(&c, seed).unwrap().env().observation().humans.len(),
                ep.env().observation().humans.len(),
                "a seed gives the same scene"
            );
        }
        assert!(counts.contains(&0) && counts.contains(&20), "{counts:?}");
        assert!(counts.iter().filter(|&&n| n == 0).count() >= 3, "{counts:?}");
        let (lo, hi) = trips.iter().fold((f64::MAX, f64::MIN), |(a, b), &t| (a.min(t), b.max(t)));
        assert!(lo < 5.0 && hi > 17.0, "trips from {lo} to {hi} m");
        let with_user = p2p_users.iter().filter(|u| **u).count();
        assert!(with_user > p2p_users.len() / 4 && with_user < 3 * p2p_users.len() / 4, "{with_user}");
    }

    #[test]
    fn walking_forward_makes_progress_and_eventually_ends() {
        let mut ep = TrainingEpisode::start(&cfg(TaskChoice::P2p, 0.0), 3).unwrap();
        let mut total_progress = 0.0;
        let mut end = None;
        for _ in 0..400 {
            observe(&mut ep);
            let r = ep.step([1.0, 0.0]).unwrap();
            total_progress += r.terms.progress;
            if r.outcome.is_some() {
                end = r.outcome;
                break;
            }
        }
        assert!(end.is_some(), "an episode ends within its time limit");
        assert!(total_progress > 1.0, "heading for the target pays: {total_progress}");
        assert!(ep.step([0.0, 0.0]).is_err());
    }

    #[test]
    fn the_same_seed_gives_the_same_episode() {
        let run = |seed| {
            let mut ep = TrainingEpisode::start(&cfg(TaskChoice::Mixed, 0.5), seed).unwrap();
            let mut trace = Vec::new();
            for k in 0..30 {
                trace.extend(observe(&mut ep));
                let r = ep.step([0.5, if k % 2 == 0 { 0.3 } else { -0.3 }]).unwrap();
                trace.push(r.reward as f32);
                if r.outcome.is_some() {
                    break;
                }
            }
            trace
        };
        assert_eq!(run(11), run(11));
        assert_ne!(run(11), run(12));
    }

    #[test]
    fn randomized_guidance_is_what_the_policy_sees() {
        let seeds: Vec<u64> = (0..40).collect();
        let distances: std::collections::BTreeSet<u64> = seeds
            .iter()
            .map(|&s| {
                let mut ep = TrainingEpisode::start(&cfg(TaskChoice::P2p, 1.0), s).unwrap();
                let obs = observe(&mut ep);
                let g0 = obs[obs.len() - F_G];
                assert_eq!(g0 as f64, ep.policy_guidance().social_distance_m as f32 as f64);
                (g0 * 10.0).round() as u64
            })
            .collect();
        assert!(distances.len() > 5, "{distances:?}");
    }

    #[test]
    fn the_navistar_variant_is_rewarded_against_the_fixed_defaults() {
        let mut c = cfg(TaskChoice::P2p, 1.0);
        c.conditioning = Conditioning::Fixed;
        let ep = TrainingEpisode::start(&c, 5).unwrap();
        let g = ep.policy_guidance();
        assert_eq!((g.social_distance_m, g.max_speed, g.norm), (0.4, 1.0, Norm::RobotFirst));
    }

    #[test]
    fn a_world_velocity_step_is_the_decoded_action_step() {
        let c = cfg(TaskChoice::P2p, 0.0);
        let (mut a, mut b) = (TrainingEpisode::start(&c, 4).unwrap(), TrainingEpisode::start(&c, 4).unwrap());
        for k in 0..20 {
            observe(&mut a);
            observe(&mut b);
            let action = [0.8, if k % 2 == 0 { 0.5 } else { -0.25 }];
            let velocity = a.frame.unwrap().decode(action).unwrap();
            let (ra, rb) = (a.step(action).unwrap(), b.step_velocity(velocity).unwrap());
            assert_eq!(ra.reward, rb.reward);
            assert_eq!(a.observation(), b.observation());
            if ra.outcome.is_some() {
                break;
            }
        }
        assert!(b.step_velocity(Vec2::new(f64::NAN, 0.0)).is_err() || b.is_done());
    }

    #[test]
    fn the_orca_baseline_sees_inflated_radii() {
        let ep = TrainingEpisode::start(&cfg(TaskChoice::P2p, 0.0), 2).unwrap();
        let mut orca = crowdsim::baselines::by_name("orca", ep.time_step()).unwrap();
        let v = ep.baseline_velocity(orca.as_mut(), 0.0);
        assert!(v.x.is_finite() && v.y.is_finite() && v.norm() <= 1.0 + 1e-9);
        assert_eq!(ep.navigation_target(), ep.active_guidance().goal_vec());
    }
}
