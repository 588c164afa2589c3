//! `orca`: the robot runs ORCA toward its target. Humans are neighbours with their observed velocity;
//! as in CrowdNav they do not see the robot, so the robot's half share of avoidance is often not
//! enough, which is ORCA's known weakness in this setting. The robot's radius is inflated by the
//! active social distance, so the guidance's distance preference is honoured where ORCA can.

use crate::geometry::Vec2;
use crate::guidance::Guidance;
use crate::observation::Observation;
use crate::orca::{Obstacles, OrcaAgent, OrcaParams, OrcaScratch, compute_velocity};
use crate::policy::Policy;
use crate::task::navigation_target;

pub struct OrcaPolicy {
    time_step: f64,
    params: OrcaParams,
    obstacles: Obstacles,
    neighbors: Vec<OrcaAgent>,
    scratch: OrcaScratch,
}

impl OrcaPolicy {
    pub fn new(time_step: f64) -> Self {
        Self {
            time_step,
            params: OrcaParams::default(),
            obstacles: Obstacles::default(),
            neighbors: Vec::new(),
            scratch: OrcaScratch::default(),
        }
    }
}

impl Policy for OrcaPolicy {
    fn name(&self) -> &str {
        "orca"
    }

    fn act(&mut self, obs: &Observation, guidance: &Guidance) -> Vec2 {
        let Some(target) = navigation_target(obs, guidance) else { return Vec2::zeros() };
        let position = obs.robot.position();
        let pref = super::toward(position, target, guidance.max_speed, self.time_step);
        let me = OrcaAgent {
            position,
            velocity: obs.robot.velocity(),
            pref_velocity: pref,
            radius: obs.robot.radius + guidance.social_distance_m,
            max_speed: guidance.max_speed,
        };
        self.neighbors.clear();
        let user = obs.user_id.or(guidance.user_id);
        self.neighbors.extend(obs.humans.iter().map(|h| OrcaAgent {
            position: h.position(),
            velocity: h.velocity(),
            pref_velocity: h.velocity(),
            // The user is followed at the follow distance, not kept at the social distance: take the
            // inflation back out of the pair's combined radius.
            radius: if Some(h.id) == user { h.radius - guidance.social_distance_m } else { h.radius },
            max_speed: h.velocity().norm(),
        }));
        compute_velocity(
            &me,
            &self.neighbors,
            &self.obstacles,
            &self.params,
            self.time_step,
            &mut self.scratch,
        )
    }
}
