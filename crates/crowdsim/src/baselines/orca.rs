//! The two ORCA robots.
//!
//! `orca` is CrowdNav's ORCA robot, as the paper's Table 1 runs it (vita-epfl/CrowdNav
//! `crowd_sim/envs/policy/orca.py`): every agent's radius plus 0.01 m, neighbour distance 10,
//! 10 neighbours, time horizons 5 s, speed up to the robot's v_pref, and a preferred velocity of unit
//! length toward the target (the raw offset inside 1 m, so it slows down on arrival). It takes only
//! the task target from the guidance (the goal, or the follow point in HF); distance, speed and norm
//! preferences are not its concern, though the safety filter's speed limit still bounds it. Humans
//! are neighbours with their observed velocity; in CrowdNav's invisible setting they do not avoid
//! the robot, so its half share of the avoidance is often not enough: ORCA's known weakness there.
//!
//! `orca-social` is the same solver made preference-aware: the robot's radius is inflated by the
//! active social distance, it keeps the speed limit, and it slows so one step does not overshoot.

use crate::geometry::{Vec2, clamp_norm};
use crate::guidance::Guidance;
use crate::observation::Observation;
use crate::orca::{Obstacles, OrcaAgent, OrcaParams, OrcaScratch, compute_velocity};
use crate::policy::Policy;
use crate::task::navigation_target;

/// CrowdNav's robot v_pref (m/s), the speed its ORCA robot plans with.
pub const CROWDNAV_V_PREF: f64 = 1.0;
/// What CrowdNav adds to every radius in its ORCA simulations (metres; its `safety_space` is 0 at
/// test time).
pub const CROWDNAV_RADIUS_MARGIN: f64 = 0.01;

/// The ORCA solver and its buffers, shared by both robots.
struct Solver {
    time_step: f64,
    params: OrcaParams,
    obstacles: Obstacles,
    neighbors: Vec<OrcaAgent>,
    scratch: OrcaScratch,
}

impl Solver {
    fn new(time_step: f64) -> Self {
        Self {
            time_step,
            params: OrcaParams::default(),
            obstacles: Obstacles::default(),
            neighbors: Vec::new(),
            scratch: OrcaScratch::default(),
        }
    }

    /// The robot's new velocity given itself and each observed human's radius.
    fn solve(&mut self, me: &OrcaAgent, obs: &Observation, radius: impl Fn(u32, f64) -> f64) -> Vec2 {
        self.neighbors.clear();
        self.neighbors.extend(obs.humans.iter().map(|h| OrcaAgent {
            position: h.position(),
            velocity: h.velocity(),
            pref_velocity: h.velocity(),
            radius: radius(h.id, h.radius),
            max_speed: h.velocity().norm(),
        }));
        compute_velocity(
            me,
            &self.neighbors,
            &self.obstacles,
            &self.params,
            self.time_step,
            &mut self.scratch,
        )
    }
}

/// Which of the two robots.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Flavour {
    /// `orca`: CrowdNav's ORCA robot.
    Crowdnav,
    /// `orca-social`: the radius inflated by the social distance, within the speed limit.
    Social,
}

/// An ORCA robot: `orca` or `orca-social` (see the module comment).
pub struct OrcaPolicy {
    solver: Solver,
    flavour: Flavour,
}

impl OrcaPolicy {
    /// `orca`: CrowdNav's ORCA robot.
    pub fn crowdnav(time_step: f64) -> Self {
        Self { solver: Solver::new(time_step), flavour: Flavour::Crowdnav }
    }

    /// `orca-social`: ORCA with the robot's radius inflated by the social distance, within the
    /// speed limit.
    pub fn social(time_step: f64) -> Self {
        Self { solver: Solver::new(time_step), flavour: Flavour::Social }
    }
}

impl Policy for OrcaPolicy {
    fn name(&self) -> &str {
        match self.flavour {
            Flavour::Crowdnav => "orca",
            Flavour::Social => "orca-social",
        }
    }

    fn act(&mut self, obs: &Observation, guidance: &Guidance) -> Vec2 {
        let Some(target) = navigation_target(obs, guidance) else { return Vec2::zeros() };
        let position = obs.robot.position();
        let (pref_velocity, radius, max_speed) = match self.flavour {
            Flavour::Crowdnav => (
                clamp_norm(target - position, CROWDNAV_V_PREF),
                obs.robot.radius + CROWDNAV_RADIUS_MARGIN,
                CROWDNAV_V_PREF,
            ),
            Flavour::Social => (
                super::toward(position, target, guidance.max_speed, self.solver.time_step),
                obs.robot.radius + guidance.social_distance_m,
                guidance.max_speed,
            ),
        };
        let me = OrcaAgent { position, velocity: obs.robot.velocity(), pref_velocity, radius, max_speed };
        match self.flavour {
            Flavour::Crowdnav => self.solver.solve(&me, obs, |_, r| r + CROWDNAV_RADIUS_MARGIN),
            Flavour::Social => {
                // The user is followed at the follow distance, not kept at the social distance: take
                // the inflation back out of the pair's combined radius.
                let user = obs.user_id.or(guidance.user_id);
                let social = guidance.social_distance_m;
                self.solver.solve(&me, obs, |id, r| if Some(id) == user { r - social } else { r })
            }
        }
    }
}
